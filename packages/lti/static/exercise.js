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

// The learner's code editor: started with the tab's credential, opened in a new window by a link
// that carries it once (the IDE turns it into a cookie of the editor's path and drops it).
(function () {
  "use strict";
  const box = document.getElementById("lti-code");
  if (!box) return;
  const start = document.getElementById("lti-code-start");
  const state = document.getElementById("lti-code-state");
  const open = document.getElementById("lti-code-open");
  const service = box.dataset.service;
  const wait = (ms) => new Promise((r) => setTimeout(r, ms));
  start.addEventListener("click", async () => {
    start.disabled = true;
    state.textContent = "Starting…";
    try {
      await window.dashboard.api("POST", box.dataset.startUrl);
      for (let i = 0; i < 180; i++) {
        const found = (await window.dashboard.api("GET", box.dataset.servicesUrl)).find((s) => s.id === service);
        if (found && found.state === "ready") {
          open.href = `${box.dataset.openUrl}?grant=${encodeURIComponent(window.dashboard.grant)}`;
          open.hidden = false;
          state.textContent = "Ready.";
          return;
        }
        if (found && found.state === "failed") throw new Error(found.error || "it failed to start");
        await wait(1000);
      }
      throw new Error("it did not start in time");
    } catch (e) {
      state.textContent = `The code editor could not start: ${e.message}`;
      start.disabled = false;
    }
  });
})();
