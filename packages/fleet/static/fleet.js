// The Fleet page: polls GET /api/fleet/robots (one request at a time, none while the tab is
// hidden) and shows one card per robot, offline and e-stopped first (the server's order),
// filtered by name and state here. Every value goes in with textContent.
(function () {
  "use strict";
  const root = document.getElementById("fleet");
  if (!root) return;
  const $ = (id) => document.getElementById(id);
  const url = root.dataset.snapshotUrl;
  const pollMs = Math.max(500, Number(root.dataset.pollMs) || 2000);
  const LABELS = { online: "Online", offline: "Offline", estop: "E-STOP" };
  let last = null, busy = false, timer = null;

  function duration(seconds) {
    const s = Math.max(0, Math.round(seconds));
    if (s < 60) return s + " s";
    if (s < 3600) return Math.floor(s / 60) + " min";
    if (s < 86400) return Math.floor(s / 3600) + " h " + Math.floor((s % 3600) / 60) + " min";
    return Math.floor(s / 86400) + " d";
  }

  function clock(unix) {
    return new Date(unix * 1000).toLocaleTimeString();
  }

  function matches(robot) {
    const text = $("fleet-search").value.trim().toLowerCase();
    const state = $("fleet-state").value;
    if (text && !robot.name.toLowerCase().includes(text)) return false;
    if (state === "attention") return robot.state !== "online";
    return !state || robot.state === state;
  }

  function fact(dl, term, value, cls) {
    const dt = document.createElement("dt");
    dt.textContent = term;
    const dd = document.createElement("dd");
    dd.textContent = value;
    if (cls) dd.className = cls;
    dl.append(dt, dd);
  }

  function cameraText(camera) {
    if (!camera) return "none";
    if (camera.fps !== null) {
      return camera.fps.toFixed(camera.fps < 10 ? 1 : 0) + " fps" +
        (camera.age_ms !== null ? ", newest " + Math.round(camera.age_ms) + " ms old" : "");
    }
    return "not streaming (nobody watching)";
  }

  function card(robot, now) {
    const li = document.createElement("li");
    li.className = "card fleet-robot";
    li.dataset.robot = robot.name;
    li.dataset.state = robot.state;
    const head = document.createElement("header");
    const h2 = document.createElement("h2");
    h2.textContent = robot.name;
    const chip = document.createElement("span");
    chip.className = "fleet-state";
    chip.textContent = LABELS[robot.state] || robot.state;
    head.append(h2, chip);
    const dl = document.createElement("dl");
    dl.className = "fleet-facts";
    fact(dl, robot.online ? "Online" : "Offline", "for " + duration(now - robot.since) + " (since " + clock(robot.since) + ")", "fleet-since");
    if (!robot.online && robot.error) fact(dl, "Why", robot.error, "fleet-error-text");
    fact(dl, "E-stop", robot.estop === null ? "unknown" : robot.estop ? "engaged" + (robot.estop_reason ? ": " + robot.estop_reason : "") : "released", "fleet-estop");
    fact(dl, "Battery", robot.battery === null ? "—" : robot.battery.toFixed(0) + " %", "fleet-battery");
    if (robot.online) fact(dl, "Moving", robot.moving === null ? "unknown" : robot.moving ? "yes" : "no", "fleet-moving");
    fact(dl, "Link", robot.latency_ms === null ? "—" : robot.latency_ms.toFixed(1) + " ms round trip", "fleet-latency");
    fact(dl, "Camera", cameraText(robot.camera), "fleet-camera");
    li.append(head, dl);
    const links = document.createElement("div");
    links.className = "fleet-links";
    if (robot.urls.drive) {
      const a = document.createElement("a");
      a.className = "fleet-drive";
      a.href = robot.urls.drive;
      a.textContent = "Drive";
      links.append(a);
    }
    if (robot.urls.camera) {
      const a = document.createElement("a");
      a.className = "fleet-camera-link";
      a.href = robot.urls.camera;
      a.target = "_blank";
      a.rel = "noopener";
      a.textContent = "Camera";
      links.append(a);
    }
    if (links.childElementCount) li.append(links);
    return li;
  }

  function render() {
    if (!last) return;
    const c = last.counts;
    $("fleet-counts").textContent = last.robots.length + " robots: " + c.online + " online, " +
      c.estop + " e-stopped, " + c.offline + " offline";
    const shown = last.robots.filter(matches);
    $("fleet-robots").replaceChildren(...shown.map((r) => card(r, last.generated_at)));
    $("fleet-empty").hidden = shown.length > 0 || last.robots.length === 0;
    $("fleet-fresh").textContent = last.robots.length ? "State of " + clock(last.generated_at) +
      ", read every " + last.period_s + " s." : "No robot is linked to this dashboard.";
  }

  async function poll() {
    timer = null;
    if (busy || document.hidden) return;
    busy = true;
    try {
      last = await window.dashboard.api("GET", url);
      $("fleet-error").hidden = true;
      render();
    } catch (err) {
      $("fleet-error").textContent = "Could not read the fleet: " + err.message;
      $("fleet-error").hidden = false;
    } finally {
      busy = false;
      if (!document.hidden) timer = setTimeout(poll, pollMs);
    }
  }

  $("fleet-search").addEventListener("input", render);
  $("fleet-state").addEventListener("change", render);
  $("fleet-filters").addEventListener("submit", (e) => e.preventDefault());
  document.addEventListener("visibilitychange", () => {
    if (!document.hidden && timer === null && !busy) poll();
  });
  poll();
})();
