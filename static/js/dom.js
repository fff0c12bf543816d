import { formatNumber, t, tList, tMap } from "./i18n.js";

// Small DOM helpers. Text always goes in as text (never as HTML): patient data and
// server messages cannot inject markup.

// h("p", {class: "x", onclick: fn}, "text", child) → element
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith("on") && typeof value === "function") {
      el.addEventListener(key.slice(2), value);
    } else if (key === "class") {
      el.className = value;
    } else if (key === "dataset") {
      Object.assign(el.dataset, value);
    } else if (key === "style" && typeof value === "object") {
      Object.assign(el.style, value);
    } else if (key in el && typeof value !== "string") {
      el[key] = value; // properties such as value, checked, disabled, hidden
    } else {
      el.setAttribute(key, value === true ? "" : String(value));
    }
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

export function clear(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

let uid = 0;
export function nextId(prefix) {
  uid += 1;
  return `${prefix}-${uid}`;
}

// A labelled control with a reserved slot for its error: {wrap, input, error}.
// `control` is an element (input, select, textarea); its id is set if missing.
export function field(labelText, control, { hint, field: name, className } = {}) {
  control.id ||= nextId("f");
  const error = h("span", { class: "field-error", id: `${control.id}-err` });
  const describedBy = [`${control.id}-err`];
  let hintEl = null;
  if (hint) {
    hintEl = h("span", { class: "hint", id: `${control.id}-hint` }, hint);
    describedBy.push(hintEl.id);
  }
  control.setAttribute("aria-describedby", describedBy.join(" "));
  if (name) control.dataset.field = name;
  const wrap = h(
    "div",
    { class: `field ${className || ""}`.trim() },
    h("label", { for: control.id }, labelText),
    control,
    hintEl,
    error,
  );
  return { wrap, input: control, error };
}

export function options(select, items, selected) {
  for (const [value, label] of items) {
    select.append(h("option", { value, selected: String(value) === String(selected) }, label));
  }
  return select;
}

// Show an ApiError on a form: next to each field named by data-field, the rest (and
// the summary) in the form's alert box. Returns the number of fields marked.
export function showErrors(form, alertBox, err, { labels = {} } = {}) {
  clearErrors(form, alertBox);
  const unplaced = [];
  let marked = 0;
  let first = null;
  for (const [key, messages] of Object.entries(err.fields || {})) {
    const control = key ? form.querySelector(`[data-field="${CSS.escape(key)}"]`) : null;
    if (control) {
      const slot = document.getElementById(`${control.id}-err`);
      if (slot) slot.textContent = messages.map((m) => capitalise(m)).join(" ");
      control.setAttribute("aria-invalid", "true");
      first ||= control;
      marked += 1;
    } else {
      const label = labels[key] || key;
      unplaced.push(label ? `${label}: ${messages.join("; ")}` : messages.join("; "));
    }
  }
  let text;
  if (marked) {
    text = t("error.correct", { n: marked });
    if (unplaced.length) text += ` ${unplaced.join(" ")}`;
  } else if (unplaced.length > 1) {
    text = `${err.message} ${unplaced.map((u) => capitalise(u)).join(" ")}`;
  } else {
    text = err.message;
  }
  alertBox.textContent = text;
  alertBox.hidden = false;
  if (first) first.focus();
  return marked;
}

export function clearErrors(form, alertBox) {
  for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
  for (const el of form.querySelectorAll(".field-error")) el.textContent = "";
  if (alertBox) {
    alertBox.textContent = "";
    alertBox.hidden = true;
  }
}

export function capitalise(text) {
  const s = String(text);
  return s.charAt(0).toUpperCase() + s.slice(1) + (/[.!?]$/.test(s) ? "" : ".");
}

// Numbers for reading, with a fixed number of decimals, as the language writes them
// ("2,50" in French; "—" when missing). Never an <input>'s value: that is String(v).
export const num = formatNumber;

export const DEG = 180 / Math.PI;

export const JOINTS = tList("joint.name", 7);
export const JOINT_SHORT = ["J1", "J2", "J3", "J4", "J5", "J6", "J7"];
// Plot titles (they must fit a small plot's width).
export const JOINT_TITLES = tList("joint.title", 7);
export const JOINT_COLOURS = [
  "#1f5fbf",
  "#c2410c",
  "#15803d",
  "#9333ea",
  "#b91c1c",
  "#0e7490",
  "#a16207",
];

export const STATE_WORDS = tMap("state");

export function pageTitle(text) {
  document.title = text ? `${text} · exorehab` : "exorehab";
}

// A loading / failure line inside `el`.
export function failure(el, err) {
  if (err && err.signedOut) return; // the login page shows why (api.js request)
  clear(el, h("p", { class: "alert", role: "alert" }, err.message || String(err)));
}

// A one-time message for the next page ("Patient P-001 saved.").
export function takeFlash() {
  const text = sessionStorage.getItem("exorehab.flash");
  sessionStorage.removeItem("exorehab.flash");
  return text;
}
