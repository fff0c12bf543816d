// The live view's therapy panel (issue 13, §3): how the patient takes part.
//
// - Assistance (assistive sessions): the level in force, in words ("Assistance 50 %"),
//   and a bounded slider with − and + buttons (steps of 5 %). Each change is sent to
//   POST /sessions/{id}/assistance: the control process uses it from its next period,
//   the server audits it and it becomes an "assistance" event of the timeline (marked
//   on the plots). Changes only while the session is live (armed, running, paused).

// - Rest: between repetitions (a plan item's rest_s) the arm holds still at the
//   exercise's start; the panel says "Rest — 4 s left" (body data-resting for styles).
// - Effort and participation (every therapy mode): the handle force the patient pushes
//   with ("Patient's effort 12 N") and their share of the movement's positive work
//   so far ("Participation 62 %"; control/participation.py defines it).

import { post } from "./api.js";
import { h, num } from "./dom.js";
import { t } from "./i18n.js";

const LIVE = new Set(["armed", "running", "paused"]);
const STEP = 5; // [%] one press of − or +

export function therapyPanel(session, { onChange = null } = {}) {
  const box = h("section", { class: "therapy", "aria-label": t("live.therapy") });
  const parts = [];
  if (session.mode === "assistive") parts.push(assistanceControl(session, onChange));
  parts.push(takingPart(session));
  if (session.exercises.some((x) => Number(x.rest_s) > 0)) parts.push(restNote());
  for (const p of parts) box.append(p.el);
  return {
    box,
    apply: (s) => parts.forEach((p) => p.apply(s)),
    show: (state) => parts.forEach((p) => p.show(state)),
  };
}

function percent(level) {
  return Math.round(Math.min(1, Math.max(0, Number(level) || 0)) * 100);
}

function assistanceControl(session, onChange) {
  let level = percent(session.assistance ?? 0.5);
  let state = session.state;
  let busy = false;
  const value = h("output", { class: "assist-value num", id: "assist-value" }, `${level} %`);
  const slider = h("input", {
    type: "range",
    min: "0",
    max: "100",
    step: String(STEP),
    value: String(level),
    id: "assist-slider",
    "aria-label": t("live.assist"),
    "aria-valuetext": `${level} %`,
  });
  const less = h("button", { type: "button", class: "secondary assist-less", "aria-label": t("live.assist.less") }, "−");
  const more = h("button", { type: "button", class: "secondary assist-more", "aria-label": t("live.assist.more") }, "+");
  const error = h("p", { class: "alert assist-error", role: "alert", hidden: true });
  const el = h(
    "div",
    { class: "assistance", role: "group", "aria-labelledby": "assist-h" },
    h("div", { class: "assist-head" }, h("span", { class: "label", id: "assist-h" }, t("live.assist")), value),
    h("div", { class: "assist-row" }, less, slider, more),
    h("p", { class: "hint" }, t("live.assist.hint")),
    error,
  );

  function render() {
    value.textContent = `${level} %`;
    if (document.activeElement !== slider) slider.value = String(level);
    slider.setAttribute("aria-valuetext", `${level} %`);
    const off = busy || !LIVE.has(state);
    for (const c of [slider, less, more]) c.disabled = off;
    less.disabled = off || level <= 0;
    more.disabled = off || level >= 100;
  }

  async function send(target) {
    const want = Math.min(100, Math.max(0, Math.round(target / STEP) * STEP));
    if (want === level) return render();
    busy = true;
    error.hidden = true;
    render();
    try {
      const s = await post(`/sessions/${session.id}/assistance`, { level: want / 100 });
      if (typeof s.assistance === "number") level = percent(s.assistance);
      if (onChange) onChange();
    } catch (e) {
      error.textContent = t("live.assist.failed", { why: e.message });
      error.hidden = false;
    } finally {
      busy = false;
      render();
    }
  }

  slider.addEventListener("change", () => send(Number(slider.value)));
  slider.addEventListener("input", () => (value.textContent = `${slider.value} %`));
  less.addEventListener("click", () => send(level - STEP));
  more.addEventListener("click", () => send(level + STEP));
  render();
  return {
    el,
    apply(s) {
      if (!busy && typeof s.assistance === "number") level = percent(s.assistance);
    },
    show(st) {
      state = st;
      render();
    },
  };
}

// "Participation 62 %": a share (0..1) in words; "—" before anything moved.
export function participationWords(share) {
  return typeof share === "number" ? `${Math.round(share * 100)} %` : "—";
}

function takingPart(session) {
  const effort = h("span", { class: "num", id: "patient-effort" }, "—");
  const share = h("span", { class: "num", id: "participation" }, participationWords(session.participation));
  const el = h(
    "dl",
    { class: "taking-part" },
    h("div", {}, h("dt", { class: "label" }, t("live.effort")), h("dd", {}, effort)),
    h(
      "div",
      { title: t("live.participationTitle") },
      h("dt", { class: "label" }, t("live.participation")),
      h("dd", {}, share),
    ),
  );
  return {
    el,
    apply(s) {
      if (typeof s.effort_n === "number") effort.textContent = `${num(s.effort_n, 0)} N`;
      if ("participation" in s) share.textContent = participationWords(s.participation);
    },
    show() {},
  };
}

function restNote() {
  const el = h("p", { class: "rest-note", id: "rest-note", role: "status", hidden: true });
  return {
    el,
    apply(s) {
      if (!("resting" in s)) return;
      el.hidden = !s.resting;
      const left = typeof s.rest_left_s === "number";
      const words = left ? t("live.restLeft", { s: Math.ceil(s.rest_left_s) }) : t("live.rest");
      el.textContent = s.resting ? words : "";
      document.body.dataset.resting = s.resting ? "true" : "false";
    },
    show() {},
  };
}
