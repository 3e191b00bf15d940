// The drive page. Safety rules, in order of importance:
// - motion only while an input is held (joystick touched, key down, gamepad deadman button);
// - an explicit stop on release, window blur, hidden tab, page unload and socket disconnect;
// - motion is held (and a stop sent) while the video is stale or the round trip is too slow;
// - the server checks the lease and validates; the robot agent's deadman is the backstop.
(function () {
  "use strict";
  const root = document.getElementById("drive");
  if (!root) return;
  const cfg = {
    robot: root.dataset.robot, camera: root.dataset.camera, recordingsUrl: root.dataset.recordingsUrl,
    user: root.dataset.user, canDrive: root.dataset.canDrive === "true", canOverride: root.dataset.canOverride === "true",
    maxSpeed: Number(root.dataset.maxSpeed), maxTurn: Number(root.dataset.maxTurn),
    staleMs: Number(root.dataset.staleMs), maxRttMs: Number(root.dataset.maxRttMs), rateHz: Number(root.dataset.rateHz),
  };
  const $ = (id) => document.getElementById(id);
  const ui = {
    lease: $("lease-text"), acquire: $("acquire"), release: $("release"), takeover: $("takeover"),
    clear: $("clear-estop"), estop: $("estop"), estopNote: $("estop-note"), requests: $("requests"), joystick: $("joystick"),
    speed: $("speed"), speedValue: $("speed-value"), commanded: $("commanded"), acked: $("acked"),
    measured: $("measured"), rtt: $("rtt"), reset: $("reset"), hold: $("hold-reason"), age: $("video-age"), fps: $("video-fps"),
    record: $("record"), recordStatus: $("record-status"), recordings: $("recordings"), recordingsEmpty: $("recordings-empty"),
  };
  const socket = window.io("/teleop", window.dashboard.socketOptions());
  const state = { holder: null, yours: false, estop: false, connected: false };
  const input = { joystick: null, keys: new Set(), gamepad: null };
  let seq = 0;
  let moving = false; // whether the last thing we sent was motion

  // --- video ---------------------------------------------------------------------------------
  const video = cfg.camera ? new window.CameraView($("drive-camera"), cfg.camera, {
    offline: document.querySelector(".drive-video .camera-offline"),
    onFrame: (v) => { ui.age.textContent = `${Math.round(v.ageMs)} ms`; ui.fps.textContent = `${v.fps.toFixed(1)} fps`; },
  }) : null;

  // --- lease and state -----------------------------------------------------------------------
  // The state comes pushed over this socket (5 times a second, and at once after a change), each
  // time saying whether the lease is this connection's ("yours": the lease belongs to a tab, not a
  // user). Events are handled concurrently on the server, so an answer or a push read before a
  // Take control can arrive after it: every state carries the number of its lease read (rev), and
  // an older one than the newest seen is old news, never rendered (it would undo "You are driving").
  const iDrive = () => state.connected && state.yours;
  let newestRev = -1;
  function render(s) {
    const rev = s.lease && typeof s.lease.rev === "number" ? s.lease.rev : null;
    if (rev !== null) {
      if (rev < newestRev) return;
      newestRev = rev;
    }
    state.holder = s.lease.holder;
    state.yours = !!s.lease.yours;
    state.estop = !!s.estop;
    ui.lease.textContent = !s.online ? `${cfg.robot} is offline`
      : iDrive() ? "You are driving."
      : s.lease.holder === cfg.user ? "You are driving in another window."
      : s.lease.holder ? `${s.lease.holder} is driving.`
      : "Nobody is driving.";
    ui.lease.dataset.holder = s.lease.holder || "";
    ui.acquire.hidden = !cfg.canDrive || iDrive();
    ui.acquire.textContent = s.lease.holder && !iDrive() ? "Ask for control" : "Take control";
    ui.release.hidden = !iDrive();
    ui.takeover.hidden = !cfg.canOverride || !s.lease.holder || iDrive();
    ui.clear.hidden = !cfg.canOverride || !state.estop;
    if (ui.reset) ui.reset.hidden = !iDrive();
    telemetry(s.telemetry || {});
    ui.estop.dataset.engaged = String(state.estop);
    ui.estop.textContent = state.estop ? "E-STOP ENGAGED" : "STOP";
    ui.estopNote.hidden = !state.estop;
    ui.estopNote.textContent = state.estop ? `${s.estop_reason || "E-stop engaged"}. `
      + (cfg.canOverride ? "Press Clear e-stop to drive again." : "An operator (teleop.override) can clear it.") : "";
    ui.joystick.dataset.enabled = String(iDrive());
    ui.requests.replaceChildren(...(s.lease.requests || []).map((name) => {
      const li = document.createElement("li");
      li.textContent = `${name} asks for control `;
      if (iDrive() || cfg.canOverride) {
        const b = document.createElement("button");
        b.type = "button"; b.className = "secondary"; b.textContent = "Grant"; b.dataset.grant = name;
        b.addEventListener("click", () => socket.emit("grant", { robot: cfg.robot, to: name }, show));
        li.append(b);
      }
      return li;
    }));
    ui.measured.textContent = s.measured ? `${num(s.measured.v)} m/s · ${num(s.measured.omega)} rad/s` : "—";
    if (state.estop) ui.acked.textContent = "stopped (e-stop)";
    map.show(s.online ? s.pose : null);
    leds.render(s.leds);
    record.render(s.recording || null);
  }
  const num = (x) => (typeof x === "number" ? x.toFixed(2) : "—");
  function telemetry(t) { // what the robot measures, as it reports it (fields it lacks read "—")
    const w = t.wheels || {}, imu = t.imu || {}, tof = t.tof;
    $("tm-wheels").textContent = `left ${num(w.left)} · right ${num(w.right)}`;
    const range = tof && typeof tof === "object" ? tof.range : tof;
    $("tm-tof").textContent = typeof range === "number" ? `${range.toFixed(2)} m` : "—";
    const gyro = imu.angular_velocity, yawRate = Array.isArray(gyro) ? gyro[2] : gyro && gyro.z;
    $("tm-imu").textContent = typeof yawRate === "number" ? `yaw rate ${yawRate.toFixed(2)} rad/s` : "—";
    const b = (t.battery || {}).percentage;
    $("tm-battery").textContent = typeof b === "number" ? `${b.toFixed(0)} %` : "—";
  }
  function show(ack) {
    if (ack && ack.ok === false) setHold(ack.error.message, true);
    // events run concurrently on the server: a state event may have missed this connection
    if (ack && ack.state) render(ack.state);
  }
  socket.on("connect", () => {
    state.connected = true;
    newestRev = -1; // a new connection (perhaps to a restarted dashboard) counts afresh
    socket.emit("join", { robot: cfg.robot }, (ack) => { if (ack && ack.ok) render(ack.state); });
  });
  socket.on("disconnect", () => {
    state.connected = false; state.yours = false; moving = false; setHold("disconnected from the dashboard", true);
  });
  socket.on("state", render);
  ui.acquire.addEventListener("click", () => socket.emit("acquire", { robot: cfg.robot }, show));
  ui.release.addEventListener("click", () => { sendStop(); socket.emit("release", { robot: cfg.robot }, show); });
  ui.takeover.addEventListener("click", () => socket.emit("takeover", { robot: cfg.robot }, show));
  ui.clear.addEventListener("click", () => socket.emit("clear_estop", { robot: cfg.robot }, show));
  if (ui.reset) ui.reset.addEventListener("click", () => socket.emit("reset", { robot: cfg.robot }, show));
  function estop() { input.keys.clear(); input.joystick = null; sendStop(); socket.emit("estop", { robot: cfg.robot }, show); }
  ui.estop.addEventListener("click", estop);

  // --- the map: the robot and its trail -------------------------------------------------------
  const map = (function () {
    const svg = $("drive-map"), note = $("map-note"), data = $("drive-map-data");
    if (!svg || !data || !window.MapView) return { show() {} };
    const gd1 = JSON.parse(data.textContent);
    window.MapView.draw(svg, gd1);
    const TRAIL_MAX = 1500, MIN_STEP_M = 0.01, JUMP_M = 0.5; // 5 min at 5 Hz; a jump is a reset, not a drive
    let trail = [], line = null, marker = null, lost = 0;
    function clear() { trail = []; if (line) { line.remove(); line = null; } }
    $("clear-trail").addEventListener("click", clear);
    function show(pose) {
      if (!pose) { // hidden only after a second without a position, not for one late push
        if (++lost >= 5) { // (an <svg> has no .hidden property: the attribute, which the CSS hides)
          svg.toggleAttribute("hidden", true); note.hidden = false;
          note.textContent = `${cfg.robot} reports no position right now: the map is hidden until it does.`;
        }
        return;
      }
      lost = 0; svg.toggleAttribute("hidden", false); note.hidden = true;
      const last = trail[trail.length - 1];
      const step = last ? Math.hypot(pose.x - last.x, pose.y - last.y) : Infinity;
      if (step > JUMP_M && last) clear();
      if (step >= MIN_STEP_M) {
        trail.push({ x: pose.x, y: pose.y });
        if (trail.length > TRAIL_MAX) trail.shift();
        if (line) line.remove();
        line = window.MapView.path(svg, gd1, trail, "#1f6feb", null, { dot: false }); // the marker shows the end
        if (marker) svg.appendChild(marker); // the robot above its trail
      }
      marker = window.MapView.robot(svg, gd1, pose, "#1f6feb", marker);
      svg.dataset.trail = String(trail.length);
      svg.dataset.pose = `${pose.x.toFixed(3)},${pose.y.toFixed(3)},${pose.yaw.toFixed(3)}`;
    }
    return { show };
  })();

  // --- LEDs: the driver sets them; everyone sees what the robot reports -----------------------------
  const leds = (function () {
    const shown = $("led-shown"), note = $("led-note"), presets = document.querySelectorAll(".led-preset");
    const picker = $("led-colour"), apply = $("led-apply");
    const NAMES = ["front_left", "back_left", "center", "back_right", "front_right"];
    const hex = (c) => "#" + ["r", "g", "b"].map((k) => Math.round(255 * Math.max(0, Math.min(1, Number(c[k]) || 0)))
      .toString(16).padStart(2, "0")).join("");
    const rgb = (h) => ({ r: parseInt(h.slice(1, 3), 16) / 255, g: parseInt(h.slice(3, 5), 16) / 255, b: parseInt(h.slice(5, 7), 16) / 255 });
    presets.forEach((b) => { b.querySelector(".led-swatch").style.background = b.dataset.colour; }); // the CSP forbids inline styles
    function set(colour) {
      const all = Object.fromEntries(NAMES.map((n) => [n, rgb(colour)]));
      note.textContent = "Setting the LEDs…";
      socket.emit("leds", { robot: cfg.robot, leds: all }, (ack) => {
        note.textContent = ack && ack.ok ? `Set to ${colour}.` : `Not set: ${ack ? ack.error.message : "no answer"}`;
      });
    }
    presets.forEach((b) => b.addEventListener("click", () => set(b.dataset.colour)));
    if (apply) apply.addEventListener("click", () => set(picker.value));
    let driving = null;
    function render(reported) {
      if (!shown) return;
      if (reported && typeof reported === "object") {
        const names = NAMES.filter((n) => reported[n] && typeof reported[n] === "object");
        shown.replaceChildren(...names.map((n) => {
          const dot = document.createElement("span");
          dot.className = "led-swatch"; dot.style.background = hex(reported[n]); dot.title = n; dot.dataset.led = n; dot.dataset.colour = hex(reported[n]);
          return dot;
        }));
        if (!names.length) shown.textContent = "all off";
      }
      if (apply && driving !== iDrive()) { // enabled for the driver only (the server checks it again)
        driving = iDrive();
        presets.forEach((b) => { b.disabled = !driving; });
        picker.disabled = apply.disabled = !driving;
        note.textContent = driving ? "The LEDs change for everyone who sees the robot." : "Take control to set the LEDs.";
      }
    }
    return { render };
  })();

  // --- recording this drive (rerun .rrd), and the robot's recordings ------------------------------
  const record = (function () {
    let current = null;
    const mib = (n) => `${(n / 2 ** 20).toFixed(1)} MiB`;
    function render(rec) {
      const was = current;
      current = rec;
      if (ui.record) {
        ui.record.hidden = !iDrive() && !rec;
        ui.record.textContent = rec ? "■ Stop recording" : "● Record";
        ui.record.dataset.recording = String(!!rec);
        ui.record.disabled = !!rec && !iDrive();
      }
      if (ui.recordStatus) ui.recordStatus.textContent = rec ? `Recording (${rec.user}): ${Math.round(rec.duration_s)} s · ${rec.frames} frames · ${mib(rec.size)}` : "";
      if ((was && !rec) || (!was && rec)) list(); // one started or ended: the list changed
    }
    if (ui.record) ui.record.addEventListener("click", () => {
      const event = current ? "record_stop" : "record_start";
      socket.emit(event, { robot: cfg.robot }, (ack) => {
        if (ack && ack.ok === false) ui.recordStatus.textContent = `Not recorded: ${ack.error.message}`;
        list();
      });
    });
    const when = (t) => new Date(t * 1000).toLocaleString();
    function link(text, href, cls) {
      const a = document.createElement("a");
      a.href = href; a.textContent = text; a.className = cls;
      return a;
    }
    async function list() {
      let items;
      try { items = await window.dashboard.api("GET", cfg.recordingsUrl); } catch (e) { return; }
      ui.recordingsEmpty.hidden = items.length > 0;
      ui.recordings.replaceChildren(...items.map((r) => {
        const li = document.createElement("li");
        li.className = "recording"; li.dataset.recording = r.id;
        const what = document.createElement("span");
        what.textContent = `${when(r.started)} · ${r.user} · ${Math.round(r.duration_s)} s · ${r.frames} frames · ${mib(r.size)}`
          + (r.recording ? " · recording…" : r.stopped_because && r.stopped_because !== "stopped" ? ` · stopped: ${r.stopped_because}` : "");
        const actions = document.createElement("span");
        actions.className = "row recording-actions";
        if (!r.recording) actions.append(link("Download", r.urls.file, "button secondary recording-download"));
        if (r.urls.viewer) {
          const v = link("Open in viewer", r.urls.viewer, "button secondary recording-viewer");
          v.target = "_blank"; v.rel = "noopener";
          actions.append(v);
        }
        if (r.urls.delete) {
          const b = document.createElement("button");
          b.type = "button"; b.className = "secondary recording-delete"; b.textContent = "Delete";
          b.addEventListener("click", async () => {
            if (!window.confirm(`Delete the recording of ${when(r.started)}?`)) return;
            try { await window.dashboard.api("DELETE", r.urls.delete); } catch (e) { window.alert(e.message); }
            list();
          });
          actions.append(b);
        }
        li.append(what, actions);
        return li;
      }));
    }
    list();
    return { render, list };
  })();

  // --- inputs --------------------------------------------------------------------------------
  ui.speedValue.textContent = Number(ui.speed.value).toFixed(2);
  ui.speed.addEventListener("input", () => { ui.speedValue.textContent = Number(ui.speed.value).toFixed(2); });
  const speed = () => Math.min(Number(ui.speed.value), cfg.maxSpeed);
  const turn = () => cfg.maxTurn * Math.min(1, speed() / cfg.maxSpeed + 0.3);

  if (window.nipplejs) {
    const stick = window.nipplejs.create({ zone: ui.joystick, mode: "dynamic", color: "#1f6feb", size: 140 });
    stick.on("move", (evt, data) => {
      if (!data || !data.vector) return;
      const force = Math.min(1, data.force || 0);
      input.joystick = { v: data.vector.y * force, w: -data.vector.x * force };
    });
    stick.on("end", () => { input.joystick = null; sendStop(); });
  }
  const KEYS = { KeyW: [1, 0], ArrowUp: [1, 0], KeyS: [-1, 0], ArrowDown: [-1, 0],
                 KeyA: [0, 1], ArrowLeft: [0, 1], KeyD: [0, -1], ArrowRight: [0, -1] };
  const ESTOP_KEYS = new Set(["Space", "Escape"]);
  window.addEventListener("keydown", (e) => {
    if (ESTOP_KEYS.has(e.code) && !e.target.closest("input, textarea, select")) {
      e.preventDefault(); // Space would also "click" a focused button
      if (!e.repeat) estop();
      return;
    }
    if (!KEYS[e.code] || e.target.closest("input, textarea, select")) return;
    e.preventDefault();
    input.keys.add(e.code);
  });
  window.addEventListener("keyup", (e) => {
    // a focused button is "clicked" on Space's keyup: never let the e-stop key clear the e-stop
    if (ESTOP_KEYS.has(e.code) && !e.target.closest("input, textarea, select")) { e.preventDefault(); return; }
    if (!KEYS[e.code]) return;
    input.keys.delete(e.code);
    if (!input.keys.size) sendStop();
  });
  function pollGamepad() {
    const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter(Boolean) : [];
    const pad = pads[0];
    if (!pad) { input.gamepad = null; return; }
    const deadman = pad.buttons[0] && pad.buttons[0].pressed; // hold A to drive
    const dz = (x) => (Math.abs(x) < 0.1 ? 0 : x);
    const next = deadman ? { v: -dz(pad.axes[1] || 0), w: -dz(pad.axes[0] || 0) } : null;
    if (input.gamepad && !next) sendStop();
    input.gamepad = next;
  }

  function current() { // the held input, scaled; null when nothing is held
    if (input.joystick) return input.joystick;
    if (input.keys.size) {
      let v = 0, w = 0;
      input.keys.forEach((k) => { v += KEYS[k][0]; w += KEYS[k][1]; });
      return { v: Math.max(-1, Math.min(1, v)), w: Math.max(-1, Math.min(1, w)) };
    }
    return input.gamepad;
  }

  // --- holds ---------------------------------------------------------------------------------
  // The round trip to the dashboard is measured all the time (a light ping every 250 ms, and
  // every drive answer), so a hold for a slow link clears by itself: motion resumes once every
  // answer has been fast for RECOVER_MS and nothing is left unanswered for longer than the bound.
  const PING_MS = 250, RECOVER_MS = 1000;
  const rtt = { last: null, slowMs: null, slowAt: -Infinity, pending: new Set() };
  function measured(ms) {
    rtt.last = ms;
    ui.rtt.textContent = isFinite(ms) ? `${ms.toFixed(0)} ms` : "no answer";
    if (ms > cfg.maxRttMs) { rtt.slowMs = ms; rtt.slowAt = performance.now(); }
  }
  function timed(event, data, onAnswer) { // emit, measure the round trip, and count it as pending
    const sent = performance.now();
    rtt.pending.add(sent);
    socket.timeout(2000).emit(event, data, (err, ack) => {
      rtt.pending.delete(sent);
      measured(err ? Infinity : performance.now() - sent);
      if (onAnswer) onAnswer(err, ack);
    });
  }
  setInterval(() => { if (state.connected) timed("ping", { robot: cfg.robot }); }, PING_MS);
  function slowLink() { // why the link is slow, or null once it has been healthy for RECOVER_MS
    const now = performance.now();
    const oldest = rtt.pending.size ? Math.min(...rtt.pending) : now;
    if (now - oldest > cfg.maxRttMs) { rtt.slowMs = now - oldest; rtt.slowAt = now; }
    if (now - rtt.slowAt >= RECOVER_MS) return null;
    const waited = now - oldest > cfg.maxRttMs ? `no answer for ${Math.round(now - oldest)} ms`
      : isFinite(rtt.slowMs) ? `${Math.round(rtt.slowMs)} ms round trip` : "no answer";
    return `commands are slow (${waited}); resuming once answers stay under ${Math.round(cfg.maxRttMs)} ms for ${RECOVER_MS / 1000} s`;
  }
  function localHold() {
    if (!state.connected) return "disconnected from the dashboard; reconnecting…";
    if (state.estop) return cfg.canOverride ? "e-stop engaged; press Clear e-stop to drive again"
      : "e-stop engaged; an operator (teleop.override) must clear it";
    if (video && video.ageMs > cfg.staleMs) {
      return isFinite(video.ageMs) ? `video is stale (${Math.round(video.ageMs)} ms old); waiting for fresh frames` : "waiting for video";
    }
    return slowLink();
  }
  function setHold(reason, force) {
    ui.hold.hidden = !reason;
    ui.hold.textContent = reason ? `Holding: ${reason}` : "";
    root.dataset.hold = reason || "";
    if (reason && (force || moving)) sendStop();
  }

  // --- sending -------------------------------------------------------------------------------
  function sendStop() {
    if (!state.connected) return;
    moving = false;
    ui.commanded.textContent = "0.00 m/s · 0.00 rad/s";
    ui.acked.textContent = "stopped"; // an older answer is not what the robot does now
    socket.emit("stop", { robot: cfg.robot, seq }); // no drive command up to seq may follow it
  }
  function tick() {
    pollGamepad();
    const held = current();
    if (!held || !iDrive()) {
      if (moving) sendStop();
      setHold(iDrive() ? localHold() : null, false);
      return;
    }
    const reason = localHold();
    setHold(reason, false);
    if (reason) return;
    const v = held.v * speed(), omega = held.w * turn();
    const mySeq = ++seq;
    moving = v !== 0 || omega !== 0;
    ui.commanded.textContent = `${num(v)} m/s · ${num(omega)} rad/s`;
    timed("drive", { robot: cfg.robot, v, omega, seq: mySeq }, (err, ack) => {
      if (err || !moving) return; // no answer (measured as such), or stopped since: not what the robot does now
      if (!ack.ok) { ui.acked.textContent = ack.error.message; return; }
      if (ack.superseded) return; // a newer command (or a stop) was handled first
      ui.acked.textContent = ack.held ? `held: ${ack.held}` : `${num(ack.applied.v)} m/s · ${num(ack.applied.omega)} rad/s`;
      if (ack.held) setHold(ack.held, false);
    });
  }
  setInterval(tick, 1000 / cfg.rateHz);

  // stop whenever the page may lose the user's attention
  window.addEventListener("blur", () => { input.keys.clear(); input.joystick = null; sendStop(); });
  document.addEventListener("visibilitychange", () => { if (document.hidden) { input.keys.clear(); input.joystick = null; sendStop(); } });
  window.addEventListener("pagehide", sendStop);
  window.addEventListener("beforeunload", sendStop);
  window.teleop = { cfg, state, input, video, record };
})();
