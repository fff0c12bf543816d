// A finished session's record, shared by the history page and the printable report:
// the telemetry CSV parsed for plots, the metrics table, the timeline of events
// (timeline.js) and the plots themselves, with the events marked on them.

import { get, request } from "./api.js";
import { clear, DEG, failure, h, JOINT_COLOURS, JOINT_SHORT, JOINT_TITLES, JOINTS, num, pageTitle } from "./dom.js";
import { bandOptions, linesOptions, makePlot } from "./plots.js";
import { eventMarks, loadEvents, safetySummary } from "./timeline.js";

const MAX_POINTS = 20000;

// Everything about session `id`: {session, patient, metrics, names, events, telemetry}
// (telemetry null, with `telemetryError`, when the session has none; events null when
// they could not be loaded).
// A page of one record: titled, "Loading…" until it comes, the failure in its place
// if it does not (then null).
export async function recordPage(main, id, title) {
  pageTitle(title);
  clear(main, h("p", { class: "loading" }, "Loading the record…"));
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

// The API's CSV (t, state, q1..7, q_ref1..7, e1..7, phi1..7, tau1..7, s1..7) as
// columns; "nan" → null. Long records are thinned to MAX_POINTS rows for plotting.
export function parseCsv(text) {
  const lines = text.split("\n").filter((l) => l.length);
  if (lines.length < 2) return null;
  const header = lines[0].split(",");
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
      cols[c].push(Number.isFinite(v) ? v : null);
    }
  }
  const col = (name) => cols[header.indexOf(name)] || [];
  return { header, rows: lines.length - 1, step, col };
}

export function describePlan(session, names) {
  return session.exercises
    .map((x) => `${names.get(x.exercise_id) || x.exercise_id} × ${x.repetitions} at speed ${x.speed}`)
    .join(", then ");
}

export function metricsTable(metrics) {
  const m = metrics && metrics.control;
  if (!m) return h("p", { class: "empty" }, "No control metrics: the session never ran.");
  const deg = (arr, i, d = 3) => (arr ? num(arr[i] * DEG, d) : "—");
  const raw = (arr, i, d = 3) => (arr ? num(arr[i], d) : "—");
  const rom = (i) =>
    m.rom_min_deg && m.rom_max_deg ? `${num(m.rom_min_deg[i], 1)} … ${num(m.rom_max_deg[i], 1)}` : "—";
  const head = [
    "Joint",
    "IAE (°·s)",
    "Max |e| (°)",
    "Outside band (s)",
    "τ rms (N·m)",
    "τ max (N·m)",
    "Chattering (N·m/s)",
    "Range reached (°)",
  ];
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "figures metrics" },
      h("caption", {}, `Control metrics over ${num(m.duration, 1)} s (${m.samples} samples)`),
      h("thead", {}, h("tr", {}, head.map((t, i) => h("th", { scope: "col", class: i ? "num" : "" }, t)))),
      h(
        "tbody",
        {},
        JOINTS.map((name, i) =>
          h(
            "tr",
            {},
            h("th", { scope: "row" }, name),
            h("td", { class: "num" }, deg(m.iae, i, 4)),
            h("td", { class: "num" }, deg(m.max_abs_error, i, 4)),
            h("td", { class: "num" }, raw(m.time_outside_band, i, 2)),
            h("td", { class: "num" }, raw(m.tau_rms, i, 2)),
            h("td", { class: "num" }, raw(m.tau_max, i, 2)),
            h("td", { class: "num" }, raw(m.chattering, i, 1)),
            h("td", { class: "num" }, rom(i)),
          ),
        ),
      ),
    ),
  );
}

export function summary(record) {
  const { session, metrics, events } = record;
  const items = [
    ["State", session.state],
    ["Mode", session.mode],
    ["Controller", session.controller],
    ["Clock", session.clock],
    ["Plant", session.plant.kind === "hardware" ? `robot ${session.plant.host}:${session.plant.port}` : "simulated arm"],
    ["Duration", metrics && metrics.duration_s != null ? `${num(metrics.duration_s, 1)} s` : "—"],
    ["Repetitions done", metrics ? String(metrics.repetitions_done) : "—"],
    // the latest fault of the whole session: a re-arm since does not erase it
    ["Last fault", session.last_fault || session.fault || "none"],
    ["Safety stops during the session", safetySummary(events)],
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
  const t = telemetry.col("t");
  const charts = [];
  const grid = h("div", { class: "error-plots record-plots" });
  const torque = h("div", { class: "plot-box plot-torque" });
  box.append(
    h("h3", {}, "Tracking error e = q − q_ref (degrees), inside ±φ(t)"),
    grid,
    h("h3", {}, "Torques (N·m)"),
    torque,
  );
  const fixed = width ? { style: { width: `${width}px` } } : {};
  for (let j = 0; j < 7; j++) {
    const b = h("div", { class: "plot-box plot-err", ...fixed });
    grid.append(b);
    const e = telemetry.col(`e${j + 1}`).map((v) => (v === null ? null : v * DEG));
    const p = telemetry.col(`phi${j + 1}`).map((v) => (v === null ? null : v * DEG));
    charts.push(
      makePlot(b, bandOptions({ title: JOINT_TITLES[j], colour: JOINT_COLOURS[j], height, marks }), [
        t,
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
      [t, ...JOINT_SHORT.map((_, j) => telemetry.col(`tau${j + 1}`))],
    ),
  );
  return () => charts.forEach((c) => c.destroy());
}
