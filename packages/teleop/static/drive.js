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
    robot: root.dataset.robot, camera: root.dataset.camera, stateUrl: root.dataset.stateUrl,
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
  // The lease belongs to this connection (this tab), not to the user: only the socket's state
  // says whether it is ours ("yours"); the REST poll can only show that it no longer is.
  const iDrive = () => state.connected && state.yours;
  function render(s) {
    state.holder = s.lease.holder;
    if ("yours" in s.lease) state.yours = s.lease.yours;
    else if (s.lease.holder !== cfg.user) state.yours = false;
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
  // The join's answer can arrive after a newer "state" event (the join waits for the robot's
  // state while a quick acquire is broadcast): then it is older news and must not undo "yours".
  let newerState = false;
  socket.on("connect", () => {
    state.connected = true;
    newerState = false;
    socket.emit("join", { robot: cfg.robot }, (ack) => { if (ack && ack.ok && !newerState) render(ack.state); });
  });
  socket.on("disconnect", () => {
    state.connected = false; state.yours = false; moving = false; setHold("disconnected from the dashboard", true);
  });
  socket.on("state", (s) => { newerState = true; render(s); });
  ui.acquire.addEventListener("click", () => socket.emit("acquire", { robot: cfg.robot }, show));
  ui.release.addEventListener("click", () => { sendStop(); socket.emit("release", { robot: cfg.robot }, show); });
  ui.takeover.addEventListener("click", () => socket.emit("takeover", { robot: cfg.robot }, show));
  ui.clear.addEventListener("click", () => socket.emit("clear_estop", { robot: cfg.robot }, show));
  if (ui.reset) ui.reset.addEventListener("click", () => socket.emit("reset", { robot: cfg.robot }, show));
  function estop() { input.keys.clear(); input.joystick = null; sendStop(); socket.emit("estop", { robot: cfg.robot }, show); }
  ui.estop.addEventListener("click", estop);

  setInterval(async () => { // measured velocity and pose, 5 times a second
    try { render(await window.dashboard.api("GET", cfg.stateUrl)); } catch (e) { /* shown by the socket state */ }
  }, 200);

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
  window.teleop = { cfg, state, input, video };
})();
