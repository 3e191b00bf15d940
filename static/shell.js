// robot-dashboard shell: theme, menu toggle, connection status, and forms that call the REST API.
(function () {
  "use strict";
  const body = document.body;
  const csrf = (document.querySelector('meta[name="csrf-token"]') || {}).content || "";
  const grant = body.dataset.grant || "";

  // --- theme: auto (follows the system), light or dark; remembered per browser -------------
  const root = document.documentElement;
  const themes = ["auto", "light", "dark"];
  // Inside a cross-site iframe the browser may deny storage: then the theme is not remembered.
  const remembered = {
    get(key) { try { return window.localStorage.getItem(key); } catch (e) { return null; } },
    set(key, value) { try { window.localStorage.setItem(key, value); } catch (e) { /* denied */ } },
  };
  root.dataset.theme = remembered.get("rd-theme") || "auto";
  document.querySelectorAll(".theme-toggle").forEach((btn) => {
    btn.title = "Theme: " + root.dataset.theme;
    btn.addEventListener("click", () => {
      const next = themes[(themes.indexOf(root.dataset.theme) + 1) % themes.length];
      root.dataset.theme = next;
      remembered.set("rd-theme", next);
      btn.title = "Theme: " + next;
    });
  });

  // --- the menu on small screens ----------------------------------------------------------
  const toggle = document.querySelector(".nav-toggle");
  const nav = document.getElementById("nav");
  if (toggle && nav) {
    toggle.addEventListener("click", () => {
      const open = nav.classList.toggle("open");
      toggle.setAttribute("aria-expanded", String(open));
    });
  }

  // --- REST helper shared with package pages ----------------------------------------------
  async function api(method, url, data) {
    const headers = { Accept: "application/json" };
    if (grant) headers.Authorization = "Bearer " + grant;
    else if (method !== "GET") headers["X-CSRFToken"] = csrf;
    const init = { method, headers, credentials: "same-origin" };
    if (data !== undefined) {
      headers["Content-Type"] = "application/json";
      init.body = JSON.stringify(data);
    }
    const resp = await fetch(url, init);
    const text = await resp.text();
    const json = text ? JSON.parse(text) : null;
    if (!resp.ok) {
      const err = (json && json.error) || { message: resp.statusText, code: "http_" + resp.status };
      if (err.code === "reauth_required") {
        window.location.href = body.dataset.home.replace(/\/$/, "") + "/reauth?next=" +
          encodeURIComponent(window.location.pathname + window.location.search);
      }
      const e = new Error(err.message);
      e.details = err;
      throw e;
    }
    return json;
  }

  // --- forms with data-api submit JSON to the REST API ------------------------------------
  function formValue(form) {
    const out = {};
    for (const el of form.elements) {
      if (!el.name || el.disabled || el.type === "submit") continue;
      if (el.dataset.skip !== undefined) continue;
      if (el.type === "checkbox" && el.dataset.list !== undefined) {
        out[el.name] = out[el.name] || [];
        if (el.checked) out[el.name].push(el.value);
      } else if (el.type === "checkbox") {
        out[el.name] = el.checked;
      } else if (el.dataset.type === "number") {
        if (el.value !== "") out[el.name] = Number(el.value);
      } else if (el.dataset.type === "lines") {
        out[el.name] = el.value.split("\n").map((s) => s.trim()).filter(Boolean);
      } else if (el.value !== "" || el.dataset.keepEmpty !== undefined) {
        out[el.name] = el.value;
      }
    }
    return out;
  }

  function describe(err) {
    const d = err.details && err.details.details;
    if (Array.isArray(d) && d.length) {
      return err.message + ": " + d.map((x) => (x.loc || []).join(".") + " " + x.msg).join("; ");
    }
    return err.message;
  }

  // What a form changed, by label ("Maximum speed (m/s): 0.5 → 0.8"), for the confirmation.
  function changes(form) {
    const out = [];
    for (const el of form.elements) {
      if (!el.name || el.type === "hidden" || el.type === "password" || el.dataset.skip !== undefined) continue;
      const label = el.closest("label");
      const name = label ? (label.firstChild.textContent || el.name).trim() : el.name;
      if (el.type === "checkbox") {
        if (el.checked !== el.defaultChecked) out.push(`${name}: ${el.checked ? "on" : "off"}`);
      } else if (el.tagName === "SELECT") {
        const was = Array.from(el.options).find((o) => o.defaultSelected);
        if (was && was.value !== el.value) out.push(`${name}: ${was.value} → ${el.value}`);
      } else if (el.value !== el.defaultValue) {
        out.push(el.defaultValue ? `${name}: ${el.defaultValue} → ${el.value}` : `${name}: ${el.value}`);
      }
    }
    return out;
  }
  // A message for the page after the reload a saved form causes (data-done: "Added user {name}").
  function done(form, data) {
    const what = (form.dataset.done || "").replace(/\{(\w+)\}/g, (_, k) => (data && data[k] != null ? data[k] : ""));
    if (what) return what;
    if (!data || !Object.keys(data).length) return "Done.";
    const changed = changes(form);
    return changed.length ? `Saved: ${changed.join("; ")}` : "Saved (nothing changed)";
  }
  const FLASH = "dashboard.flash";
  // storage may be refused (a cross-site iframe with third-party storage blocked): then no message
  const stored = (fn) => { try { return fn(window.sessionStorage); } catch (e) { return null; } };
  const flash = stored((s) => s.getItem(FLASH));
  if (flash) {
    stored((s) => s.removeItem(FLASH));
    const main = document.getElementById("main");
    if (main) {
      const p = document.createElement("p");
      p.className = "flash"; p.id = "flash"; p.setAttribute("role", "status"); p.textContent = flash;
      main.prepend(p);
    }
  }
  function copyButton(text) {
    const b = document.createElement("button");
    b.type = "button"; b.className = "secondary copy"; b.textContent = "Copy";
    b.addEventListener("click", async () => {
      try { await navigator.clipboard.writeText(text); b.textContent = "Copied"; } catch (e) { b.textContent = "Select and copy"; }
    });
    return b;
  }

  document.querySelectorAll("form[data-api]").forEach((form) => {
    form.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      const errorBox = form.querySelector(".form-error");
      const resultBox = form.querySelector(".form-result");
      if (errorBox) errorBox.textContent = "";
      if (form.dataset.confirm && !window.confirm(form.dataset.confirm)) return;
      try {
        const method = (form.dataset.method || "POST").toUpperCase();
        const data = method === "DELETE" ? undefined : formValue(form);
        const result = await api(method, form.dataset.api, data);
        if (form.dataset.show && resultBox) {
          const text = String(result[form.dataset.show]);
          const value = document.createElement("span");
          value.className = "result-value"; value.textContent = text;
          resultBox.replaceChildren(value, " ", copyButton(text));
          if (form.dataset.snippet) { // a ready-to-paste use of it, e.g. an iframe for an embed link
            const snippet = form.dataset.snippet.replace("{value}", text);
            const code = document.createElement("code");
            code.className = "result-snippet"; code.textContent = snippet;
            resultBox.append(document.createElement("br"), code, " ", copyButton(snippet));
          }
          form.dispatchEvent(new CustomEvent("dashboard:saved", { detail: result }));
        } else {
          stored((s) => s.setItem(FLASH, done(form, data)));
          window.location.reload();
        }
      } catch (err) {
        if (errorBox) errorBox.textContent = describe(err);
      }
    });
  });

  // --- connection status: the shell's Socket.IO channel -----------------------------------
  const status = document.getElementById("connection-status");
  function setStatus(state, text) {
    if (!status) return;
    status.dataset.state = state;
    const label = status.querySelector(".status-text");
    if (label) label.textContent = text;
    status.title = "Connection to the dashboard: " + text;
  }
  let socket = null;
  if (status && typeof window.io === "function") {
    socket = window.io("/", {
      path: body.dataset.socketPath,
      auth: grant ? { token: grant } : {},
      transports: ["websocket", "polling"],
    });
    socket.on("connect", () => setStatus("online", "online"));
    socket.on("disconnect", () => setStatus("offline", "offline"));
    socket.on("connect_error", () => setStatus("offline", "offline"));
    socket.on("robots", (robots) => {
      const slot = document.getElementById("robot-status");
      if (!slot || !Array.isArray(robots)) return;
      slot.replaceChildren(...robots.map((r) => {
        const el = document.createElement("span");
        el.className = "status robot";
        el.dataset.robot = r.name;
        el.dataset.state = r.status;
        el.title = "Robot " + r.name + ": " + r.status + (r.error ? " (" + r.error + ")" : "");  // why it is offline
        const dot = document.createElement("span");
        dot.className = "dot";
        const name = document.createElement("span");
        name.className = "robot-name";
        name.textContent = r.name;
        const text = document.createElement("span");
        text.className = "status-text";
        text.textContent = " " + r.status;
        el.append(dot, name, text);
        return el;
      }));
    });
  } else if (status) {
    setStatus("offline", "no realtime library");
  }

  // --- alerts from packages (dashboard_alerts), as banners on every page -------------------
  const alerts = document.getElementById("alerts");
  async function refreshAlerts() {
    let list;
    try { list = await api("GET", alerts.dataset.url); } catch (e) { return; }
    alerts.replaceChildren(...list.map((a) => {
      const el = document.createElement("div");
      el.className = "alert alert-" + a.level;
      el.dataset.alert = a.id;
      el.textContent = a.message + " ";
      if (a.url) {
        const link = document.createElement("a");
        link.href = a.url;
        link.textContent = "Details";
        el.append(link);
      }
      return el;
    }));
    alerts.hidden = list.length === 0;
  }
  if (alerts) {
    refreshAlerts();
    setInterval(refreshAlerts, 3000);
  }

  window.dashboard = { api, socket, grant, csrf, socketOptions: () => ({
    path: body.dataset.socketPath, auth: grant ? { token: grant } : {}, transports: ["websocket", "polling"],
  }) };
})();
