// CameraView: one camera's stamped frames over Socket.IO (namespace /camera), shown in an <img>.
// Each frame is acknowledged only once it is decoded, so the server always sends the newest
// frame next and a slow device never builds a backlog. Shared by the camera and teleop pages.
(function () {
  "use strict";
  const STALE_MS = 2000;

  // Offset between this browser's clock and the dashboard's, from the shell's ping.
  const clock = { offset: 0, rtt: null };
  function measureClock() {
    const socket = window.dashboard && window.dashboard.socket;
    if (!socket || !socket.connected) return;
    const sent = Date.now();
    socket.timeout(2000).emit("ping", sent, (err, ack) => {
      if (err || !ack || !ack.ok) return;
      const now = Date.now();
      clock.rtt = now - sent;
      clock.offset = ack.t * 1000 - (sent + clock.rtt / 2); // dashboard - browser, ms
    });
  }
  setInterval(measureClock, 2000);
  setTimeout(measureClock, 300);

  class CameraView {
    constructor(img, camera, { onFrame, offline, maxFps } = {}) {
      this.img = img;
      this.camera = camera;
      this.onFrame = onFrame || (() => {});
      this.offlineEl = offline;
      this.lastFrameAt = 0;
      this.lastAge = null;
      this.frames = [];
      this.url = null;
      this.socket = window.io("/camera", window.dashboard.socketOptions());
      this.socket.on("connect", () => this.socket.emit("watch", { camera, max_fps: maxFps }, () => {}));
      this.socket.on("frame", (msg, ack) => this.show(msg, ack));
      this.timer = setInterval(() => this.checkStale(), 250);
    }

    show(msg, ack) {
      if (msg.camera !== this.camera) { if (ack) ack(); return; }
      const blob = new Blob([msg.data], { type: "image/jpeg" });
      const url = URL.createObjectURL(blob);
      this.img.onload = () => {
        if (this.url) URL.revokeObjectURL(this.url);
        this.url = url;
        const now = Date.now();
        // capture (agent clock) -> dashboard clock -> browser clock
        const captureBrowserMs = (msg.stamp - msg.clock_offset) * 1000 - clock.offset;
        this.lastAge = now - captureBrowserMs;
        this.lastFrameAt = now;
        this.frames.push(now);
        while (this.frames.length && now - this.frames[0] > 2000) this.frames.shift();
        this.img.dataset.seq = String(msg.seq);
        this.img.dataset.age = String(Math.round(this.lastAge));
        this.setOffline(false);
        this.onFrame(this);
        if (ack) ack(true);
      };
      this.img.onerror = () => { URL.revokeObjectURL(url); if (ack) ack(false); };
      this.img.src = url;
    }

    get fps() {
      if (this.frames.length < 2) return 0;
      return (this.frames.length - 1) * 1000 / (this.frames[this.frames.length - 1] - this.frames[0]);
    }

    get ageMs() { // how old the picture on screen is now
      if (!this.lastFrameAt || this.lastAge === null) return Infinity;
      return this.lastAge + (Date.now() - this.lastFrameAt);
    }

    checkStale() {
      this.setOffline(!this.lastFrameAt || Date.now() - this.lastFrameAt > STALE_MS);
    }

    setOffline(offline) {
      if (this.offlineEl) this.offlineEl.hidden = !offline;
      this.img.dataset.offline = offline ? "1" : "0";
    }
  }

  window.CameraView = CameraView;
  window.dashboardClock = clock;
})();
