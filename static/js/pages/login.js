// #/login: username and password → a bearer token (kept in sessionStorage only).

import { login } from "../api.js";
import { clear, field, h, pageTitle, takeFlash } from "../dom.js";

export function render(main, _params, query) {
  pageTitle("Sign in");
  const flash = takeFlash();
  const username = h("input", {
    name: "username",
    autocomplete: "username",
    required: true,
    autocapitalize: "none",
    spellcheck: "false",
  });
  const password = h("input", {
    name: "password",
    type: "password",
    autocomplete: "current-password",
    required: true,
  });
  const alert = h("p", { class: "alert", role: "alert", hidden: !flash }, flash || "");
  const submit = h("button", { type: "submit" }, "Sign in");
  const form = h(
    "form",
    { class: "login", novalidate: true },
    h("h1", {}, "Sign in to exorehab"),
    h("p", { class: "lede" }, "Robot-assisted upper-limb rehabilitation"),
    field("Username", username).wrap,
    field("Password", password).wrap,
    alert,
    h("div", { class: "actions" }, submit),
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    if (!username.value.trim() || !password.value) {
      alert.textContent = "Enter your username and password.";
      alert.hidden = false;
      (username.value.trim() ? password : username).focus();
      return;
    }
    submit.disabled = true;
    submit.textContent = "Signing in…";
    try {
      await login(username.value.trim(), password.value);
      const next = query.get("next");
      location.hash = next && next.startsWith("#/") && !next.startsWith("#/login") ? next : "#/patients";
    } catch (e) {
      alert.textContent =
        e.status === 401 ? "Incorrect username or password." : e.message || String(e);
      alert.hidden = false;
      password.select();
      password.focus();
    } finally {
      submit.disabled = false;
      submit.textContent = "Sign in";
    }
  });
  clear(main, h("section", { class: "login-page" }, form));
  username.focus();
}
