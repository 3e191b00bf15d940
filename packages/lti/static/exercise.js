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
