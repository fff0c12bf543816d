// A finished session's record, shared by the history page and the printable report:
// the telemetry CSV parsed for plots, the metrics table, the timeline of events
// (timeline.js) and the plots themselves, with the events marked on them.

import { get, request } from "./api.js";
import { clear, DEG, failure, h, JOINT_COLOURS, JOINT_SHORT, num, pageTitle } from "./dom.js";
import { bandOptions, linesOptions, makePlot } from "./plots.js";
import { stateWord } from "./clinical.js";
import { participationWords } from "./therapy.js";
import { eventMarks, loadEvents, safetySummary } from "./timeline.js";
import { controllerDetail, controllerWords, details, jointTitle, JOINT_WORDS, METRIC_KEYS, modeWords, planItem, WORDS } from "./words.js";
import { has, t } from "./i18n.js";

const MAX_POINTS = 20000;

// Everything about session `id`: {session, patient, metrics, names, events, telemetry}
// (telemetry null, with `telemetryError`, when the session has none; events null when
// they could not be loaded).
// A page of one record: titled, "Loading…" until it comes, the failure in its place
// if it does not (then null).
export async function recordPage(main, id, title) {
  pageTitle(title);
  clear(main, h("p", { class: "loading" }, t("history.loadingRecord")));
  try {
    return await loadRecord(id);
  } catch (e) {
    failure(main, e);
    return null;
  }
}

export async function loadRecord(id) {
  const session = await get(`/sessions/${id}`);
  const [patient, metrics, exercises, events] = await Promise.all([
    get(`/patients/${session.patient_id}`).catch(() => null),
    get(`/sessions/${id}/metrics`).catch(() => null),
    get("/exercises?limit=500").catch(() => ({ items: [] })),
    loadEvents(id).catch(() => null),
  ]);
  let telemetry = null;
  let telemetryError = null;
  try {
    const response = await request("GET", `/sessions/${id}/telemetry?format=csv`, { raw: true });
    telemetry = parseCsv(await response.text());
  } catch (e) {
    telemetryError = e.message;
  }
  const names = new Map(exercises.items.map((x) => [x.id, x.name]));
  return { session, patient, metrics, names, events, telemetry, telemetryError };
}

// The API's CSV (t_s, state, q_J1_rad.., q_ref_J1_rad.., e_J1_rad.., phi_J1_rad..,
// tau_J1_Nm.., s_J1_au..) as columns, named as the live stream names them (t, q1, q_ref1,
// e1, phi1, tau1, s1) and in SI units (a _deg column is turned back into rad); "nan" →
// null. Long records are thinned to MAX_POINTS rows for plotting.
export function parseCsv(text) {
  const lines = text.split("\n").filter((l) => l.length);
  if (lines.length < 2) return null;
  const named = lines[0].split(",").map(columnName);
  const header = named.map((c) => c.name);
  const step = Math.max(1, Math.ceil((lines.length - 1) / MAX_POINTS));
  const cols = header.map(() => []);
  const stateCol = header.indexOf("state");
  for (let i = 1; i < lines.length; i += step) {
    const parts = lines[i].split(",");
    for (let c = 0; c < header.length; c++) {
      if (c === stateCol) {
        cols[c].push(parts[c]);
        continue;
      }
      const v = Number(parts[c]);
      cols[c].push(Number.isFinite(v) ? v * named[c].scale : null);
    }
  }
  const col = (name) => cols[header.indexOf(name)] || [];
  return { header, rows: lines.length - 1, step, col };
}

// "q_ref_J4_deg" → {name: "q_ref4", scale: π/180}; "t_s" → {name: "t", scale: 1}.
function columnName(raw) {
  const m = /^([a-z_]+?)_J(\d+)_([A-Za-z]+)$/.exec(raw);
  if (m) return { name: `${m[1]}${m[2]}`, scale: m[3] === "deg" ? 1 / DEG : 1 };
  if (raw === "t_s") return { name: "t", scale: 1 };
  return { name: raw, scale: 1 };
}

export function describePlan(session, names) {
  return session.exercises
    .map((x) => planItem(names.get(x.exercise_id) || x.exercise_id, x.repetitions, x.speed, x.rest_s))
    .join(t("history.then"));
}

// The metrics per joint, headed in plain words; the engineering names in a fold below.
export function metricsTable(metrics) {
  const m = metrics && metrics.control;
  if (!m) return h("p", { class: "empty" }, t("history.noMetrics"));
  const shown = (key, kind, digits, i) => {
    const arr = m[key];
    if (!arr) return "—";
    return num(kind === "deg" ? arr[i] * DEG : arr[i], digits);
  };
  const rom = (i) =>
    m.rom_min_deg && m.rom_max_deg ? `${num(m.rom_min_deg[i], 1)} … ${num(m.rom_max_deg[i], 1)}` : "—";
  const head = [t("patients.form.joint"), ...METRIC_KEYS.map(([key]) => t(`metric.${key}`)), t("history.rangeReached")];
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "figures metrics" },
      h("caption", {}, t("history.metricsCaption", { s: num(m.duration, 1) })),
      h("thead", {}, h("tr", {}, head.map((text, i) => h("th", { scope: "col", class: i ? "num" : "" }, text)))),
      h(
        "tbody",
        {},
        JOINT_WORDS.map((_, i) =>
          h(
            "tr",
            {},
            h("th", { scope: "row" }, jointTitle(i)),
            METRIC_KEYS.map(([key, kind, digits]) => h("td", { class: "num" }, shown(key, kind, digits, i))),
            h("td", { class: "num" }, rom(i)),
          ),
        ),
      ),
    ),
    details(
      METRIC_KEYS.map(([key]) =>
        t("history.metricDetail", { name: t(`metric.${key}`).replace(/ \(.*\)$/, ""), detail: t(`metric.${key}.detail`) }),
      ),
      t("history.samplesCount", { n: m.samples }),
    ),
  );
}

export function summary(record) {
  const { session, metrics, events } = record;
  const items = [
    [t("history.col.state"), stateWord(session.state)],
    [t("patients.progress.col.mode"), modeWords(session.mode)],
    [t("history.col.controller"), [controllerWords(session.controller), details(controllerDetail(session.controller))]],
    [t("patients.assess.clock"), has(`history.clock.${session.clock}`) ? t(`history.clock.${session.clock}`) : session.clock],
    [
      t("history.plant"),
      session.plant.kind === "hardware"
        ? t("history.plantRobot", { host: session.plant.host, port: String(session.plant.port) })
        : t("history.plantSim"),
    ],
    [t("patients.progress.duration"), metrics && metrics.duration_s != null ? `${num(metrics.duration_s, 1)} s` : "—"],
    // counted from the measured arm; the patient's share of the work (therapy.js)
    [
      t("patients.progress.col.reps"),
      metrics ? t("patients.progress.repsOf", { done: metrics.repetitions_done, planned: metrics.repetitions_planned ?? "—" }) : "—",
    ],
    [t("patients.progress.col.participation"), metrics ? participationWords(metrics.participation) : "—"],
    ...(metrics && metrics.end_reason ? [[t("history.date.ended"), metrics.end_reason]] : []),
    // the latest fault of the whole session: a re-arm since does not erase it
    [t("history.lastFault"), session.last_fault || session.fault || t("common.none")],
    [t("history.safetyStops"), safetySummary(events)],
  ];
  return h(
    "dl",
    { class: "summary" },
    items.map(([k, v]) => h("div", {}, h("dt", {}, k), h("dd", {}, v))),
  );
}

// Plots of the record into `box`: e per joint with ±φ, and the torques, with a line
// at each of `events` (red: safety stops). Returns a function that destroys them.
export function recordPlots(box, telemetry, { width = null, height = 150, events = null } = {}) {
  if (!telemetry) return () => {};
  const marked = eventMarks(events);
  const marks = () => marked;
  const time = telemetry.col("t");
  const charts = [];
  const grid = h("div", { class: "error-plots record-plots" });
  const torque = h("div", { class: "plot-box plot-torque" });
  box.append(
    h("h3", {}, t("history.errorHeading", { name: WORDS.trackingError })),
    details(WORDS.trackingErrorDetail),
    grid,
    h("h3", {}, WORDS.torques),
    details(WORDS.torquesDetail),
    torque,
  );
  const fixed = width ? { style: { width: `${width}px` } } : {};
  for (let j = 0; j < 7; j++) {
    const b = h("div", { class: "plot-box plot-err", ...fixed });
    grid.append(b);
    const e = telemetry.col(`e${j + 1}`).map((v) => (v === null ? null : v * DEG));
    const p = telemetry.col(`phi${j + 1}`).map((v) => (v === null ? null : v * DEG));
    charts.push(
      makePlot(b, bandOptions({ title: jointTitle(j), colour: JOINT_COLOURS[j], height, marks }), [
        time,
        e,
        p,
        p.map((v) => (v === null ? null : -v)),
      ]),
    );
  }
  charts.push(
    makePlot(
      torque,
      linesOptions({ title: "", labels: JOINT_SHORT, colours: JOINT_COLOURS, height: 220, marks }),
      [time, ...JOINT_SHORT.map((_, j) => telemetry.col(`tau${j + 1}`))],
    ),
  );
  return () => charts.forEach((c) => c.destroy());
}
