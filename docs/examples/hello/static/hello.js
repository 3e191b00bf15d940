// Calls the package's REST route and shows the answer.
(function () {
  "use strict";
  const form = document.getElementById("hello-form");
  const answer = document.getElementById("hello-answer");
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      const name = document.getElementById("hello-name").value;
      const result = await window.dashboard.api("POST", form.dataset.url, { name });
      answer.textContent = result.text;
    } catch (err) {
      answer.textContent = "Error: " + err.message;
    }
  });
})();
