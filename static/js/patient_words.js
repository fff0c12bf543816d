// The patient screen's logic, with no DOM (tests/ui/test_patient_screen.py runs it in
// Node): which words the patient reads, which joint the picture shows, and where on
// the track the target and the hand are. The page is pages/patient_screen.js.
//
// The words are for the patient, not the clinician: plain, short, calm, never an
// engineering term, never a number but the repetition count, never a reproach (a large
// error says "take your time", not "wrong"). The sentences are the catalogue's
// ("patientScreen.say.<situation>", static/js/lang/), read in the current language.

import { t, tList, tMap } from "./i18n.js";

// soon, ready, good, near, far, rest, stoppedByTherapist, stopped, done, connecting,
// closed, unavailable
export const SAY = tMap("patientScreen.say");

// The BroadcastChannel on which the live view hands a fresh viewing token to the open
// patient screens (patient_link.js → pages/patient_screen.js).
export const CHANNEL = "exorehab.patient-screen";

// The joint a patient moves, as they would say it ("follow the circle with your elbow").
export const BODY_PART = tList("patientScreen.bodyPart", 7);

/** What the patient is asked to do with the main joint: "Follow the circle with your elbow". */
export function taskWords(joint) {
  return t("patientScreen.task", { part: BODY_PART[joint] });
}

// Tracking error on the main joint [°]: "good" within max(GOOD_DEG, the band φ), "near"
// within max(NEAR_DEG, 3 φ), "far" beyond. 5° is about what a therapist calls on the
// movement; the prescribed band φ(t) is wider at the start of a run (the controller's
// own tolerance then), so the praise does not wait for it to narrow.
export const GOOD_DEG = 5;
export const NEAR_DEG = 15;

/** "good" | "near" | "far" for a tracking error (degrees, ≥ 0); null when unknown. */
export function trackingTone(errorDeg, bandDeg = 0) {
  if (!Number.isFinite(errorDeg)) return null;
  const band = Number.isFinite(bandDeg) ? Math.max(0, bandDeg) : 0;
  if (errorDeg <= Math.max(GOOD_DEG, band)) return "good";
  if (errorDeg <= Math.max(NEAR_DEG, 3 * band)) return "near";
  return "far";
}

/** The sentence for the session's state (the stream's `state`), the tracking tone while
 * it runs, and the link: "closed" (the token is refused, the session is not there),
 * "connecting" (the stream is down, being retried), "unavailable" or "open". */
export function feedbackWords({ state, tone = null, link = "open" }) {
  if (link === "closed") return SAY.closed;
  if (link === "unavailable") return SAY.unavailable;
  const ended = state === "completed" || state === "stopped" || state === "faulted" || state === "aborted";
  if (link === "connecting" && !ended) return SAY.connecting;
  switch (state) {
    case "armed":
      return SAY.ready;
    case "running":
      return SAY[tone || "good"];
    case "paused":
      return SAY.rest;
    case "completed":
      return SAY.done;
    case "stopped":
      return SAY.stoppedByTherapist;
    case "faulted":
    case "aborted":
      return SAY.stopped;
    default: // idle, or no control process yet
      return SAY.soon;
  }
}

/** A tone that changes only once a new one has been offered for `holdMs` without a
 * break: the words on a calm screen do not flicker with every bump of the error. The
 * first tone is taken at once. `offer(tone, nowMs)` returns the tone to show. */
export class Steady {
  constructor(holdMs = 1500) {
    this.holdMs = holdMs;
    this.shown = null;
    this.candidate = null;
    this.since = 0;
  }

  offer(tone, nowMs) {
    if (tone === null || tone === undefined) return this.shown;
    if (this.shown === null || tone === this.shown) {
      this.shown = tone;
      this.candidate = null;
      return this.shown;
    }
    if (tone !== this.candidate) {
      this.candidate = tone;
      this.since = nowMs;
    } else if (nowMs - this.since >= this.holdMs) {
      this.shown = tone;
      this.candidate = null;
    }
    return this.shown;
  }
}

/** The repetition count: {count: "3 of 10", exercise: "Exercise 1 of 2" (empty with one
 * exercise)}. `repetition` is the 0-based index of the repetition in progress, as the
 * runtime's status and the live page count (app/runtime/worker.py status()); `plan`
 * the repetitions of each exercise (the stream's first message). Before the start the
 * count is 0; once the session is completed, all. Empty without a plan. */
export function countWords({ state, exerciseIndex, repetition, plan }) {
  if (!Array.isArray(plan) || plan.length === 0) return { count: "", exercise: "" };
  const last = plan.length - 1;
  let i = Number.isInteger(exerciseIndex) ? Math.min(Math.max(exerciseIndex, 0), last) : 0;
  if (state === "completed") i = last;
  const total = plan[i];
  let n;
  if (state === "completed") n = total;
  else if (state === "idle" || state === null || state === undefined || !Number.isInteger(repetition)) n = 0;
  else n = Math.min(repetition + 1, total);
  return {
    count: t("patientScreen.count", { n, total }),
    exercise: plan.length > 1 ? t("patientScreen.exercise", { i: i + 1, total: plan.length }) : "",
  };
}

// The joint the picture shows: the one whose reference moves most in this exercise
// (spans of q_ref, degrees). Another joint takes over only when its span is SWITCH
// times the shown one's; none that moved less than MOVES_DEG counts (held still, the
// elbow is shown: the most common exercise's joint).
export const MOVES_DEG = 3;
const SWITCH = 1.5;
export const DEFAULT_JOINT = 3;

export function mainJoint(spans, current = DEFAULT_JOINT) {
  let best = -1;
  for (let j = 0; j < spans.length; j++) {
    if (Number.isFinite(spans[j]) && spans[j] >= MOVES_DEG && (best < 0 || spans[j] > spans[best])) best = j;
  }
  if (best < 0) return current;
  const now = Number.isFinite(spans[current]) ? spans[current] : 0;
  return now >= MOVES_DEG && spans[best] < SWITCH * now ? current : best;
}

/** The track's range [lo, hi] (degrees) grown to hold `values` with a margin: it only
 * grows (the picture does not jump back), and spans at least MIN_SPAN_DEG. */
export const MIN_SPAN_DEG = 20;

export function growRange(range, values) {
  const finite = values.filter(Number.isFinite);
  if (!finite.length || (range && finite.every((v) => v >= range[0] && v <= range[1]))) return range;
  let lo = Math.min(...finite, ...(range ? [range[0]] : []));
  let hi = Math.max(...finite, ...(range ? [range[1]] : []));
  const margin = 0.1 * (hi - lo);
  lo -= margin;
  hi += margin;
  if (hi - lo < MIN_SPAN_DEG) {
    const mid = (lo + hi) / 2;
    [lo, hi] = [mid - MIN_SPAN_DEG / 2, mid + MIN_SPAN_DEG / 2];
  }
  return [lo, hi];
}

/** Where `deg` is on the track, 0 (lo) to 1 (hi). */
export function trackPosition(range, deg) {
  if (!range || !Number.isFinite(deg)) return 0.5;
  const span = range[1] - range[0];
  return span > 0 ? Math.min(1, Math.max(0, (deg - range[0]) / span)) : 0.5;
}
