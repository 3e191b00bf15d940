// LTI client-side postMessage storage (binding.py): before the login, store the login's state
// in the course's storage frame ("put"); at the launch, read it back ("get") and confirm only
// if this browser has it. The platform answers to our origin; we talk only to its origin.
(function () {
  "use strict";
  const card = document.getElementById("lti-storage");
  if (!card) return;
  const { mode, target, origin, key, value } = card.dataset;
  const status = document.getElementById("lti-storage-status");
  const fallback = document.getElementById("lti-storage-fallback");
  const fail = (why) => {
    status.textContent = why;
    fallback.hidden = false;
  };
  let frame = null;
  try {
    frame = target === "_parent" ? window.parent : window.parent.frames[target];
  } catch (e) {
    frame = null;
  }
  if (!frame || frame === window) {
    fail("The course's storage frame is not there, so this browser cannot be checked here.");
    return;
  }
  const id = (window.crypto && crypto.randomUUID) ? crypto.randomUUID() : String(Math.random()).slice(2);
  const subject = mode === "put" ? "lti.put_data" : "lti.get_data";
  const message = { subject, message_id: id, key };
  if (mode === "put") message.value = value;
  // The storage frame may still be loading (its page and ours load at once): ask again until it
  // answers; both requests are idempotent and only the first answer counts.
  let answered = false;
  const resend = setInterval(() => frame.postMessage(message, origin), 500);
  const timer = setTimeout(() => {
    clearInterval(resend);
    fail("The course did not answer the launch check in time.");
  }, 10000);
  window.addEventListener("message", (ev) => {
    const d = ev.data || {};
    if (answered || ev.origin !== origin || d.message_id !== id || d.subject !== subject + ".response") return;
    answered = true;
    clearInterval(resend);
    clearTimeout(timer);
    if (d.error) {
      fail(`The course could not keep the launch check: ${d.error.message || d.error.code}.`);
    } else if (mode === "put") {
      window.location.replace(card.dataset.next);
    } else if (d.value !== value) {
      fail("This launch was not started in this browser: nothing was opened and no account was made. " +
           "Open the exercise from your course again.");
    } else {
      document.getElementById("lti-state").value = d.value;
      document.getElementById("lti-confirm").submit();
    }
  });
  frame.postMessage(message, origin);
})();
