// The lab page: the map (static/js/mapview.js, shared), every robot at its live pose
// with heading and trail, status chips, the clicked robot's camera, e-stop-all, the run form
// and the jobs with their steps. Polls GET /api/autolab/lab (one request at a time).
(function () {
  "use strict";
  const root = document.getElementById("lab");
  if (!root) return;
  const SVG = "http://www.w3.org/2000/svg";
  const d = root.dataset;
  const canRun = d.canRun === "true";
  const api = (m, u, b) => window.dashboard.api(m, u, b);
  const $ = (id) => document.getElementById(id);
  const ROBOT_COLORS = ["#1f6feb", "#e8590c", "#9c36b5", "#2b8a3e", "#c92a2a", "#0c8599"];

  let mapKey = null, size = [0, 0], selected = null, selectedJob = null, labBusy = false, lastLab = null;

  function el(name, attrs, parent) {
    const node = document.createElementNS(SVG, name);
    for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
    if (parent) parent.appendChild(node);
    return node;
  }

  function drawMap(map) {
    const svg = $("map");
    const key = JSON.stringify(map);
    if (key === mapKey) return;
    mapKey = key;
    svg.textContent = "";
    if (!map) return;
    const ts = map.tile_size;
    size = [map.cols * ts, map.rows * ts];
    window.MapView.draw(svg, map); // the tiles, as the report and the Drive page draw them
    el("g", { id: "trails" }, svg);
    el("g", { id: "bots" }, svg);
  }

  function drawRobots(robots) {
    const trails = $("trails"), bots = $("bots");
    if (!trails || !bots) return;
    trails.textContent = "";
    bots.textContent = "";
    robots.forEach((robot, i) => {
      const color = ROBOT_COLORS[i % ROBOT_COLORS.length];
      if (robot.trail.length > 1) {
        el("polyline", { points: robot.trail.map(([x, y]) => `${x},${size[1] - y}`).join(" "), fill: "none",
                         stroke: color, "stroke-width": 0.015, "stroke-opacity": 0.6 }, trails);
      }
      if (!robot.pose) return;
      const { x, y, yaw } = robot.pose;
      const g = el("g", { class: "robot" + (robot.name === selected ? " selected" : ""), "data-robot": robot.name,
                          transform: `translate(${x} ${size[1] - y}) rotate(${(-yaw * 180) / Math.PI})` }, bots);
      el("circle", { r: 0.075, fill: color, stroke: "#fff", "stroke-width": 0.01 }, g);
      el("path", { d: "M 0.02 -0.045 L 0.11 0 L 0.02 0.045 Z", fill: "#fff" }, g);
      const title = el("title", {}, g);
      title.textContent = robot.name;
      g.addEventListener("click", () => select(robot.name));
    });
  }

  function chip(text, cls) {
    const span = document.createElement("span");
    span.className = "chip" + (cls ? " " + cls : "");
    span.textContent = text;
    return span;
  }

  function drawList(robots) {
    const list = $("robots");
    list.textContent = "";
    for (const robot of robots) {
      const li = document.createElement("li");
      li.dataset.robot = robot.name;
      if (robot.name === selected) li.className = "selected";
      const name = document.createElement("span");
      name.className = "name";
      name.textContent = robot.name;
      li.append(name, chip(robot.online ? "online" : "offline", robot.online ? "ok" : "bad"));
      if (robot.driving) li.append(chip("driving", "warn"));
      if (robot.estop) li.append(chip("e-stopped", "bad"));
      if (robot.battery !== null && robot.battery !== undefined) {
        li.append(chip(`battery ${Math.round(robot.battery)} %`, robot.battery < 20 ? "bad" : ""));
      }
      li.addEventListener("click", () => select(robot.name));
      list.appendChild(li);
    }
  }

  function showSelected() {
    const robot = lastLab && lastLab.robots.find((r) => r.name === selected);
    $("robot-detail").hidden = !robot;
    if (!robot) return;
    $("robot-name").textContent = robot.name;
    $("robot-pose").textContent = robot.pose
      ? `x ${robot.pose.x.toFixed(2)} m, y ${robot.pose.y.toFixed(2)} m, heading ${(robot.pose.yaw * 180 / Math.PI).toFixed(0)}°`
      : "no pose";
    $("robot-reset").hidden = !(canRun && robot.sim);
    const img = $("robot-camera");
    if (robot.camera && d.mjpegUrl && img.dataset.camera !== robot.camera) {
      const [name, cam] = robot.camera.split("/");
      img.dataset.camera = robot.camera;
      img.alt = `Live view of ${robot.name}`;
      img.src = d.mjpegUrl.replace("ROBOT", encodeURIComponent(name)).replace("CAMERA", encodeURIComponent(cam)) + "?fps=10";
    }
  }

  function select(name) {
    selected = name;
    $("robot-message").textContent = "";
    if (lastLab) { drawRobots(lastLab.robots); drawList(lastLab.robots); }
    showSelected();
  }

  async function pollLab() {
    if (labBusy) return;
    labBusy = true;
    try {
      const lab = await api("GET", d.labUrl);
      lastLab = lab;
      drawMap(lab.map);
      drawRobots(lab.robots);
      drawList(lab.robots);
      showSelected();
      const level = lab.lights && lab.lights.level;
      $("lights").textContent = level === null || level === undefined ? "lights —" : `lights ${level}`;
      $("running").textContent = lab.job ? `job ${lab.job.id} ${lab.job.state}` : "no job running";
      $("running").className = "chip" + (lab.job ? " warn" : "");
    } catch (e) {
      $("running").textContent = "lab unavailable: " + e.message;
    } finally {
      labBusy = false;
    }
  }

  const fmtTime = (t) => new Date(t * 1000).toLocaleTimeString();
  const stateClass = (s) => (s === "success" || s === "ok" || s === "completed" ? "ok"
    : s === "queued" || s === "evaluating" || s === "waiting" ? "warn" : "bad");

  async function pollJobs() {
    try {
      const jobs = await api("GET", d.jobsUrl);
      const list = $("jobs");
      list.textContent = "";
      for (const job of jobs) {
        const li = document.createElement("li");
        li.dataset.job = job.id;
        if (job.id === selectedJob) li.className = "selected";
        li.append(`#${job.id} ${job.experiment} × ${job.repetitions} · ${job.agent} `, chip(job.state, stateClass(job.state)));
        li.addEventListener("click", () => { selectedJob = job.id; pollJobs(); });
        list.appendChild(li);
      }
      if (selectedJob === null && jobs.length) selectedJob = jobs[0].id;
      if (selectedJob !== null) await showJob(selectedJob);
    } catch (e) { /* shown by the next successful poll */ }
  }

  async function showJob(id) {
    const job = await api("GET", `${d.jobsUrl}/${id}`);
    $("job-detail").hidden = false;
    $("job-title").textContent = `Job ${job.id}: ${job.experiment} with ${job.agent} — ${job.state}`;
    $("job-title").dataset.state = job.state;
    $("job-reason").textContent = job.reason;
    const running = job.state === "queued" || job.state === "evaluating";
    $("job-abort").hidden = !(canRun && running);
    const last = job.steps[job.steps.length - 1];
    $("job-confirm").hidden = !(canRun && job.state === "evaluating" && last && last.state === "waiting");
    const steps = $("job-steps");
    steps.textContent = "";
    for (const s of job.steps) {
      const li = document.createElement("li");
      const at = document.createElement("span");
      at.className = "at";
      at.textContent = fmtTime(s.at);
      li.append(at, `${s.step}${s.episode ? " (episode " + s.episode + ")" : ""} `, chip(s.state, stateClass(s.state)),
                s.reason ? ` ${s.reason}` : "");
      steps.appendChild(li);
    }
    const body = $("job-episodes");
    body.textContent = "";
    for (const e of job.episodes) {
      const tr = document.createElement("tr");
      tr.dataset.state = e.state;
      for (const v of [e.index, e.state, e.termination || "", e.reason]) {
        const td = document.createElement("td");
        td.textContent = v;
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
  }

  async function fillForm() {
    const form = $("run-form");
    if (!form) return;
    try {
      const [experiments, agents] = await Promise.all([api("GET", d.experimentsUrl), api("GET", d.agentsUrl)]);
      for (const [select, items, label] of [[$("run-experiment"), experiments, (x) => `${x.title} (${x.id})`],
                                             [$("run-agent"), agents, (x) => `${x.id} (${x.kind})`]]) {
        select.textContent = "";
        for (const item of items) {
          const opt = document.createElement("option");
          opt.value = item.id;
          opt.textContent = label(item);
          select.appendChild(opt);
        }
      }
    } catch (e) {
      $("run-message").textContent = e.message;
    }
    form.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      $("run-message").textContent = "";
      try {
        const job = await api("POST", d.jobsUrl, { experiment: $("run-experiment").value, agent: $("run-agent").value,
                                                   repetitions: Number($("run-repetitions").value) });
        selectedJob = job.id;
        $("run-message").textContent = `Job ${job.id} queued.`;
        pollJobs();
      } catch (e) {
        $("run-message").textContent = e.message;
      }
    });
  }

  $("estop-all").addEventListener("click", async () => {
    try {
      const r = await api("POST", d.estopUrl);
      $("estop-message").textContent = `E-stop sent to ${r.robots.join(", ") || "no robot"} at ${fmtTime(Date.now() / 1000)}.`;
    } catch (e) { $("estop-message").textContent = `E-stop failed: ${e.message}`; }
  });
  $("robot-reset").addEventListener("click", async () => {
    try {
      await api("POST", `${d.labUrl}/robots/${encodeURIComponent(selected)}/reset`);
      $("robot-message").textContent = `${selected} is back at its start pose.`;
    } catch (e) { $("robot-message").textContent = e.message; }
  });
  $("job-abort").addEventListener("click", async () => {
    try { await api("POST", `${d.jobsUrl}/${selectedJob}/abort`); pollJobs(); } catch (e) { $("job-reason").textContent = e.message; }
  });
  $("job-confirm").addEventListener("click", async () => {
    try { await api("POST", `${d.jobsUrl}/${selectedJob}/confirm`); pollJobs(); } catch (e) { $("job-reason").textContent = e.message; }
  });

  fillForm();
  pollLab();
  pollJobs();
  setInterval(pollLab, Number(d.pollMs) || 200);
  setInterval(pollJobs, 1000);
})();
