// The IDE page: start/stop/restart services, follow their state, open them in a tab or here.
(function () {
  "use strict";
  const grid = document.querySelector(".ide-grid");
  if (!grid) return;
  const base = grid.dataset.servicesUrl;
  const frameBox = document.querySelector(".ide-frame-box");
  const frame = frameBox.querySelector(".ide-frame");

  function render(section, svc) {
    section.dataset.state = svc.state;
    section.querySelector(".ide-state").textContent = svc.state;
    const ready = svc.state === "ready";
    const running = svc.state === "ready" || svc.state === "starting";
    section.querySelector(".ide-start").disabled = running || svc.problems.length > 0;
    section.querySelector(".ide-stop").disabled = !running && svc.state !== "failed";
    section.querySelector(".ide-restart").disabled = !running;
    section.querySelector(".ide-inline").disabled = !ready;
    const open = section.querySelector(".ide-open");
    open.href = svc.url;
    open.setAttribute("aria-disabled", String(!ready));
    open.classList.toggle("disabled", !ready);
    const problems = section.querySelector(".ide-problems");
    problems.hidden = svc.problems.length === 0;
    problems.textContent = svc.problems.join("; ");
    const error = section.querySelector(".ide-error");
    error.hidden = !svc.error;
    error.textContent = svc.error ? "Last error: " + svc.error : "";
  }

  async function refresh() {
    try {
      const list = await window.dashboard.api("GET", base);
      for (const svc of list) {
        const section = grid.querySelector(`[data-service="${svc.id}"]`);
        if (section) render(section, svc);
      }
    } catch (e) { /* the shell shows the connection state; try again on the next tick */ }
    grid.querySelectorAll(".ide-logs-box[open]").forEach((box) => loadLogs(box.closest(".ide-service")));
  }

  async function loadLogs(section) {
    try {
      const logs = await window.dashboard.api("GET", `${base}/${section.dataset.service}/logs`);
      section.querySelector(".ide-logs").textContent = logs.text || "(no output yet)";
    } catch (e) { section.querySelector(".ide-logs").textContent = e.message; }
  }

  grid.querySelectorAll(".ide-service").forEach((section) => {
    const id = section.dataset.service;
    const act = (action) => async () => {
      const error = section.querySelector(".ide-error");
      try {
        render(section, await window.dashboard.api("POST", `${base}/${id}/${action}`));
      } catch (e) { error.hidden = false; error.textContent = e.message; }
    };
    section.querySelector(".ide-start").addEventListener("click", act("start"));
    section.querySelector(".ide-stop").addEventListener("click", act("stop"));
    section.querySelector(".ide-restart").addEventListener("click", act("restart"));
    section.querySelector(".ide-open").addEventListener("click", (ev) => {
      if (section.dataset.state !== "ready") ev.preventDefault();
    });
    section.querySelector(".ide-inline").addEventListener("click", () => {
      frameBox.hidden = false;
      frameBox.querySelector(".ide-frame-title").textContent = section.querySelector("h2").textContent;
      frame.src = section.querySelector(".ide-open").href;
      frameBox.scrollIntoView({ behavior: "smooth" });
    });
    section.querySelector(".ide-logs-box").addEventListener("toggle", (ev) => {
      if (ev.target.open) loadLogs(section);
    });
  });
  frameBox.querySelector(".ide-frame-close").addEventListener("click", () => {
    frame.removeAttribute("src");
    frameBox.hidden = true;
  });
  refresh();
  setInterval(refresh, 2000);
})();
