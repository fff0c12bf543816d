// The dashboard's languages. Every string a person reads is in one place per language,
// static/js/lang/en.js and static/js/lang/fr.js (flat maps: key → text); a page never
// spells its own words, it asks t("patients.title").
//
//   t(key, params)       the text in the current language, {name} replaced by params.name
//                        (a number is written as the language writes it: "2,5" in French).
//                        A text may be plural: {one: "…", other: "…"}, chosen by params.n
//                        with the language's plural rules (Intl.PluralRules).
//   setLanguage(code)    "en" | "fr"; <html lang> follows; listeners (onLanguage) are told
//   language()           the current code; locale() the BCP 47 tag for Intl formatters
//   translateDocument()  [data-i18n="key"] elements of the static HTML get their text;
//                        [data-i18n-attr="attr:key,attr:key"] their attributes
//   formatNumber(v, d)   v with d decimals as the language writes it ("—" when missing)
//
// Who chooses: the signed-in user (their account's `language`, PATCH /users/me), else
// the clinic's default (GET /clinic `language`), else what this browser last used, else
// the browser's own language. A key missing from a language falls back to English; a
// key missing from English is a bug (tests/ui/test_i18n.py finds every t("…") of the
// pages in both catalogues, with the same {placeholders}).
//
// Why no library: the browser's Intl does the hard parts (plurals, numbers, dates);
// what is left is a map lookup and a replace. i18next or FormatJS would add a
// dependency and a build step for no behaviour we lack.

import en from "./lang/en.js";
import fr from "./lang/fr.js";

export const LANGUAGES = [
  ["en", "English"],
  ["fr", "Français"],
];
const CATALOGUES = { en, fr };
// The tags for Intl: dates "2 Mar 2026" / "2 mars 2026", numbers "2.5" / "2,5".
const LOCALES = { en: "en-GB", fr: "fr-CA" };
const STORE_KEY = "exorehab.language";

let current = "en";
let plurals = new Intl.PluralRules(LOCALES.en);
const numberFormats = new Map();
const listeners = new Set();

export function isLanguage(code) {
  return Object.prototype.hasOwnProperty.call(CATALOGUES, code);
}

export function language() {
  return current;
}

export function locale() {
  return LOCALES[current];
}

// The language this browser used last (before anyone signs in), else its own.
export function remembered() {
  try {
    const kept = globalThis.localStorage?.getItem(STORE_KEY);
    if (kept && isLanguage(kept)) return kept;
  } catch {
    // storage refused (private mode): fall through
  }
  const own = String(globalThis.navigator?.language || "en").slice(0, 2).toLowerCase();
  return isLanguage(own) ? own : "en";
}

export function setLanguage(code) {
  const next = isLanguage(code) ? code : "en";
  try {
    globalThis.localStorage?.setItem(STORE_KEY, next);
  } catch {
    // not kept: the account's choice still applies at the next sign-in
  }
  if (next === current) return;
  current = next;
  plurals = new Intl.PluralRules(LOCALES[current]);
  numberFormats.clear();
  if (globalThis.document?.documentElement) {
    document.documentElement.lang = current;
    translateDocument();
  }
  for (const fn of listeners) fn(current);
}

// fn(code) after every change of language; returns the function that removes it.
export function onLanguage(fn) {
  listeners.add(fn);
  return () => listeners.delete(fn);
}

export function has(key) {
  return key in CATALOGUES.en;
}

export function t(key, params = {}) {
  let text = CATALOGUES[current][key] ?? CATALOGUES.en[key];
  if (text === undefined) {
    console.error(`i18n: no text for "${key}"`);
    return key;
  }
  if (typeof text === "object") {
    const n = Number(params.n);
    text = text[plurals.select(n)] ?? text.other;
  }
  return text.replace(/\{(\w+)\}/g, (whole, name) =>
    name in params ? show(params[name]) : whole,
  );
}

function show(value) {
  if (typeof value === "number" && Number.isFinite(value)) {
    return formatter(Number.isInteger(value) ? 0 : null).format(value);
  }
  return String(value);
}

function formatter(digits) {
  const k = digits === null ? "any" : digits;
  let f = numberFormats.get(k);
  if (!f) {
    const opts =
      digits === null
        ? { maximumFractionDigits: 6, useGrouping: false }
        : { minimumFractionDigits: digits, maximumFractionDigits: digits, useGrouping: false };
    f = new Intl.NumberFormat(LOCALES[current], opts);
    numberFormats.set(k, f);
  }
  return f;
}

// A number for reading (never for an <input>'s value, which wants "2.5" in every
// language): "2,50" in French.
export function formatNumber(value, digits = 2) {
  if (value === null || value === undefined || value === "" || Number.isNaN(Number(value))) {
    return "—";
  }
  const v = Number(value);
  // no "-0.0": a value that rounds to zero is shown as zero
  const rounded = Math.abs(v) < 0.5 * 10 ** -digits ? 0 : v;
  return formatter(digits).format(rounded);
}

export function translateDocument(root = globalThis.document) {
  if (!root?.querySelectorAll) return;
  for (const el of root.querySelectorAll("[data-i18n]")) el.textContent = t(el.dataset.i18n);
  for (const el of root.querySelectorAll("[data-i18n-attr]")) {
    for (const pair of el.dataset.i18nAttr.split(",")) {
      const [attr, key] = pair.split(":").map((s) => s.trim());
      el.setAttribute(attr, t(key));
    }
  }
}

// Tables that pages index as before (JOINT_WORDS[j], STATE_WORDS[state]), read in the
// current language at each use: tList("joint.word", 7)[3] is t("joint.word.3").
export function tList(prefix, n) {
  return new Proxy(Array.from({ length: n }, (_, i) => i), {
    get(target, prop, receiver) {
      if (typeof prop === "string" && /^\d+$/.test(prop)) {
        return Number(prop) < n ? t(`${prefix}.${prop}`) : undefined;
      }
      return Reflect.get(target, prop, receiver);
    },
  });
}

// The names under a prefix, in the catalogue's order: keysOf("state") → ["idle", …]
// (the keys "state.<name>", not "state.<name>.<more>").
export function keysOf(prefix) {
  const start = `${prefix}.`;
  return Object.keys(CATALOGUES.en)
    .filter((k) => k.startsWith(start) && !k.slice(start.length).includes("."))
    .map((k) => k.slice(start.length));
}

// A table of the names under a prefix: tMap("state").running is t("state.running").
export function tMap(prefix) {
  const keys = keysOf(prefix);
  return new Proxy(Object.fromEntries(keys.map((k) => [k, k])), {
    get(target, prop) {
      return typeof prop === "string" && keys.includes(prop) ? t(`${prefix}.${prop}`) : undefined;
    },
  });
}
