// #/users: user management, for admins (the nav link shows for admins only; the API
// refuses everyone else, GET/POST/PATCH /api/v1/users). List the accounts, create one,
// change a role, deactivate or reactivate, reset a password. Users are never deleted
// (the audit refers to them). The server refuses what must not happen (demoting or
// deactivating oneself, the last active admin) and says why: shown beside the row.

import { currentUser, getAll, patch, post } from "../api.js";
import { clear, clearErrors, failure, field, h, options, pageTitle, showErrors } from "../dom.js";

const ROLES = [
  ["therapist", "Therapist"],
  ["admin", "Administrator"],
];

export async function render(main) {
  pageTitle("Users");
  const me = currentUser();
  if (!me || me.role !== "admin") {
    clear(main, h("h1", {}, "Users"), h("p", { class: "alert", role: "alert" }, "Only administrators manage users."));
    return;
  }
  clear(main, h("h1", {}, "Users"), h("p", { class: "loading" }, "Loading the users…"));
  let users;
  try {
    users = await getAll("/users");
  } catch (e) {
    failure(main, e);
    return;
  }
  const note = h("p", { class: "saved", role: "status" });
  const body = h("tbody", {});
  const table = h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "list users" },
      h("caption", { class: "visually-hidden" }, "User accounts"),
      h(
        "thead",
        {},
        h(
          "tr",
          {},
          ["User", "Role", "Status", "Created", "Password"].map((t) => h("th", { scope: "col" }, t)),
        ),
      ),
      body,
    ),
  );

  function row(u) {
    const problem = h("span", { class: "field-error", role: "alert" });
    const role = options(
      h("select", { "aria-label": `Role of ${u.username}`, "data-field": "role" }),
      ROLES,
      u.role,
    );
    const active = h(
      "button",
      { type: "button", class: "secondary small" },
      u.active ? "Deactivate" : "Reactivate",
    );
    active.setAttribute("aria-label", `${u.active ? "Deactivate" : "Reactivate"} ${u.username}`);
    const reset = h("button", { type: "button", class: "secondary small", "aria-label": `Reset the password of ${u.username}` }, "Reset password");
    const tr = h(
      "tr",
      { dataset: { user: u.username }, class: u.active ? "" : "inactive" },
      h("th", { scope: "row" }, u.username, u.id === me.id ? " (you)" : ""),
      h("td", {}, role),
      h("td", {}, u.active ? "Active" : "Deactivated", " ", active),
      h("td", {}, new Date(u.created_at).toLocaleDateString(undefined, { dateStyle: "medium" })),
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
      }
    }
    role.addEventListener("change", () =>
      change({ role: role.value }, (x) => `${x.username} is now ${x.role === "admin" ? "an administrator" : "a therapist"}.`),
    );
    active.addEventListener("click", () =>
      change({ active: !u.active }, (x) => `${x.username} ${x.active ? "reactivated" : "deactivated"}: ${x.active ? "they can sign in again" : "signed out everywhere"}.`),
    );
    reset.addEventListener("click", () => {
      const input = h("input", { type: "password", autocomplete: "new-password", "data-field": "password" });
      const f = field(`New password for ${u.username}`, input, { field: "password" });
      const alert = h("p", { class: "alert", role: "alert", hidden: true });
      const save = h("button", { type: "submit" }, "Set password");
      const cancel = h("button", { type: "button", class: "secondary" }, "Cancel");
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
          note.textContent = `Password of ${u.username} reset: they are signed out everywhere.`;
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
  const role = options(h("select", { name: "role" }), ROLES, "therapist");
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const submit = h("button", { type: "submit" }, "Create user");
  const form = h(
    "form",
    { class: "user-form", novalidate: true },
    h(
      "fieldset",
      {},
      h("legend", {}, "New user"),
      h(
        "div",
        { class: "grid" },
        field("Username", username, { field: "username", hint: "3–64 letters, digits, _ . @ -" }).wrap,
        field("Password", password, { field: "password", hint: "Long and hard to guess; they can change it later." }).wrap,
        field("Role", role, { field: "role" }).wrap,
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
      const u = await post("/users", { username: username.value.trim(), password: password.value, role: role.value });
      body.append(row(u));
      note.textContent = `User ${u.username} created.`;
      form.reset();
      username.focus();
    } catch (e) {
      showErrors(form, alert, e);
    } finally {
      submit.disabled = false;
    }
  });

  clear(main, h("h1", {}, "Users"), note, table, form);
}
