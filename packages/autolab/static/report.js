// The job report: every robot's trajectory drawn on the map (mapview.js) and the active robot's
// metrics over time (uPlot), from the JSON the page carries.
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("report-data").textContent);
  const COLORS = ["#1f6feb", "#e8590c", "#9c36b5", "#2b8a3e", "#c92a2a", "#0c8599"];
  const color = (name) => COLORS[Math.max(0, data.robots.indexOf(name)) % COLORS.length];

  if (data.map) {
    for (const svg of document.querySelectorAll("svg.report-map")) {
      const episode = data.episodes.find((e) => String(e.index) === svg.dataset.episode);
      window.autolabMapView.draw(svg, data.map);
      for (const [name, poses] of Object.entries(episode.robots)) {
        window.autolabMapView.path(svg, data.map, poses, color(name), name);
      }
    }
    const legend = document.getElementById("legend");
    for (const name of data.robots) {
      const li = document.createElement("li");
      li.innerHTML = `<span class="swatch"></span>`;
      li.firstChild.style.background = color(name);
      li.append(name + (data.active.includes(name) ? " (active)" : ""));
      legend.appendChild(li);
    }
  }

  // one plot per metric; x = seconds from the episode start, one series per episode (its own times)
  const list = document.getElementById("plot-list");
  const withSeries = data.episodes.filter((e) => e.series);
  if (!window.uPlot || !withSeries.length) {
    list.textContent = "No metrics to plot.";
    return;
  }
  const plots = [];
  for (const key of data.metrics.filter((k) => withSeries[0].series[k])) { // MPD/MOD are per episode, not over time
    const box = document.createElement("figure");
    box.className = "report-plot";
    box.dataset.metric = key;
    list.appendChild(box);
    const times = [...new Set(withSeries.flatMap((e) => e.series.t))].sort((a, b) => a - b);
    const columns = withSeries.map((e) => {
      const at = new Map(e.series.t.map((t, i) => [t, e.series[key][i]]));
      return times.map((t) => (at.has(t) ? at.get(t) : null));
    });
    const opts = {
      title: `${key} (${data.units[key]})`, width: Math.max(260, box.clientWidth || 320), height: 180,
      scales: { x: { time: false } }, legend: { show: true },
      series: [{ label: "t (s)" }, ...withSeries.map((e, i) => ({ label: `episode ${e.index}`, spanGaps: true,
                                                                    stroke: COLORS[i % COLORS.length], width: 1.5 }))],
    };
    plots.push([box, new window.uPlot(opts, [times, ...columns], box)]);
  }
  const resize = () => plots.forEach(([box, plot]) => plot.setSize({ width: Math.max(260, box.clientWidth), height: 180 }));
  window.addEventListener("resize", resize);
  window.addEventListener("beforeprint", resize);
})();
