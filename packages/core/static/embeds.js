// The embed-link form: one select chooses the package and the page (two hidden fields).
(function () {
  "use strict";
  const select = document.getElementById("embed-page");
  const form = document.getElementById("create-embed");
  if (!select || !form) return;
  const sync = () => {
    const [pkg, page] = select.value.split("/");
    form.querySelector('input[name="package"]').value = pkg;
    form.querySelector('input[name="page"]').value = page;
  };
  select.addEventListener("change", sync);
  sync();
})();
