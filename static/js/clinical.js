// A session's clinical record as the pages show it: when it happened (the clinic's
// time zone, dates.js), pain before and after (visual analogue scale, 0–10), fatigue
// (Borg CR10) and the therapist's sign-off. The record page edits them
// (pages/history_session.js, PATCH /sessions/{id}); the reports print them.

import { dateTime } from "./dates.js";
import { h, num } from "./dom.js";

// Borg CR10: 0–10 in half steps, with its verbal anchors.
export const BORG_CR10 = [
  [0, "Nothing at all"],
  [0.5, "Extremely weak (just noticeable)"],
  [1, "Very weak"],
  [1.5, ""],
  [2, "Weak (light)"],
  [2.5, ""],
  [3, "Moderate"],
  [3.5, ""],
  [4, ""],
  [4.5, ""],
  [5, "Strong (heavy)"],
  [5.5, ""],
  [6, ""],
  [6.5, ""],
  [7, "Very strong"],
  [7.5, ""],
  [8, ""],
  [8.5, ""],
  [9, ""],
  [9.5, ""],
  [10, "Extremely strong (maximal)"],
];

export function fatigueWords(value) {
  if (value === null || value === undefined) return "—";
  const found = BORG_CR10.find(([v]) => v === value);
  return found && found[1] ? `${value} (${found[1].toLowerCase()})` : String(value);
}

export function painWords(value) {
  return value === null || value === undefined ? "—" : `${num(value, 1)} / 10`;
}

export function signedOffWords(session) {
  return session.signed_off_at
    ? `Signed off by ${session.signed_off_by} on ${dateTime(session.signed_off_at)}`
    : "Not signed off";
}

// When: planned, started, ended (each "—" when it has not happened).
export function datesList(session) {
  const items = [
    ["Planned", session.created_at],
    ["Started", session.started_at],
    ["Ended", session.ended_at],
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
    ["Pain before (VAS)", painWords(session.pain_before)],
    ["Pain after (VAS)", painWords(session.pain_after)],
    ["Fatigue (Borg CR10)", fatigueWords(session.fatigue)],
    ["Sign-off", signedOffWords(session)],
  ];
  return h(
    "dl",
    { class: "facts-grid session-scores" },
    items.map(([k, v]) => h("div", {}, h("dt", {}, k), h("dd", {}, v))),
  );
}
