// The exercise page inside a course's iframe: its credential is the page's data-grant (sent by
// window.dashboard.api as a bearer token), never a cookie.
(function () {
  "use strict";
  const card = document.querySelector(".lti-exercise");
  const button = document.getElementById("lti-run-check");
  if (!card || !button) return;
  const result = document.getElementById("lti-result");
  const output = document.getElementById("lti-output");
  button.addEventListener("click", async () => {
    button.disabled = true;
    result.textContent = "Running the check…";
    try {
      const r = await window.dashboard.api("POST", card.dataset.checkUrl);
      result.textContent = `${r.passed ? "Passed" : "Not passed yet"}: ${r.score} / ${r.maximum}. ` +
        (r.grade_sent ? "Your grade was sent to the course." : `The grade was not sent: ${r.grade_error}`);
      output.textContent = r.output;
      output.hidden = !r.output;
    } catch (e) {
      result.textContent = `The check could not run: ${e.message}`;
    } finally {
      button.disabled = false;
    }
  });
})();

// The learner's code editor and desktop: started with the tab's credential, opened in a new
// window by a link that carries it once (the IDE turns it into a cookie of that service's path).
document.querySelectorAll(".lti-ide").forEach((box) => {
  "use strict";
  const start = box.querySelector(".lti-ide-start");
  const state = box.querySelector(".lti-ide-state");
  const open = box.querySelector(".lti-ide-open");
  const wait = (ms) => new Promise((r) => setTimeout(r, ms));
  start.addEventListener("click", async () => {
    start.disabled = true;
    state.textContent = "Starting…";
    try {
      await window.dashboard.api("POST", box.dataset.startUrl);
      for (let i = 0; i < 180; i++) {
        const services = await window.dashboard.api("GET", box.dataset.servicesUrl);
        const found = services.find((s) => s.id === box.dataset.service);
        if (found && found.state === "ready") {
          const sep = found.url.includes("?") ? "&" : "?";
          open.href = `${found.url}${sep}grant=${encodeURIComponent(window.dashboard.grant)}`;
          open.hidden = false;
          state.textContent = "Ready.";
          return;
        }
        if (found && found.state === "failed") throw new Error(found.error || "it failed to start");
        await wait(1000);
      }
      throw new Error("it did not start in time");
    } catch (e) {
      state.textContent = `It could not start: ${e.message}`;
      start.disabled = false;
    }
  });
});

// The exercise's Drive page (camera and driving), same-origin in a frame: its URL comes from the
// server; the tab's credential is added here, so the embedded page's own requests carry it.
document.querySelectorAll(".lti-drive-frame").forEach((frame) => {
  "use strict";
  if (!window.dashboard.grant) return;
  const url = new URL(frame.dataset.src, window.location.href);
  url.searchParams.set("grant", window.dashboard.grant);
  frame.src = url.toString();
});

// While this page is open, it tells the dashboard so: the learner's practice robot is in use
// (a robot stops after a while without an open page). A robot stopped meanwhile is said.
(function () {
  "use strict";
  const card = document.querySelector(".lti-exercise");
  if (!card || !card.dataset.aliveUrl || !window.dashboard.grant) return;
  const every = Math.max(1, Number(card.dataset.aliveEveryS) || 60) * 1000;
  const stopped = document.querySelector(".lti-robot-stopped");
  const timer = setInterval(async () => {
    try {
      const r = await window.dashboard.api("POST", card.dataset.aliveUrl);
      if (r.robot_running === false && stopped) {
        stopped.hidden = false;
        clearInterval(timer);
      }
    } catch (e) {
      // offline a moment, or the credential expired: the page says so elsewhere
    }
  }, every);
})();
