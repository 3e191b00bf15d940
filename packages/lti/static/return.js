// Deep linking: hand the signed pick back to the course right away (the button stays for
// browsers without scripts).
(function () {
  "use strict";
  const form = document.getElementById("lti-return");
  if (form) form.submit();
})();
