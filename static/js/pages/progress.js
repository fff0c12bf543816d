// #/patients/{id}/progress?from=…&to=…: a patient's course of therapy
// (GET /patients/{id}/progress): trend plots over the sessions (range reached per
// joint, tracking error, pain and fatigue), the sessions in a table, and two sessions
// side by side. Dates are the clinic's (dates.js); from/to are days of its calendar.
// The printable course report (pages/report.js) reuses the plots and the table.

import { get } from "../api.js";
import { fatigueWords, painWords } from "../clinical.js";
import { date, dateTime, day, loadClinicZone, setClinicZone } from "../dates.js";
import { clear, failure, field, h, JOINT_COLOURS, JOINTS, num, options, pageTitle } from "../dom.js";
import { has, t } from "../i18n.js";
import { linesOptions, makePlot } from "../plots.js";
import { JOINT_WORDS } from "../words.js";
import { sideWord } from "./patients.js";

const MOVED_DEG = 1.0; // a joint that moved less than this in every session is left out
const PAIN_COLOURS = ["#b91c1c", "#1f5fbf", "#15803d"];

// The course of patient `id` between two days ("" for open ends), and the patient.
export async function loadCourse(id, from, to) {
  const params = new URLSearchParams();
  if (from) params.set("from", from);
  if (to) params.set("to", to);
  const qs = params.toString();
  const [course, patient] = await Promise.all([
    get(`/patients/${id}/progress${qs ? `?${qs}` : ""}`),
    get(`/patients/${id}`),
    loadClinicZone(),
  ]);
  setClinicZone(course.time_zone);
  return { course, patient };
}

// The preamble of the pages of a course (this one and the course report): the period
// from the query, the page's title ("Progress · P-101"), `loading` meanwhile, and the
// failure shown in `main` (then null). Resolves to {from, to, qs, course, patient}: qs
// is the period as a query string ("from=…&to=…", "" for all sessions).
export async function coursePage(main, id, query, { title, loading }) {
  const from = query.get("from") || "";
  const to = query.get("to") || "";
  pageTitle(title);
  clear(main, h("p", { class: "loading" }, loading));
  let loaded;
  try {
    loaded = await loadCourse(id, from, to);
  } catch (e) {
    failure(main, e);
    return null;
  }
  pageTitle(`${title} · ${loaded.patient.code}`);
  const qs = new URLSearchParams({ ...(from && { from }), ...(to && { to }) }).toString();
  return { from, to, qs, ...loaded };
}

// Joints that moved (range reached ≥ MOVED_DEG) in at least one session, by index.
export function movedJoints(sessions) {
  const moved = [];
  for (let j = 0; j < JOINTS.length; j++) {
    if (sessions.some((s) => s.rom_range_deg && s.rom_range_deg[j] >= MOVED_DEG)) moved.push(j);
  }
  return moved;
}

function exercisesText(s) {
  return s.exercises.map((x) => `${x.name} × ${x.repetitions}`).join(", ");
}

function modeText(s) {
  if (s.mode === "assistive" && s.assistance !== null) {
    return t("patients.progress.modeAssist", { pct: Math.round(s.assistance * 100) });
  }
  return has(`patients.progress.mode.${s.mode}`) ? t(`patients.progress.mode.${s.mode}`) : s.mode;
}

// x: the sessions in order (0, 1, …), labelled with their dates; a stride keeps the
// labels apart on a narrow plot.
function sessionAxis(opts, labels, { unit = "", top = null } = {}) {
  const [x, y] = opts.axes;
  const splits = (u) => {
    const fit = Math.max(1, Math.floor(u.bbox.width / (window.devicePixelRatio || 1) / 90));
    const stride = Math.max(1, Math.ceil(labels.length / fit));
    const out = [];
    for (let i = 0; i < labels.length; i += stride) out.push(i);
    return out;
  };
  return {
    ...opts,
    scales: {
      ...opts.scales,
      x: { time: false, range: () => [-0.5, Math.max(labels.length - 0.5, 0.5)] },
      // from 0: a range, an error and a score are all read against their zero
      y: { range: (u, min, max) => [0, top ?? (Math.max(max ?? 0, 1e-3) * 1.15)] },
    },
    axes: [
      { ...x, size: 34, splits, values: (u, ticks) => ticks.map((i) => labels[i] ?? "") },
      { ...y, values: (u, ticks) => tickLabels(ticks, unit) },
    ],
    series: opts.series.map((s, i) => (i ? { ...s, spanGaps: true, points: { show: true, size: 7 } } : s)),
  };
}

// Tick labels with as many decimals as their spacing needs (0.035°, 0.040°, …), never "-0".
function tickLabels(ticks, unit) {
  const step = ticks.length > 1 ? Math.abs(ticks[1] - ticks[0]) : 1;
  const digits = Math.min(4, Math.max(0, -Math.floor(Math.log10(step || 1))));
  return ticks.map((v) => `${num(v, digits)}${unit}`);
}

// "-0.0" (or "-0,0") as "0.0": a change that rounds to nothing has no sign.
function noMinusZero(text) {
  return /^-0([.,]0+)?$/.test(text) ? text.slice(1) : text;
}

function trendPlot(grid, { title, unit, labels, colours, columns, dates, height, top = null }) {
  const box = h("div", { class: "plot-box plot-trend", dataset: { dates: dates.join(",") } });
  grid.append(h("figure", { class: "trend" }, h("figcaption", {}, title), box));
  const opts = sessionAxis(linesOptions({ title: "", labels, colours, unit, height }), dates, { unit, top });
  return makePlot(box, opts, [dates.map((_, i) => i), ...columns]);
}

// The trend plots of `sessions` into `box`; returns a function that destroys them.
export function trendPlots(box, sessions, { height = 200 } = {}) {
  if (!sessions.length) return () => {};
  const dates = sessions.map((s) => day(s.date));
  const moved = movedJoints(sessions);
  const charts = [];
  const grid = h("div", { class: "trend-plots" });
  box.append(grid);
  if (moved.length) {
    const labels = moved.map((j) => JOINT_WORDS[j]);
    const colours = moved.map((j) => JOINT_COLOURS[j]);
    charts.push(
      trendPlot(grid, {
        title: t("patients.progress.plotRange"),
        unit: "°",
        labels,
        colours,
        dates,
        height,
        columns: moved.map((j) => sessions.map((s) => (s.rom_range_deg ? s.rom_range_deg[j] : null))),
      }),
      trendPlot(grid, {
        title: t("patients.progress.plotError"),
        unit: "°",
        labels,
        colours,
        dates,
        height,
        columns: moved.map((j) => sessions.map((s) => (s.tracking_error_rms_deg ? s.tracking_error_rms_deg[j] : null))),
      }),
    );
  } else {
    grid.append(h("p", { class: "empty" }, t("patients.progress.noMove")));
  }
  charts.push(
    trendPlot(grid, {
      title: t("patients.progress.plotPain"),
      unit: "",
      labels: [t("patients.progress.painBefore"), t("patients.progress.painAfter"), t("patients.progress.fatigue")],
      colours: PAIN_COLOURS,
      dates,
      height,
      top: 10,
      columns: ["pain_before", "pain_after", "fatigue"].map((k) => sessions.map((s) => s[k])),
    }),
  );
  window.exorehab.plotUpdates += 1;
  return () => charts.forEach((c) => c.destroy());
}

function romText(s, j) {
  return s.rom_min_deg && s.rom_max_deg
    ? `${noMinusZero(num(s.rom_min_deg[j], 1))} … ${noMinusZero(num(s.rom_max_deg[j], 1))}`
    : "—";
}

// The sessions of the course, one row each (`notes`: with the session notes).
export function sessionsTable(sessions, { notes = false } = {}) {
  const moved = movedJoints(sessions);
  const head = [
    t("patients.progress.col.date"),
    t("patients.progress.col.session"),
    t("patients.progress.col.exercises"),
    t("patients.progress.col.mode"),
    ...moved.map((j) => t("patients.progress.col.range", { joint: JOINT_WORDS[j] })),
    ...moved.map((j) => t("patients.progress.col.error", { joint: JOINT_WORDS[j] })),
    t("patients.progress.col.reps"),
    t("patients.progress.col.participation"),
    t("patients.progress.painBefore"),
    t("patients.progress.painAfter"),
    t("patients.progress.fatigue"),
    t("patients.progress.col.signed"),
    ...(notes ? [t("patients.progress.col.notes")] : []),
  ];
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "list course-sessions" },
      h("caption", {}, t("patients.progress.count", { n: sessions.length })),
      h("thead", {}, h("tr", {}, head.map((text) => h("th", { scope: "col" }, text)))),
      h(
        "tbody",
        {},
        sessions.map((s) =>
          h(
            "tr",
            { dataset: { session: String(s.session_id) } },
            h("th", { scope: "row" }, h("time", { datetime: s.started_at }, dateTime(s.started_at))),
            h("td", {}, h("a", { href: `#/history/${s.session_id}` }, t("patients.progress.session", { id: s.session_id }))),
            h("td", {}, exercisesText(s)),
            h("td", {}, modeText(s)),
            moved.map((j) => h("td", { class: "num" }, romText(s, j))),
            moved.map((j) => h("td", { class: "num" }, s.tracking_error_rms_deg ? num(s.tracking_error_rms_deg[j], 2) : "—")),
            h("td", { class: "num reps" }, t("patients.progress.repsOf", { done: s.repetitions_done, planned: s.exercises.reduce((n, x) => n + x.repetitions, 0) })),
            h("td", { class: "num participation" }, participationWords(s.participation)),
            h("td", { class: "num" }, painWords(s.pain_before)),
            h("td", { class: "num" }, painWords(s.pain_after)),
            h("td", {}, fatigueWords(s.fatigue)),
            h("td", {}, s.signed_off_at ? t("patients.progress.signedBy", { user: s.signed_off_by, date: date(s.signed_off_at) }) : t("patients.progress.notSigned")),
            notes ? h("td", { class: "notes" }, s.notes || "") : null,
          ),
        ),
      ),
    ),
  );
}

// The patient's share of the movement's work (control.participation), or "—" where
// it was not measured (a passive session, or too little movement).
function participationWords(p) {
  return p === null || p === undefined ? "—" : `${Math.round(p * 100)} %`;
}

function durationText(seconds) {
  if (seconds === null || seconds === undefined) return "—";
  return seconds < 90 ? `${num(seconds, 0)} s` : `${num(seconds / 60, 1)} min`;
}

function change(a, b, digits = 1, unit = "°") {
  if (a === null || a === undefined || b === null || b === undefined) return "—";
  const d = b - a;
  const text = noMinusZero(num(d, digits));
  return `${d > 0 && text !== num(0, digits) ? "+" : ""}${text}${unit}`;
}

// Two sessions side by side: what they did, the scores, and per joint the range
// reached and the tracking error, with the change from the first to the second.
export function comparison(a, b, sessions) {
  const moved = movedJoints(sessions);
  const pick = (s, f) => (s ? f(s) : "—");
  const rows = [
    [t("patients.progress.col.date"), (s) => dateTime(s.started_at), null],
    [t("patients.progress.col.exercises"), exercisesText, null],
    [t("patients.progress.col.mode"), modeText, null],
    [t("patients.progress.duration"), (s) => durationText(s.duration_s), null],
    [t("patients.progress.col.reps"), (s) => String(s.repetitions_done), null],
    [t("patients.progress.painBeforeVas"), (s) => painWords(s.pain_before), () => change(a.pain_before, b.pain_before, 1, "")],
    [t("patients.progress.painAfterVas"), (s) => painWords(s.pain_after), () => change(a.pain_after, b.pain_after, 1, "")],
    [t("patients.progress.fatigueBorg"), (s) => fatigueWords(s.fatigue), () => change(a.fatigue, b.fatigue, 1, "")],
  ];
  for (const j of moved) {
    const range = (s) => (s.rom_range_deg ? s.rom_range_deg[j] : null);
    const err = (s) => (s.tracking_error_rms_deg ? s.tracking_error_rms_deg[j] : null);
    rows.push(
      [t("patients.progress.rangeReached", { joint: JOINT_WORDS[j] }), (s) => romText(s, j), () => change(range(a), range(b))],
      [t("patients.progress.errorRms", { joint: JOINT_WORDS[j] }), (s) => (err(s) === null ? "—" : num(err(s), 2)), () => change(err(a), err(b), 2)],
    );
  }
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "figures compare-table" },
      h("caption", {}, t("patients.progress.beside", { a: a.session_id, b: b.session_id })),
      h(
        "thead",
        {},
        h(
          "tr",
          {},
          h("th", { scope: "col" }, ""),
          h("th", { scope: "col" }, t("patients.progress.sessionOn", { id: a.session_id, day: day(a.date) })),
          h("th", { scope: "col" }, t("patients.progress.sessionOn", { id: b.session_id, day: day(b.date) })),
          h("th", { scope: "col" }, t("patients.progress.change")),
        ),
      ),
      h(
        "tbody",
        {},
        rows.map(([label, f, diff]) =>
          h(
            "tr",
            {},
            h("th", { scope: "row" }, label),
            h("td", {}, pick(a, f)),
            h("td", {}, pick(b, f)),
            h("td", { class: "num change" }, diff ? diff() : ""),
          ),
        ),
      ),
    ),
  );
}

// The from/to form of a course page: changing it reloads the page with ?from=&to=.
export function rangeForm(base, from, to, submitText = t("patients.progress.show")) {
  const fromInput = h("input", { type: "date", name: "from", value: from || "" });
  const toInput = h("input", { type: "date", name: "to", value: to || "" });
  const form = h(
    "form",
    { class: "toolbar range-form no-print" },
    field(t("patients.progress.from"), fromInput).wrap,
    field(t("patients.progress.to"), toInput).wrap,
    h("button", { type: "submit", class: "secondary" }, submitText),
  );
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    const params = new URLSearchParams();
    if (fromInput.value) params.set("from", fromInput.value);
    if (toInput.value) params.set("to", toInput.value);
    const qs = params.toString();
    location.hash = `${base}${qs ? `?${qs}` : ""}`;
  });
  return form;
}

export function rangeWords(from, to) {
  if (from && to) return t("patients.progress.fromTo", { from: day(from), to: day(to) });
  if (from) return t("patients.progress.fromOnly", { from: day(from) });
  if (to) return t("patients.progress.upTo", { to: day(to) });
  return t("patients.progress.all");
}

export async function render(main, params, query) {
  const id = Number(params.id);
  const page = await coursePage(main, id, query, { title: t("patients.progress"), loading: t("patients.progress.loading") });
  if (page === null) return;
  const { from, to, qs, course, patient } = page;
  const sessions = course.sessions;
  const plots = h("section", { class: "progress-plots", id: "progress-plots", "aria-label": t("patients.progress.trendPlots") });
  const compareBox = h("div", { id: "compare-table" });
  const labelOf = (s) => t("patients.progress.choice", { id: s.session_id, when: dateTime(s.started_at) });
  const choices = sessions.map((s) => [String(s.session_id), labelOf(s)]);
  const first = options(h("select", { name: "first" }), choices, sessions.length ? sessions[0].session_id : "");
  const second = options(
    h("select", { name: "second" }),
    choices,
    sessions.length ? sessions[sessions.length - 1].session_id : "",
  );
  const byId = new Map(sessions.map((s) => [String(s.session_id), s]));
  const showCompare = () => clear(compareBox, comparison(byId.get(first.value), byId.get(second.value), sessions));
  first.addEventListener("change", showCompare);
  second.addEventListener("change", showCompare);
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, t("patients.progress.title", { code: patient.code })),
      h(
        "div",
        { class: "actions" },
        h("a", { class: "button secondary", href: `#/patients/${id}/report${qs ? `?${qs}` : ""}` }, t("patients.form.courseReport")),
        h("a", { class: "button secondary", href: `#/patients/${id}` }, t("patients.assess.back")),
      ),
    ),
    h(
      "p",
      { class: "facts" },
      [
        patient.diagnosis,
        patient.affected_side ? t("patients.progress.affected", { side: sideWord(patient.affected_side) }) : null,
        t("patients.progress.arm", { side: sideWord(patient.arm_side) }),
      ]
        .filter(Boolean)
        .join(" · "),
    ),
    rangeForm(`#/patients/${id}/progress`, from, to),
    h("p", { class: "hint", role: "status", id: "progress-range" }, t("patients.progress.rangeLine", { range: rangeWords(from, to), n: sessions.length, zone: course.time_zone })),
    sessions.length
      ? [
          h("h2", {}, t("patients.progress.trends")),
          plots,
          h("h2", {}, t("patients.form.sessions")),
          sessionsTable(sessions),
          h("h2", { id: "compare-h" }, t("patients.progress.compare")),
          h("div", { class: "toolbar compare-pick" }, field(t("patients.progress.first"), first).wrap, field(t("patients.progress.second"), second).wrap),
          compareBox,
        ]
      : h("p", { class: "empty" }, t("patients.progress.none")),
  );
  if (!sessions.length) return;
  showCompare();
  return trendPlots(plots, sessions);
}
