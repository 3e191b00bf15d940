// Show UNIX timestamps in <time data-epoch> as local date and time with the time from now
// ("15/12/2026, 06:01:16 (in 29 days)"); the exact value stays in the tooltip.
(function () {
  "use strict";
  const rtf = new Intl.RelativeTimeFormat(undefined, { numeric: "auto" });
  const UNITS = [["year", 31536000], ["month", 2592000], ["day", 86400], ["hour", 3600], ["minute", 60], ["second", 1]];
  function relative(seconds) {
    for (const [unit, size] of UNITS) {
      if (Math.abs(seconds) >= size || unit === "second") return rtf.format(Math.round(seconds / size), unit);
    }
    return "";
  }
  window.dashboardTimes = function (scope) {
    (scope || document).querySelectorAll("time[data-epoch]").forEach((el) => {
      const epoch = Number(el.dataset.epoch);
      const d = new Date(epoch * 1000);
      el.dateTime = d.toISOString();
      el.title = d.toISOString();
      el.textContent = `${d.toLocaleString()} (${relative(epoch - Date.now() / 1000)})`;
    });
  };
  window.dashboardTimes();
})();
