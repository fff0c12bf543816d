// #/login: username and password → a bearer token (kept in sessionStorage only). The
// signed-out frame has no language picker: this page has its own (setLanguage keeps the
// choice in this browser); once signed in, the account's own language applies (app.js).

import { login } from "../api.js";
import { clear, field, h, options, pageTitle, takeFlash } from "../dom.js";
import { language, LANGUAGES, setLanguage, t } from "../i18n.js";

export function render(main, _params, query) {
  pageTitle(t("login.title"));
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
  const submit = h("button", { type: "submit" }, t("login.submit"));
  const lang = options(h("select", { name: "language", id: "login-language" }), LANGUAGES, language());
  const form = h(
    "form",
    { class: "login", novalidate: true },
    h("h1", {}, t("login.heading")),
    h("p", { class: "lede" }, t("login.lede")),
    field(t("login.username"), username).wrap,
    field(t("login.password"), password).wrap,
    alert,
    h("div", { class: "actions" }, submit),
    field(t("login.language"), lang, { className: "login-language" }).wrap,
  );
  // app.js shows the page again in that language
  lang.addEventListener("change", () => setLanguage(lang.value));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    if (!username.value.trim() || !password.value) {
      alert.textContent = t("login.enterBoth");
      alert.hidden = false;
      (username.value.trim() ? password : username).focus();
      return;
    }
    submit.disabled = true;
    submit.textContent = t("login.signingIn");
    try {
      await login(username.value.trim(), password.value);
      const next = query.get("next");
      location.hash = next && next.startsWith("#/") && !next.startsWith("#/login") ? next : "#/patients";
    } catch (e) {
      alert.textContent =
        e.status === 401 ? t("login.incorrect") : e.message || String(e);
      alert.hidden = false;
      password.select();
      password.focus();
    } finally {
      submit.disabled = false;
      submit.textContent = t("login.submit");
    }
  });
  clear(main, h("section", { class: "login-page" }, form));
  username.focus();
}
