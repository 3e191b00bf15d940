// The diagnostics page: live plots (uPlot) of latency, luminance and CPU with p50/p95 over the
// window, the checks, illumination verdicts and histograms, health, the topic list and inspector.
(function () {
  "use strict";
  const root = document.querySelector(".diag");
  if (!root || !window.uPlot) return;
  const api = window.dashboard.api;
  const WINDOW_S = 120;
  const points = []; // {t, values}
  let lastT = 0;
  let browserRtt = null;

  // --- helpers -----------------------------------------------------------------------------
  const el = (tag, props = {}, ...children) => {
    const { dataset, ...rest } = props;
    const e = document.createElement(tag);
    Object.assign(e, rest);
    Object.assign(e.dataset, dataset || {});
    e.append(...children);
    return e;
  };
  const fmt = (v, digits = 1) => (v === null || v === undefined ? "–" : typeof v === "number" ? v.toFixed(digits) : String(v));
  function quantile(values, q) {
    const xs = values.filter((v) => typeof v === "number").sort((a, b) => a - b);
    if (!xs.length) return null;
    return xs[Math.min(xs.length - 1, Math.floor(q * xs.length))];
  }

  // --- plots: one uPlot per group, rebuilt when a new series appears -----------------------
  const groups = {
    latency: { el: document.getElementById("plot-latency"), match: (k) => /\.(latency_ms|frame_age_ms)$/.test(k) || k === "browser.rtt_ms", unit: "ms" },
    // quantities with a natural range get it as a fixed axis: sensor noise must not look like swings
    luminance: { el: document.getElementById("plot-luminance"), match: (k) => k.endsWith(".luminance"), unit: "luminance", range: [0, 255] },
    cpu: { el: document.getElementById("plot-cpu"), match: (k) => /\.cpu$/.test(k), unit: "%", range: [0, 100] },
  };
  const COLORS = ["#1976d2", "#d32f2f", "#388e3c", "#f57c00", "#7b1fa2", "#0097a7", "#5d4037"];
  // A series is keyed by what it measures; its label says it as a person knows it: this browser,
  // a robot by its name, a camera as robot/camera (never a socket address).
  const LABELS = [
    [/^browser\.rtt_ms$/, () => "this browser ↔ dashboard"],
    [/^(.+)\.latency_ms$/, (m) => `dashboard ↔ ${m[1]}`],
    [/^(.+)\.frame_age_ms$/, (m) => `${m[1]} frame age`],
    [/^(.+)\.luminance$/, (m) => `${m[1]} luminance`],
    [/^dashboard\.cpu$/, () => "dashboard process"],
    [/^(.+)\.cpu$/, (m) => `${m[1]} host`],
  ];
  function label(key) {
    for (const [pattern, name] of LABELS) {
      const m = key.match(pattern);
      if (m) return name(m);
    }
    return key;
  }

  function draw() {
    const now = Date.now() / 1000;
    const visible = points.filter((p) => p.t > now - WINDOW_S);
    for (const [name, g] of Object.entries(groups)) {
      // a series without a single value in the window is not listed (its legend would read "--")
      const keys = [...new Set(visible.flatMap((p) => Object.keys(p.values).filter((k) => g.match(k) && p.values[k] != null)))].sort();
      const data = [visible.map((p) => p.t), ...keys.map((k) => visible.map((p) => p.values[k] ?? null))];
      const width = Math.max(280, g.el.clientWidth || 600);
      if (!g.plot || g.keys.join() !== keys.join()) {
        if (g.plot) g.plot.destroy();
        g.keys = keys;
        g.plot = new window.uPlot({
          width, height: 200, scales: { x: { time: true }, y: g.range ? { range: g.range } : {} },
          series: [{}, ...keys.map((k, i) => ({ label: label(k), stroke: COLORS[i % COLORS.length], width: 1.5, spanGaps: true }))],
          axes: [{}, { label: g.unit, labelSize: 20, size: 50 }],
        }, data, g.el);
        g.el.dataset.series = keys.join(",");
        g.el.dataset.labels = keys.map(label).join(",");
      } else {
        g.plot.setData(data);
      }
      if (visible.length) g.plot.setLegend({ idx: visible.length - 1 }); // the legend shows the newest values, not "--"
      g.el.dataset.points = String(visible.length);
      g.el.dataset.last = String(visible.length ? visible[visible.length - 1].t : 0);
      if (name === "latency") {
        document.getElementById("latency-stats").textContent = keys.map((k) => {
          const vs = visible.map((p) => p.values[k]);
          return `${label(k)}: p50 ${fmt(quantile(vs, 0.5))} · p95 ${fmt(quantile(vs, 0.95))} ms`;
        }).join("  |  ");
      }
    }
  }

  async function pollHistory() {
    try {
      const fresh = await api("GET", `${root.dataset.historyUrl}?since=${lastT}`);
      for (const p of fresh) {
        if (browserRtt !== null) p.values["browser.rtt_ms"] = browserRtt;
        points.push(p);
        lastT = p.t;
      }
      while (points.length && points[0].t < Date.now() / 1000 - WINDOW_S - 5) points.shift();
      draw();
    } catch (e) { /* the shell shows connectivity; next tick retries */ }
  }

  function pingBrowser() {
    const socket = window.dashboard.socket;
    if (!socket || !socket.connected) return;
    const sent = performance.now();
    socket.timeout(2000).emit("ping", Date.now(), (err) => {
      if (!err) browserRtt = Math.round((performance.now() - sent) * 100) / 100;
    });
  }

  // --- checks, illumination, health, events --------------------------------------------------
  async function pollChecks() {
    try {
      const checks = await api("GET", root.dataset.checksUrl);
      document.querySelector("#checks tbody").replaceChildren(...checks.map((c) => el("tr", { className: "check", dataset: { check: c.id, status: c.status } },
        el("td", { textContent: c.name }),
        el("td", { className: "status-" + c.status, textContent: c.status }),
        el("td", { textContent: fmt(c.value) }),
        el("td", { className: "muted", textContent: c.message || "" }))));
    } catch (e) { /* retry */ }
  }

  async function pollIllumination() {
    try {
      const reports = await api("GET", root.dataset.illuminationUrl);
      document.getElementById("illumination").replaceChildren(...reports.map((r) => {
        const bars = el("div", { className: "histogram", title: "Luminance histogram (dark to bright)" },
          ...(r.histogram || []).map((v) => { const s = el("span"); s.style.height = `${Math.min(100, v * 400)}%`; return s; }));
        const card = el("div", { className: "card illumination", dataset: { camera: r.camera, verdict: r.verdict } },
          el("h3", { textContent: r.camera }),
          el("p", {}, el("strong", { className: "verdict status-" + (r.verdict === "ok" ? "ok" : r.verdict === "unknown" ? "unknown" : "fail"), textContent: r.verdict.replace("_", " ") }),
            ` · mean ${fmt(r.mean)} · under ${fmt((r.under || 0) * 100, 0)}% · over ${fmt((r.over || 0) * 100, 0)}% · std ${fmt(r.stability_std)}`),
          el("p", { className: "muted", textContent: r.reason }), bars);
        return card;
      }));
    } catch (e) { /* retry */ }
  }

  const mb = (b) => (b ? (b / 1048576).toFixed(0) + " MB" : "–");
  function hostRow(name, host, battery) {
    const temps = Object.values((host && host.temperatures) || {});
    return el("tr", {},
      el("td", { textContent: name }),
      el("td", { textContent: host ? `${fmt(host.cpu.percent)}% (${(host.cpu.per_core || []).map((c) => fmt(c, 0)).join(" / ")})` : "–" }),
      el("td", { textContent: host ? `${fmt(host.memory.percent)}% of ${mb(host.memory.total)}` : "–" }),
      el("td", { textContent: host ? `${fmt(host.disk.percent)}%` : "–" }),
      el("td", { textContent: temps.length ? `${fmt(Math.max(...temps))} °C` : "–" }),
      el("td", { textContent: battery && battery.percentage !== undefined ? `${fmt(battery.percentage, 0)}%` : "–" }),
      el("td", { textContent: host && host.uptime_s ? `${Math.round(host.uptime_s / 3600)} h` : "–" }));
  }
  async function pollHealth() {
    try {
      const h = await api("GET", root.dataset.healthUrl);
      document.querySelector("#health tbody").replaceChildren(hostRow("dashboard", h.dashboard.host, null),
        ...h.robots.map((r) => hostRow(`${r.name} (${r.status})`, r.host, r.battery)));
      const p = h.dashboard.process;
      document.getElementById("process").textContent =
        `Dashboard process: ${mb(p.rss)} resident, ${p.threads} threads, ${fmt(p.open_sockets, 0)} sockets, ${p.realtime_connections} realtime connections`;
    } catch (e) { /* retry */ }
  }

  async function pollEvents() {
    try {
      const events = await api("GET", `${root.dataset.eventsUrl}?limit=50`);
      document.getElementById("events").replaceChildren(...events.map((e) => el("li", {},
        el("time", { textContent: new Date(e.t * 1000).toLocaleTimeString() }), ` ${e.name}: `,
        el("span", { className: "status-" + e.status, textContent: e.status }),
        e.previous ? ` (was ${e.previous})` : "", e.message ? ` · ${e.message}` : "")));
    } catch (e) { /* retry */ }
  }

  // --- nodes, topics and the inspector -------------------------------------------------------
  const robotSelect = document.getElementById("graph-robot");
  let echoTimer = null;
  async function loadGraph() {
    if (!robotSelect.value) return;
    try {
      const g = await api("GET", `${root.dataset.graphUrl}?robot=${encodeURIComponent(robotSelect.value)}`);
      const warning = document.getElementById("graph-warning");
      warning.textContent = g.warning || ""; // e.g. no robot nodes found: only the bridge is in the graph
      warning.hidden = !g.warning;
      document.querySelector("#graph tbody").replaceChildren(...g.topics.map((t) => {
        const button = el("button", { type: "button", className: "button", textContent: "Inspect" });
        button.disabled = g.source !== "ros";
        if (button.disabled) button.title = "Inspecting messages needs a ROS robot: this robot's agent lists its streams only";
        button.addEventListener("click", () => inspect(t.name));
        const bps = t.bandwidth_bps || 0;
        const rate = t.rate_hz != null ? ` · ${fmt(t.rate_hz)} Hz · ${bps < 1024 ? `${Math.round(bps)} B/s` : `${fmt(bps / 1024)} KiB/s`}` : "";
        return el("tr", { dataset: { topic: t.name } }, el("td", { textContent: t.name + rate }), el("td", { textContent: t.types.join(", ") }),
          el("td", { textContent: t.publishers }), el("td", { textContent: t.subscribers }), el("td", {}, button));
      }));
    } catch (e) {
      document.querySelector("#graph tbody").replaceChildren(el("tr", {}, el("td", { colSpan: 5, textContent: e.message })));
    }
  }
  function numericFields(obj, prefix = "", out = {}) {
    for (const [k, v] of Object.entries(obj || {})) {
      const path = prefix ? `${prefix}.${k}` : k;
      if (typeof v === "number") out[path] = v;
      else if (v && typeof v === "object" && !Array.isArray(v)) numericFields(v, path, out);
    }
    return out;
  }
  function inspect(topic) {
    clearInterval(echoTimer);
    const box = document.getElementById("echo");
    box.hidden = false;
    document.getElementById("echo-title").textContent = topic;
    const field = document.getElementById("echo-field");
    const series = { t: [], v: [] };
    let plot = null;
    const once = async () => {
      try {
        const e = await api("GET", `${root.dataset.echoUrl}?robot=${encodeURIComponent(robotSelect.value)}&topic=${encodeURIComponent(topic)}&seconds=1&max_samples=5`);
        document.getElementById("echo-stats").textContent = `${e.type} · ${fmt(e.rate_hz)} Hz · ${fmt(e.bandwidth_bps / 1024)} KiB/s · ${e.count} messages in 1 s`;
        const last = e.samples[e.samples.length - 1];
        document.getElementById("echo-sample").textContent = JSON.stringify(last, null, 2);
        const fields = numericFields(last);
        if (field.options.length !== Object.keys(fields).length) {
          field.replaceChildren(...Object.keys(fields).map((f) => el("option", { textContent: f })));
        }
        if (field.value in fields) {
          series.t.push(Date.now() / 1000);
          series.v.push(fields[field.value]);
          if (!plot) plot = new window.uPlot({ width: Math.max(280, document.getElementById("plot-echo").clientWidth || 600), height: 160, scales: { x: { time: true } }, series: [{}, { label: field.value, stroke: COLORS[0] }] }, [series.t, series.v], document.getElementById("plot-echo"));
          else plot.setData([series.t, series.v]);
        }
      } catch (err) { document.getElementById("echo-stats").textContent = err.message; }
    };
    once();
    echoTimer = setInterval(once, 2500);
  }
  document.getElementById("graph-refresh").addEventListener("click", loadGraph);
  robotSelect.addEventListener("change", loadGraph);

  // --- schedule --------------------------------------------------------------------------------
  pollHistory(); pollChecks(); pollIllumination(); pollHealth(); pollEvents(); loadGraph();
  setInterval(pingBrowser, 1000);
  setInterval(pollHistory, 1000);
  setInterval(pollChecks, 2000);
  setInterval(pollIllumination, 2000);
  setInterval(pollHealth, 5000);
  setInterval(pollEvents, 5000);
  window.addEventListener("resize", () => Object.values(groups).forEach((g) => g.plot && g.plot.setSize({ width: g.el.clientWidth, height: 200 })));
})();
