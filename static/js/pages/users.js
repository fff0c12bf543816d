// #/users: user management, for admins (the nav link shows for admins only; the API
// refuses everyone else, GET/POST/PATCH /api/v1/users). List the accounts, create one,
// change a role, deactivate or reactivate, reset a password. Users are never deleted
// (the audit refers to them). Each account's language (the dashboard's, "en" or "fr", or
// none: the clinic's default, GET /clinic) is chosen when creating it and changed in its
// row (PATCH {"language": …}). The server refuses what must not happen (demoting or
// deactivating oneself, the last active admin) and says why: shown beside the row.

import { currentUser, get, getAll, patch, post } from "../api.js";
import { clear, clearErrors, failure, field, h, options, pageTitle, showErrors } from "../dom.js";
import { LANGUAGES, locale, t } from "../i18n.js";

const roles = () => [
  ["therapist", t("users.role.therapist")],
  ["admin", t("users.role.admin")],
];

export async function render(main) {
  pageTitle(t("users.title"));
  const me = currentUser();
  if (!me || me.role !== "admin") {
    clear(main, h("h1", {}, t("users.title")), h("p", { class: "alert", role: "alert" }, t("users.adminsOnly")));
    return;
  }
  clear(main, h("h1", {}, t("users.title")), h("p", { class: "loading" }, t("users.loading")));
  let users;
  let clinic;
  try {
    [users, clinic] = await Promise.all([getAll("/users"), get("/clinic")]);
  } catch (e) {
    failure(main, e);
    return;
  }
  const note = h("p", { class: "saved", role: "status" });
  const languageName = (code) => (LANGUAGES.find(([c]) => c === code) || [code, code])[1];
  // "" is the clinic's default (the API's null)
  const languageChoices = () => [
    ["", t("users.language.default", { language: languageName(clinic.language) })],
    ...LANGUAGES,
  ];
  const body = h("tbody", {});
  const table = h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "list users" },
      h("caption", { class: "visually-hidden" }, t("users.caption")),
      h(
        "thead",
        {},
        h(
          "tr",
          {},
          ["user", "role", "language", "status", "created", "password"].map((k) => h("th", { scope: "col" }, t(`users.col.${k}`))),
        ),
      ),
      body,
    ),
  );

  function row(u) {
    const problem = h("span", { class: "field-error", role: "alert" });
    const role = options(
      h("select", { "aria-label": t("users.roleOf", { user: u.username }), "data-field": "role" }),
      roles(),
      u.role,
    );
    const lang = options(
      h("select", { "aria-label": t("users.languageOf", { user: u.username }), "data-field": "language" }),
      languageChoices(),
      u.language || "",
    );
    const active = h(
      "button",
      { type: "button", class: "secondary small" },
      t(u.active ? "users.deactivate" : "users.reactivate"),
    );
    active.setAttribute("aria-label", t(u.active ? "users.deactivateWho" : "users.reactivateWho", { user: u.username }));
    const reset = h(
      "button",
      { type: "button", class: "secondary small", "aria-label": t("users.resetWho", { user: u.username }) },
      t("users.reset"),
    );
    const tr = h(
      "tr",
      { dataset: { user: u.username }, class: u.active ? "" : "inactive" },
      h("th", { scope: "row" }, u.username, u.id === me.id ? ` ${t("users.you")}` : ""),
      h("td", {}, role),
      h("td", {}, lang),
      h("td", {}, t(u.active ? "users.active" : "users.deactivated"), " ", active),
      h("td", {}, new Date(u.created_at).toLocaleDateString(locale(), { dateStyle: "medium" })),
      h("td", {}, reset, problem),
    );

    async function change(changes, done) {
      problem.textContent = "";
      try {
        const updated = await patch(`/users/${u.id}`, changes);
        tr.replaceWith(row(updated));
        note.textContent = done(updated);
      } catch (e) {
        problem.textContent = e.message;
        role.value = u.role;
        lang.value = u.language || "";
      }
    }
    role.addEventListener("change", () =>
      change({ role: role.value }, (x) => t(x.role === "admin" ? "users.nowAdmin" : "users.nowTherapist", { user: x.username })),
    );
    lang.addEventListener("change", () =>
      change({ language: lang.value || null }, (x) =>
        x.language
          ? t("users.nowLanguage", { user: x.username, language: languageName(x.language) })
          : t("users.nowDefault", { user: x.username, language: languageName(clinic.language) }),
      ),
    );
    active.addEventListener("click", () =>
      change({ active: !u.active }, (x) => t(x.active ? "users.reactivated" : "users.deactivatedNote", { user: x.username })),
    );
    reset.addEventListener("click", () => {
      const input = h("input", { type: "password", autocomplete: "new-password", "data-field": "password" });
      const f = field(t("users.newPassword", { user: u.username }), input, { field: "password" });
      const alert = h("p", { class: "alert", role: "alert", hidden: true });
      const save = h("button", { type: "submit" }, t("users.setPassword"));
      const cancel = h("button", { type: "button", class: "secondary" }, t("common.cancel"));
      const form = h("form", { class: "reset-password", novalidate: true }, f.wrap, alert, h("div", { class: "actions" }, save, cancel));
      const cell = reset.parentElement;
      reset.hidden = true;
      cell.prepend(form);
      input.focus();
      cancel.addEventListener("click", () => {
        form.remove();
        reset.hidden = false;
        reset.focus();
      });
      form.addEventListener("submit", async (event) => {
        event.preventDefault();
        clearErrors(form, alert);
        save.disabled = true;
        try {
          await patch(`/users/${u.id}`, { password: input.value });
          form.remove();
          reset.hidden = false;
          note.textContent = t("users.passwordReset", { user: u.username });
        } catch (e) {
          showErrors(form, alert, e);
        } finally {
          save.disabled = false;
        }
      });
    });
    return tr;
  }

  for (const u of users) body.append(row(u));

  // ---------------------------------------------------------------- create
  const username = h("input", { name: "username", autocomplete: "off", spellcheck: "false" });
  const password = h("input", { name: "password", type: "password", autocomplete: "new-password" });
  const role = options(h("select", { name: "role" }), roles(), "therapist");
  const language = options(h("select", { name: "language" }), languageChoices(), "");
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const submit = h("button", { type: "submit" }, t("users.create"));
  const form = h(
    "form",
    { class: "user-form", novalidate: true },
    h(
      "fieldset",
      {},
      h("legend", {}, t("users.new")),
      h(
        "div",
        { class: "grid" },
        field(t("users.username"), username, { field: "username", hint: t("users.usernameHint") }).wrap,
        field(t("users.password"), password, { field: "password", hint: t("users.passwordHint") }).wrap,
        field(t("users.role"), role, { field: "role" }).wrap,
        field(t("users.language"), language, { field: "language" }).wrap,
      ),
      alert,
      h("div", { class: "actions" }, submit),
    ),
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(form, alert);
    submit.disabled = true;
    try {
      const u = await post("/users", {
        username: username.value.trim(),
        password: password.value,
        role: role.value,
        language: language.value || null,
      });
      body.append(row(u));
      note.textContent = t("users.created", { user: u.username });
      form.reset();
      username.focus();
    } catch (e) {
      showErrors(form, alert, e);
    } finally {
      submit.disabled = false;
    }
  });

  clear(main, h("h1", {}, t("users.title")), note, table, form);
}
