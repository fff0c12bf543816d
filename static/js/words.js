// The clinical vocabulary: what the dashboard calls things, in plain words first, with
// the engineering name kept for a "details" fold. One place for every page (the live
// view, the session form, the record and the report): a page never spells a
// controller's or a metric's name itself.
//
// The words themselves are in lang/en.js and lang/fr.js (i18n.js). The joints' plain
// names are the server's too (app/server/validation.py JOINT_WORDS: its messages say
// "Elbow: 150° is past the device's limit of 120°"); tests/server/test_messages.py
// keeps the two equal.

import { h } from "./dom.js";
import { keysOf, t, tList, tMap } from "./i18n.js";

// The joints in plain words, in the current language (JOINT_WORDS[3] is "Elbow").
export const JOINT_WORDS = tList("joint.word", 7);

// A plot's title for joint j (0-based): "Elbow (J4)".
export function jointTitle(j) {
  return t("joint.withNumber", { word: JOINT_WORDS[j], n: j + 1 });
}

// The server's controller names (control.controllers.CONTROLLER_NAMES): the API has no
// list of them. t("controller.<id>") is what a therapist reads; ".detail" the
// engineering name.
export const CONTROLLER_IDS = keysOf("controller");

// "controller: adaptive (paper)": the plain name of a controller id (the id itself if
// unknown), and its engineering description.
export function controllerWords(id) {
  return CONTROLLER_IDS.includes(id) ? t(`controller.${id}`) : id;
}

export function controllerDetail(id) {
  return CONTROLLER_IDS.includes(id) ? `${id}: ${t(`controller.${id}.detail`)}` : id;
}

export const MODE_IDS = keysOf("mode");
export const MODE_WORDS = tMap("mode");

export function modeWords(mode) {
  return MODE_WORDS[mode] || mode;
}

// The session metrics (app/server/routers/sessions.py, GET /sessions/{id}/metrics
// "control"): [key, how to show it, digits]; t("metric.<key>") is the plain heading
// (with its unit), t("metric.<key>.detail") the engineering name.
// `deg`: the API's value is in rad (shown in degrees); `raw`: shown as it comes.
export const METRIC_KEYS = [
  ["max_abs_error", "deg", 2],
  ["iae", "deg", 3],
  ["time_outside_band", "raw", 2],
  ["tau_rms", "raw", 2],
  ["tau_max", "raw", 2],
  ["chattering", "raw", 1],
];

export const WORDS = tMap("words");

// A <details> fold with the engineering names: the plain text stays in view, the
// engineering one a click away ("details").
export function details(...children) {
  return h("details", { class: "eng" }, h("summary", {}, t("common.details")), h("p", {}, ...children));
}

// "Elbow flexion × 3 at speed 1 (as designed)": one plan item in words.
export function planItem(name, repetitions, speed, restS = 0) {
  const s = Number(speed);
  const pace =
    s === 1
      ? t("plan.paceSame")
      : t(s < 1 ? "plan.paceSlower" : "plan.paceFaster", { speed: s });
  const rest = Number(restS) > 0 && repetitions > 1 ? t("plan.rest", { s: Number(restS) }) : "";
  return t("plan.item", { name, n: repetitions, pace, rest });
}
