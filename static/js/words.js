// The clinical vocabulary: what the dashboard calls things, in plain words first, with
// the engineering name kept for a "details" fold. One place for every page (the live
// view, the session form, the record and the report): a page never spells a
// controller's or a metric's name itself.
//
// The joints' plain names are the server's too (app/server/validation.py JOINT_WORDS:
// its messages say "Elbow: 150° is past the device's limit of 120°");
// tests/server/test_messages.py keeps the two lists equal.

import { h } from "./dom.js";

export const JOINT_WORDS = [
  "Shoulder abduction",
  "Shoulder flexion",
  "Shoulder rotation",
  "Elbow",
  "Forearm rotation",
  "Wrist deviation",
  "Wrist flexion",
];

// A plot's title for joint j (0-based): "Elbow (J4)".
export function jointTitle(j) {
  return `${JOINT_WORDS[j]} (J${j + 1})`;
}

// The server's controller names (control.controllers.CONTROLLER_NAMES): the API has no
// list of them. `plain` is what a therapist reads; `detail` the engineering name.
export const CONTROLLERS = [
  ["rbf-ftsmc-pp", "adaptive (paper)", "RBF-FTSMC with prescribed performance: the seed paper's law (eq 37)"],
  [
    "rbf-ftsmc-pp-hardened",
    "adaptive, hardened",
    "RBF-FTSMC with prescribed performance, hardened against actuator lag and noise",
  ],
  ["ftsmc-pp", "sliding mode in a band", "FTSMC with prescribed performance, no RBF"],
  ["ftsmc", "sliding mode", "fixed-time sliding mode (FTSMC)"],
  ["nftsmc", "sliding mode, comparison 1", "non-singular FTSMC (the paper's controller 1)"],
  ["fxtsmc", "sliding mode, comparison 2", "fixed-time SMC (the paper's controller 2)"],
  ["pd-gravity", "simple (PD with gravity)", "PD with gravity compensation"],
  ["computed-torque", "model-based", "computed torque"],
  ["computed-torque-dob", "model-based, load estimate", "computed torque with a disturbance observer"],
];
const CONTROLLER = new Map(CONTROLLERS.map(([id, plain, detail]) => [id, { plain, detail }]));

// "controller: adaptive (paper)": the plain name of a controller id (the id itself if
// unknown), and its engineering description.
export function controllerWords(id) {
  return CONTROLLER.get(id)?.plain || id;
}

export function controllerDetail(id) {
  const c = CONTROLLER.get(id);
  return c ? `${id}: ${c.detail}` : id;
}

export const MODE_WORDS = {
  passive: "passive (the robot moves the arm)",
  active: "active (the patient moves, the robot follows)",
  assistive: "assistive (the robot helps as needed)",
};

export function modeWords(mode) {
  return MODE_WORDS[mode] || mode;
}

// The session metrics (app/server/routers/sessions.py, GET /sessions/{id}/metrics
// "control"): key → [plain heading, engineering name with its unit, how to show it].
// `deg`: the API's value is in rad (shown in degrees); `raw`: shown as it comes.
export const METRICS = [
  ["max_abs_error", "Largest tracking error (°)", "max |e| = max |q − q_ref| (°)", "deg", 2],
  ["iae", "Tracking error over time (°·s)", "IAE: integral of |e| (°·s)", "deg", 3],
  ["time_outside_band", "Time outside the band (s)", "time with |e| ≥ φ(t) (s)", "raw", 2],
  ["tau_rms", "Typical effort (N·m)", "τ rms (N·m)", "raw", 2],
  ["tau_max", "Peak effort (N·m)", "τ max (N·m)", "raw", 2],
  ["chattering", "Smoothness (lower is smoother)", "chattering: the torque's total variation per second (N·m/s)", "raw", 1],
];

export const WORDS = {
  trackingError: "Tracking error",
  trackingErrorDetail: "e = q − q_ref in degrees, inside the performance band ±φ(t)",
  torques: "Motor effort (N·m)",
  torquesDetail: "joint torques τ (N·m)",
  smoothness: "Smoothness",
};

// A <details> fold with the engineering names: the plain text stays in view, the
// engineering one a click away ("details").
export function details(...children) {
  return h("details", { class: "eng" }, h("summary", {}, "details"), h("p", {}, ...children));
}

// "Elbow flexion × 3 at speed 1 (as designed)": one plan item in words.
export function planItem(name, repetitions, speed, restS = 0) {
  const s = Number(speed);
  const pace = s === 1 ? "speed 1 (as designed)" : s < 1 ? `speed ${s} (slower)` : `speed ${s} (faster)`;
  const rest = Number(restS) > 0 && repetitions > 1 ? `, ${Number(restS)} s rest between` : "";
  return `${name} × ${repetitions} at ${pace}${rest}`;
}
