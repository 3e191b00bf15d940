// A gd1 map drawn as SVG in metres (y up in the map, down in SVG), and trajectories on it.
// Shared by the pages that show a map (served by the shell: the Autolab report, the Drive page).
// window.MapView.draw(svg, map) -> {height}; .path(svg, map, points, color, label, {dot}) draws one;
// .robot(svg, map, pose, color) draws (or moves) a robot marker pointing along its yaw.
(function () {
  "use strict";
  const SVG = "http://www.w3.org/2000/svg";
  const COLORS = { floor: "#9aa0a6", grass: "#4c8c46", asphalt: "#555", empty: "#222" };
  const EDGES = { straight: ["W", "E"], curve_right: ["W", "S"], curve_left: ["W", "N"], "3way_left": ["W", "N", "E"],
                  "3way_right": ["E", "S", "W"], "4way": ["N", "E", "S", "W"] };
  const CCW = { E: "N", N: "W", W: "S", S: "E" };
  const TURNS = { E: 0, N: 1, W: 2, S: 3 };
  const MID = { N: [0.5, 0], S: [0.5, 1], W: [0, 0.5], E: [1, 0.5] }; // tile-local, y down

  function el(name, attrs, parent) {
    const node = document.createElementNS(SVG, name);
    for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
    if (parent) parent.appendChild(node);
    return node;
  }

  function draw(svg, map) {
    svg.textContent = "";
    const ts = map.tile_size, rows = map.tiles.length, cols = map.tiles[0].length;
    svg.setAttribute("viewBox", `0 0 ${cols * ts} ${rows * ts}`);
    const tiles = el("g", { class: "tiles" }, svg);
    map.tiles.forEach((row, r) => row.forEach((cell, c) => {
      const [kind, orient = "E"] = cell.split("/");
      const x = c * ts, y = r * ts;
      const road = kind in EDGES;
      el("rect", { x, y, width: ts, height: ts, fill: road ? "#2b2b2b" : (COLORS[kind] || COLORS.floor),
                   stroke: "rgba(0,0,0,.15)", "stroke-width": 0.004 }, tiles);
      if (!road) return;
      let edges = EDGES[kind].slice();
      for (let i = 0; i < TURNS[orient]; i++) edges = edges.map((e) => CCW[e]);
      const p = (e) => [x + MID[e][0] * ts, y + MID[e][1] * ts];
      const line = { stroke: "#f2c94c", "stroke-width": 0.012, fill: "none", "stroke-dasharray": "0.04 0.03" };
      if (edges.length === 2) {
        const [a, b] = edges.map(p);
        const straight = (edges.includes("N") && edges.includes("S")) || (edges.includes("E") && edges.includes("W"));
        // a curve: a quarter circle around the tile corner between its two edges
        const side = { W: x, E: x + ts, N: y, S: y + ts };
        const cornerX = side[edges.find((e) => e === "W" || e === "E")];
        const cornerY = side[edges.find((e) => e === "N" || e === "S")];
        const q = straight ? `L ${b[0]} ${b[1]}` : `Q ${a[0] + b[0] - cornerX} ${a[1] + b[1] - cornerY} ${b[0]} ${b[1]}`;
        el("path", { d: `M ${a[0]} ${a[1]} ${q}`, ...line }, tiles);
      } else {
        for (const e of edges) { const a = p(e); el("path", { d: `M ${a[0]} ${a[1]} L ${x + ts / 2} ${y + ts / 2}`, ...line }, tiles); }
      }
    }));
    return { height: rows * ts };
  }

  function path(svg, map, points, color, label, opts) { // opts.dot: false draws no dot at the end
    const h = map.tiles.length * map.tile_size;
    const line = el("polyline", { points: points.map((p) => `${p.x},${h - p.y}`).join(" "), fill: "none",
                                  stroke: color, "stroke-width": 0.015, "stroke-opacity": 0.85, class: "trajectory" }, svg);
    if (label) el("title", {}, line).textContent = label;
    if (points.length && !(opts && opts.dot === false)) {
      const last = points[points.length - 1];
      el("circle", { cx: last.x, cy: h - last.y, r: 0.03, fill: color }, svg);
    }
    return line;
  }

  function robot(svg, map, pose, color, marker) {
    const h = map.tiles.length * map.tile_size;
    const g = marker || el("g", { class: "robot-marker" }, svg);
    if (!marker) {
      el("circle", { r: 0.05, fill: color, stroke: "#fff", "stroke-width": 0.01 }, g);
      el("path", { d: "M 0.02 -0.03 L 0.09 0 L 0.02 0.03 Z", fill: "#fff" }, g);
    }
    const deg = -pose.yaw * 180 / Math.PI; // counter-clockwise in the map is clockwise on screen
    g.setAttribute("transform", `translate(${pose.x} ${h - pose.y}) rotate(${deg})`);
    return g;
  }

  window.MapView = { draw, path, robot };
  window.autolabMapView = window.MapView; // the name the Autolab's report.js uses
})();
