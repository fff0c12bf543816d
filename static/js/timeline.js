// A session's timeline (GET /sessions/{id}/events): the events in words for the live
// view, the history and the report ("12.3 s — Emergency stop pressed by alice"), and
// the marks the plots draw at each event's session time (plots.js markerPlugin).

import { get } from "./api.js";
import { clear, h, num } from "./dom.js";
import { has, locale, t } from "./i18n.js";

// A safety stop: drawn in red on the plots, counted in the record's summary.
export const SAFETY_KINDS = new Set(["fault", "estop", "abort"]);

// What happened ("live.event.<kind>"), and what it means after "by who"
// ("live.event.<kind>.meaning", for some kinds); an assistance change's reason is
// "50 % → 70 %".

// One event in plain words, with who did it and why: "Emergency stop pressed by
// alice: torque off", "Stopped by a safety fault: the elbow moved at …".
export function eventWords(e) {
  const known = has(`live.event.${e.kind}`);
  const what = known ? t(`live.event.${e.kind}`) : e.kind;
  const meaning = known && has(`live.event.${e.kind}.meaning`) ? t(`live.event.${e.kind}.meaning`) : "";
  // an e-stop's own reason only repeats "emergency stop pressed: torque off, …"
  const reason = e.reason && !(e.kind === "estop" && /^emergency stop/i.test(e.reason)) ? e.reason : "";
  const why = reason || meaning || "";
  const done = e.who ? t("live.event.by", { what, who: e.who }) : what;
  return why ? t("live.event.why", { what: done, why }) : done;
}

// When: the session clock when known, else the time of day.
export function eventTime(e) {
  if (typeof e.session_t === "number") return t("live.event.seconds", { s: num(e.session_t, 1) });
  const at = new Date(e.at);
  return Number.isNaN(at.getTime()) ? "—" : at.toLocaleTimeString(locale(), { timeStyle: "medium" });
}

export function eventLine(e) {
  return `${eventTime(e)} — ${eventWords(e)}`;
}

// The list items of `events` (oldest first) into `list` (an <ol>).
export function fillTimeline(list, events) {
  if (!events || !events.length) {
    clear(list, h("li", { class: "empty" }, t(events ? "live.event.none" : "live.event.failed")));
    return list;
  }
  return clear(
    list,
    events.map((e) =>
      h(
        "li",
        { class: SAFETY_KINDS.has(e.kind) ? "event safety" : "event", dataset: { kind: e.kind } },
        eventLine(e),
      ),
    ),
  );
}

export function timelineList(events) {
  return fillTimeline(h("ol", { class: "timeline", "aria-label": t("live.events") }), events);
}

// The plots' marks: one per event that has a session time.
export function eventMarks(events) {
  return (events || [])
    .filter((e) => typeof e.session_t === "number")
    .map((e) => ({ t: e.session_t, kind: e.kind, safety: SAFETY_KINDS.has(e.kind), label: eventWords(e) }));
}

// "1 safety fault, 1 emergency stop" (or "none"), for the record's summary.
export function safetySummary(events) {
  if (!events) return "—";
  const count = (kind) => events.filter((e) => e.kind === kind).length;
  const parts = [];
  for (const kind of ["fault", "estop", "abort"]) {
    const n = count(kind);
    if (n) parts.push(t(`live.safety.${kind}`, { n }));
  }
  return parts.length ? parts.join(t("live.safety.and")) : t("common.none");
}

export async function loadEvents(id) {
  return (await get(`/sessions/${id}/events`)).events;
}

// The live view's timeline: `list` is kept up to date (now, on refresh(), and every
// few seconds: the runtime's journal reaches the server a little after the state),
// `marks()` is what the plots draw; `onChange` runs when the events changed.
export function liveTimeline(id, list, { everyMs = 3000, onChange = null } = {}) {
  let events = [];
  let key = "";
  let alive = true;
  let inFlight = false;
  async function refresh() {
    if (!alive || inFlight) return;
    inFlight = true;
    try {
      const got = await loadEvents(id);
      const k = got.map((e) => `${e.seq}|${e.at}|${e.kind}`).join(",");
      if (alive && k !== key) {
        key = k;
        events = got;
        fillTimeline(list, events);
        if (onChange) onChange(events);
      }
    } catch {
      // a lost request: the next one will do
    } finally {
      inFlight = false;
    }
  }
  fillTimeline(list, events);
  const timer = setInterval(refresh, everyMs);
  refresh();
  return {
    refresh,
    marks: () => eventMarks(events),
    events: () => events,
    destroy() {
      alive = false;
      clearInterval(timer);
    },
  };
}
