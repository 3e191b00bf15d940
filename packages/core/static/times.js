// Show UNIX timestamps in <time data-epoch> as local date and time.
(function () {
  "use strict";
  document.querySelectorAll("time[data-epoch]").forEach((el) => {
    const d = new Date(Number(el.dataset.epoch) * 1000);
    el.dateTime = d.toISOString();
    el.textContent = d.toLocaleString();
  });
})();
