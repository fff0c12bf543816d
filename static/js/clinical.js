// A session's clinical record as the pages show it: when it happened (the clinic's
// time zone, dates.js), pain before and after (visual analogue scale, 0–10), fatigue
// (Borg CR10) and the therapist's sign-off. The record page edits them
// (pages/history_session.js, PATCH /sessions/{id}); the reports print them.

import { dateTime } from "./dates.js";
import { h, num } from "./dom.js";
import { has, t } from "./i18n.js";

// Borg CR10: 0–10 in half steps, with its verbal anchors: [value, the anchor's key
// (history.borg.<key>) or null].
export const BORG_CR10 = [
  [0, "nothing"],
  [0.5, "justNoticeable"],
  [1, "veryWeak"],
  [1.5, null],
  [2, "weak"],
  [2.5, null],
  [3, "moderate"],
  [3.5, null],
  [4, null],
  [4.5, null],
  [5, "strong"],
  [5.5, null],
  [6, null],
  [6.5, null],
  [7, "veryStrong"],
  [7.5, null],
  [8, null],
  [8.5, null],
  [9, null],
  [9.5, null],
  [10, "maximal"],
];

function anchor(value) {
  const found = BORG_CR10.find(([v]) => v === value);
  return found && found[1] ? t(`history.borg.${found[1]}`) : null;
}

// The form's choice: "3: Moderate" ("3,5" where there is no anchor; "0,5: …" in French).
export function borgOption(value) {
  const words = anchor(value);
  return words ? t("history.borgOption", { v: value, words }) : num(value, value % 1 ? 1 : 0);
}

export function fatigueWords(value) {
  if (value === null || value === undefined) return "—";
  const words = anchor(value);
  return words ? t("history.fatigueWords", { v: value, words: words.toLowerCase() }) : num(value, value % 1 ? 1 : 0);
}

// A session's state in one word ("completed"); the server's value itself if the
// catalogue does not know it.
export function stateWord(state) {
  return has(`history.state.${state}`) ? t(`history.state.${state}`) : state;
}

export function painWords(value) {
  return value === null || value === undefined ? "—" : `${num(value, 1)} / 10`;
}

export function signedOffWords(session) {
  return session.signed_off_at
    ? t("history.signedOffOn", { user: session.signed_off_by, when: dateTime(session.signed_off_at) })
    : t("history.notSigned");
}

// When: planned, started, ended (each "—" when it has not happened).
export function datesList(session) {
  const items = [
    [t("history.date.planned"), session.created_at],
    [t("history.date.started"), session.started_at],
    [t("history.date.ended"), session.ended_at],
  ];
  return h(
    "dl",
    { class: "facts-grid session-dates" },
    items.map(([k, v]) =>
      h("div", {}, h("dt", {}, k), h("dd", {}, v ? h("time", { datetime: v }, dateTime(v)) : "—")),
    ),
  );
}

// The scores and sign-off, read only (the printed report).
export function scoresList(session) {
  const items = [
    [t("patients.progress.painBeforeVas"), painWords(session.pain_before)],
    [t("patients.progress.painAfterVas"), painWords(session.pain_after)],
    [t("patients.progress.fatigueBorg"), fatigueWords(session.fatigue)],
    [t("history.label.signOff"), signedOffWords(session)],
  ];
  return h(
    "dl",
    { class: "facts-grid session-scores" },
    items.map(([k, v]) => h("div", {}, h("dt", {}, k), h("dd", {}, v))),
  );
}
