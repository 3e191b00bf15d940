// The Cameras page: a stamped live view per camera, an MJPEG view on demand, fullscreen.
(function () {
  "use strict";
  document.querySelectorAll("section.camera").forEach((section) => {
    const id = section.dataset.camera;
    const stats = section.querySelector(".camera-stats");
    const view = new window.CameraView(section.querySelector(".camera-socket"), id, {
      offline: section.querySelector(".camera-offline"),
      onFrame: (v) => { stats.textContent = `${Math.round(v.ageMs)} ms · ${v.fps.toFixed(1)} fps`; },
    });
    section.querySelector(".camera-fullscreen").addEventListener("click", () => {
      if (document.fullscreenElement) document.exitFullscreen();
      else section.requestFullscreen().catch(() => {});
    });
    // MJPEG: loaded when opened, retried when the stream breaks (robot offline and back)
    const box = section.querySelector(".camera-mjpeg-box");
    const mjpeg = section.querySelector(".camera-mjpeg");
    const load = () => { mjpeg.removeAttribute("src"); mjpeg.src = mjpeg.dataset.src; };
    mjpeg.addEventListener("error", () => { if (box.open) setTimeout(load, 2000); });
    box.addEventListener("toggle", () => { if (box.open) load(); else mjpeg.removeAttribute("src"); });
    window.cameraViews = (window.cameraViews || []).concat([view]);
  });
})();
