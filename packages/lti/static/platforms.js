(function () {
  "use strict";
  const form = document.getElementById("lti-add");
  const out = document.getElementById("lti-add-result");
  if (form) form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const data = Object.fromEntries(new FormData(form).entries());
    data.deployment_ids = data.deployment_ids.split(",").map((s) => s.trim()).filter(Boolean);
    try {
      await window.dashboard.api("POST", form.dataset.url, data);
      window.location.reload();
    } catch (e) {
      out.textContent = e.message;
    }
  });
  document.querySelectorAll("[data-remove]").forEach((b) => b.addEventListener("click", async () => {
    try {
      await window.dashboard.api("DELETE", `${form.dataset.url}/${b.dataset.remove}`);
      window.location.reload();
    } catch (e) {
      out.textContent = e.message;
    }
  }));
})();
