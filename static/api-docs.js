// The API reference page: Swagger UI over the dashboard's OpenAPI document (a file, not an
// inline script: the pages' Content-Security-Policy allows only the dashboard's own scripts).
(function () {
  "use strict";
  const el = document.getElementById("swagger-ui");
  if (!el || !window.SwaggerUIBundle) return;
  window.SwaggerUIBundle({ url: el.dataset.spec, domNode: el, deepLinking: true, tryItOutEnabled: false });
})();
