// #/exercises/new: the exercise editor. Waypoints per joint (time in seconds, each joint
// by name, in degrees) in a table; the plot shows the chosen joint's path as the server
// will play it (the same C² cubic spline through the waypoints: at rest at both ends,
// or natural), the waypoints, the device's limits and, when a patient is chosen, their
// range of motion; it is redrawn at every edit. "Save as a custom exercise" posts the
// waypoints (POST /exercises, degrees); the server's problems are shown in words in the
// cell they are about (a waypoint past a limit), or above the table (the path between
// waypoints too fast, say). A CSV file can be uploaded instead (POST /exercises/upload).
// ?from={id}: start from a custom exercise's waypoints.

import { get, getAll, post } from "../api.js";
import { capitalise, clear, DEG, failure, field, h, JOINT_COLOURS, num, options, pageTitle } from "../dom.js";
import { t } from "../i18n.js";
import { linesOptions, makePlot } from "../plots.js";
import { jointTitle, JOINT_WORDS } from "../words.js";

const N = 7;
const SAMPLES = 400; // points of the drawn path
const START = [
  [0, [0, 20, 0, 30, 0, 0, 0]],
  [3, [0, 20, 0, 90, 0, 0, 0]],
  [6, [0, 20, 0, 30, 0, 0, 0]],
];

// The C² cubic spline through (t, y) (control.trajectories.CubicSpline): knot
// accelerations from the tridiagonal system; "clamped": at rest at both ends;
// "natural": no acceleration at the ends. Returns x → y.
export function cubicSpline(t, y, bc = "clamped") {
  const k = t.length - 1;
  const hs = [];
  for (let i = 0; i < k; i++) hs.push(t[i + 1] - t[i]);
  const slope = hs.map((hi, i) => (y[i + 1] - y[i]) / hi);
  const a = new Array(k + 1).fill(0);
  const b = new Array(k + 1).fill(1);
  const c = new Array(k + 1).fill(0);
  const r = new Array(k + 1).fill(0);
  for (let i = 1; i < k; i++) {
    a[i] = hs[i - 1] / 6;
    b[i] = (hs[i - 1] + hs[i]) / 3;
    c[i] = hs[i] / 6;
    r[i] = slope[i] - slope[i - 1];
  }
  if (bc === "clamped") {
    b[0] = hs[0] / 3;
    c[0] = hs[0] / 6;
    r[0] = slope[0];
    a[k] = hs[k - 1] / 6;
    b[k] = hs[k - 1] / 3;
    r[k] = -slope[k - 1];
  }
  const cp = new Array(k + 1).fill(0);
  const dp = new Array(k + 1).fill(0);
  cp[0] = c[0] / b[0];
  dp[0] = r[0] / b[0];
  for (let i = 1; i <= k; i++) {
    const den = b[i] - a[i] * cp[i - 1];
    cp[i] = c[i] / den;
    dp[i] = (r[i] - a[i] * dp[i - 1]) / den;
  }
  const m = new Array(k + 1).fill(0);
  m[k] = dp[k];
  for (let i = k - 1; i >= 0; i--) m[i] = dp[i] - cp[i] * m[i + 1];
  return (x) => {
    let i = 0;
    while (i < k - 1 && x >= t[i + 1]) i++;
    const hi = hs[i];
    const A = (t[i + 1] - x) / hi;
    const B = 1 - A;
    return A * y[i] + B * y[i + 1] + (((A ** 3 - A) * m[i] + (B ** 3 - B) * m[i + 1]) * hi * hi) / 6;
  };
}

const parse = (text) => {
  const s = String(text).trim().replace(",", ".");
  return s === "" || !/^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/.test(s) ? Number.NaN : Number(s);
};

export async function render(main, _params, query) {
  pageTitle(t("exercises.editor.title"));
  clear(main, h("p", { class: "loading" }, t("exercises.editor.loading")));
  let limits;
  let patients;
  let start = START.map(([t, q]) => [t, [...q]]);
  let startBc = "clamped";
  let startName = "";
  try {
    [limits, patients] = await Promise.all([get("/exercises/limits"), getAll("/patients")]);
    const from = query.get("from");
    if (from) {
      const x = await get(`/exercises/${encodeURIComponent(from)}`);
      if (x.waypoints) {
        const k = x.units === "rad" ? DEG : 1;
        start = x.waypoints.map((w) => [w.t, w.q.map((v) => v * k)]);
        startBc = x.bc;
        startName = t("exercises.editor.edited", { name: x.name });
      }
    }
  } catch (e) {
    failure(main, e);
    return;
  }

  const name = h("input", { name: "name", type: "text", maxlength: "128", value: startName });
  const description = h("input", { name: "description", type: "text", maxlength: "4000" });
  const bc = h("select", { name: "bc" });
  options(
    bc,
    [
      ["clamped", t("exercises.editor.bc.clamped")],
      ["natural", t("exercises.editor.bc.natural")],
    ],
    startBc,
  );
  const patient = h("select", { name: "patient", id: "editor-patient" });
  options(patient, [["", t("exercises.editor.noPatient")], ...patients.map((p) => [String(p.id), p.code])]);
  const shown = h("select", { name: "joint", id: "editor-joint" });
  options(
    shown,
    JOINT_WORDS.map((w, j) => [String(j), jointTitle(j)]),
    "3",
  );
  const alert = h("p", { class: "alert", role: "alert", id: "editor-alert", hidden: true });
  const saved = h("p", { role: "status", id: "editor-saved" });
  const plotBox = h("div", { class: "plot-box plot-lg", id: "editor-plot" });
  const tbody = h("tbody", {});
  const table = h(
    "table",
    { class: "list waypoints", id: "editor-waypoints" },
    h("caption", {}, t("exercises.editor.caption")),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        h("th", { scope: "col" }, t("exercises.editor.time")),
        JOINT_WORDS.map((w, j) => h("th", { scope: "col", title: limits.joints[j].name }, t("exercises.editor.jointDeg", { joint: w }))),
        h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, t("exercises.editor.remove"))),
      ),
    ),
    tbody,
  );
  const addBtn = h("button", { type: "button", class: "secondary", id: "editor-add" }, t("exercises.editor.add"));
  const saveBtn = h("button", { type: "submit", id: "editor-save" }, t("exercises.saveCustom"));
  const form = h(
    "form",
    { class: "editor", novalidate: true },
    h(
      "div",
      { class: "grid" },
      field(t("exercises.editor.name"), name, { field: "name" }).wrap,
      field(t("exercises.editor.description"), description, { field: "description" }).wrap,
      field(t("exercises.editor.ends"), bc, { field: "bc", hint: t("exercises.editor.endsHint") }).wrap,
      field(t("exercises.editor.rom"), patient, { hint: t("exercises.editor.romHint") }).wrap,
      field(t("exercises.editor.joint"), shown).wrap,
    ),
    plotBox,
    h("p", { class: "hint" }, t("exercises.editor.legend")),
    alert,
    h("div", { class: "table-wrap" }, table),
    h("div", { class: "actions" }, addBtn, saveBtn),
    saved,
  );

  // CSV upload (the API's format: header t,q1..q7, then one waypoint a line)
  const file = h("input", { type: "file", name: "file", accept: ".csv,text/csv", id: "csv-file" });
  const units = h("select", { name: "units", id: "csv-units" });
  options(units, [
    ["deg", t("exercises.editor.degrees")],
    ["rad", t("exercises.editor.radians")],
  ]);
  const csvAlert = h("p", { class: "alert", role: "alert", id: "csv-alert", hidden: true });
  const csvBtn = h("button", { type: "submit", id: "csv-upload" }, t("exercises.editor.csvUpload"));
  const csvForm = h(
    "form",
    { class: "editor-csv", novalidate: true },
    h("h2", {}, t("exercises.editor.csvTitle")),
    h("p", { class: "hint" }, t("exercises.editor.csvHint")),
    h("div", { class: "grid" }, field(t("exercises.editor.file"), file).wrap, field(t("exercises.editor.units"), units).wrap),
    h("div", { class: "actions" }, csvBtn),
    csvAlert,
  );

  clear(
    main,
    h("div", { class: "page-head" }, h("h1", {}, t("exercises.editor.title")), h("a", { class: "button secondary", href: "#/exercises" }, t("exercises.back"))),
    form,
    csvForm,
  );

  // -- the table ---------------------------------------------------------------------
  function addRow(time, q) {
    const cells = [time, ...q].map((v, c) => {
      const input = h("input", {
        type: "text",
        inputmode: "decimal",
        value: String(v),
        "aria-label": c === 0 ? t("exercises.editor.time") : t("exercises.editor.jointDeg", { joint: JOINT_WORDS[c - 1] }),
        dataset: { col: String(c) },
      });
      input.addEventListener("input", redraw);
      if (c > 0) input.addEventListener("focus", () => {
        if (shown.value !== String(c - 1)) {
          shown.value = String(c - 1);
          redraw();
        }
      });
      return h("td", {}, input, h("span", { class: "field-error" }));
    });
    const remove = h("button", { type: "button", class: "secondary small", "aria-label": t("exercises.editor.removeRow") }, "×");
    const tr = h("tr", {}, cells, h("td", {}, remove));
    remove.addEventListener("click", () => {
      if (tbody.rows.length > 2) {
        tr.remove();
        redraw();
      }
    });
    tbody.append(tr);
  }
  for (const [time, q] of start) addRow(time, q);
  addBtn.addEventListener("click", () => {
    const last = readRows().at(-1);
    addRow(Number.isFinite(last.t) ? last.t + 2 : 0, last.q.map((v) => (Number.isFinite(v) ? v : 0)));
    redraw();
  });

  function readRows() {
    return [...tbody.rows].map((tr) => {
      const v = [...tr.querySelectorAll("input")].map((i) => parse(i.value));
      return { t: v[0], q: v.slice(1) };
    });
  }

  // -- the plot ----------------------------------------------------------------------
  let rom = null; // the chosen patient's range, degrees: {lower, upper}
  const opts = linesOptions({
    title: "",
    labels: ["path", "waypoints", "deviceLower", "deviceUpper", "patientLower", "patientUpper"].map((k) => t(`exercises.editor.series.${k}`)),
    colours: ["#1f5fbf", "#1f5fbf", "#b91c1c", "#b91c1c", "#15803d", "#15803d"],
    unit: "°",
    height: 260,
  });
  opts.series[2] = { ...opts.series[2], paths: () => null, points: { show: true, size: 8 } };
  for (const s of [3, 4, 5, 6]) opts.series[s] = { ...opts.series[s], dash: [6, 4], width: 1.5 };
  let chart = null;

  function plotData() {
    const j = Number(shown.value);
    const rows = readRows();
    const ts = rows.map((r) => r.t);
    const ys = rows.map((r) => r.q[j]);
    const ok = ts.length >= 2 && ts.every(Number.isFinite) && ys.every(Number.isFinite) && ts.every((t, i) => i === 0 || t > ts[i - 1]);
    const lim = limits.joints[j];
    const xs = [];
    const path = [];
    const dots = [];
    if (ok) {
      const f = cubicSpline(ts, ys, bc.value);
      const T0 = ts[0];
      const T1 = ts.at(-1);
      const grid = [];
      for (let i = 0; i <= SAMPLES; i++) grid.push(T0 + ((T1 - T0) * i) / SAMPLES);
      const all = [...new Set([...grid, ...ts])].sort((p, q) => p - q);
      for (const x of all) {
        xs.push(x);
        path.push(f(x));
        const k = ts.indexOf(x);
        dots.push(k >= 0 ? ys[k] : null);
      }
    } else {
      rows.forEach((r, i) => {
        if (Number.isFinite(r.t) && Number.isFinite(r.q[j])) {
          xs.push(Number.isFinite(xs.at(-1)) && r.t <= xs.at(-1) ? xs.at(-1) + 1e-6 * (i + 1) : r.t);
          path.push(null);
          dots.push(r.q[j]);
        }
      });
    }
    const flat = (v) => xs.map(() => v);
    const data = [
      xs,
      path,
      dots,
      flat(lim.lower_deg),
      flat(lim.upper_deg),
      flat(rom ? rom.lower[j] : null),
      flat(rom ? rom.upper[j] : null),
    ];
    const peak = Math.max(...path.filter((v) => v !== null), ...dots.filter((v) => v !== null));
    return { data, ok, peak, j };
  }

  function redraw() {
    const { data, ok, peak, j } = plotData();
    if (!chart) chart = makePlot(plotBox, opts, data);
    else chart.plot.setData(data);
    chart.plot.setScale("x", { min: data[0][0] ?? 0, max: data[0].at(-1) ?? 1 });
    plotBox.dataset.joint = String(j);
    plotBox.dataset.peak = Number.isFinite(peak) ? peak.toFixed(1) : ""; // a test hook: "90.0" in every language
    plotBox.dataset.drawn = ok ? "path" : "waypoints";
    plotBox.dataset.patient = rom ? `${rom.lower[j].toFixed(0)} to ${rom.upper[j].toFixed(0)}` : "";
    plotBox.setAttribute("aria-label", t("exercises.editor.plotLabel", { joint: jointTitle(j) }));
    window.exorehab.plotUpdates += 1;
  }
  shown.addEventListener("change", redraw);
  bc.addEventListener("change", redraw);
  patient.addEventListener("change", async () => {
    rom = null;
    if (patient.value) {
      try {
        const l = await get(`/exercises/limits?patient_id=${encodeURIComponent(patient.value)}`);
        rom = { lower: l.joints.map((x) => x.patient_lower_deg), upper: l.joints.map((x) => x.patient_upper_deg) };
      } catch (e) {
        showAlert(e.message);
      }
    }
    redraw();
  });
  redraw();

  // -- saving --------------------------------------------------------------------------
  function showAlert(text) {
    alert.textContent = text;
    alert.hidden = !text;
  }

  function clearProblems() {
    for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
    for (const el of form.querySelectorAll(".field-error")) el.textContent = "";
    showAlert("");
  }

  // Each problem where it belongs: a waypoint's in its cell (ctx.joint) or its time
  // cell; a form field's next to it; the path's (between waypoints) above the table.
  function placeProblems(err) {
    const rest = [];
    let first = null;
    for (const d of Array.isArray(err.detail) ? err.detail : []) {
      const loc = (d.loc || []).filter((p) => p !== "body");
      const msg = capitalise(d.msg || "");
      if (loc[0] === "waypoints" && Number.isInteger(loc[1]) && tbody.rows[loc[1]]) {
        // the cell says which waypoint: "waypoints[1] (t = 3 s): " is left out there
        const said = capitalise(String(d.msg || "").replace(/^waypoints\[\d+\]( \(t = [^)]*\))?: /, ""));
        const col = d.ctx && Number.isInteger(d.ctx.joint) ? d.ctx.joint : 0;
        const cell = tbody.rows[loc[1]].cells[col];
        cell.querySelector(".field-error").textContent = said;
        const input = cell.querySelector("input");
        input.setAttribute("aria-invalid", "true");
        first ||= input;
      } else if (loc.length === 1 && form.querySelector(`[data-field="${loc[0]}"]`)) {
        const control = form.querySelector(`[data-field="${loc[0]}"]`);
        document.getElementById(`${control.id}-err`).textContent = msg;
        control.setAttribute("aria-invalid", "true");
        first ||= control;
      } else {
        rest.push(msg);
      }
    }
    const marked = form.querySelectorAll("[aria-invalid]").length;
    const head = marked ? t("exercises.editor.correct", { n: marked }) : t("exercises.editor.notSaved");
    showAlert([head, ...rest, rest.length || marked ? "" : err.message].filter(Boolean).join(" "));
    if (first) first.focus();
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearProblems();
    saved.textContent = "";
    const rows = readRows();
    const bad = [];
    rows.forEach((r, i) => {
      [r.t, ...r.q].forEach((v, c) => {
        if (!Number.isFinite(v)) bad.push([i, c]);
      });
    });
    if (bad.length) {
      for (const [i, c] of bad) {
        const cell = tbody.rows[i].cells[c];
        cell.querySelector(".field-error").textContent = t("exercises.editor.aNumber");
        cell.querySelector("input").setAttribute("aria-invalid", "true");
      }
      showAlert(t("exercises.editor.notNumbers", { n: bad.length }));
      return;
    }
    saveBtn.disabled = true;
    try {
      const x = await post("/exercises", {
        name: name.value,
        description: description.value,
        units: "deg",
        bc: bc.value,
        waypoints: rows.map((r) => ({ t: r.t, q: r.q })),
      });
      clear(
        saved,
        `${t("exercises.editor.saved", { name: x.name, s: num(x.duration_s, 1) })} `,
        h("a", { href: `#/exercises/${x.id}`, id: "editor-open" }, t("exercises.openIt")),
      );
    } catch (e) {
      placeProblems(e);
    } finally {
      saveBtn.disabled = false;
    }
  });

  csvForm.addEventListener("submit", async (event) => {
    event.preventDefault();
    csvAlert.hidden = true;
    if (!file.files.length) {
      csvAlert.textContent = t("exercises.editor.csvChoose");
      csvAlert.hidden = false;
      return;
    }
    const body = new FormData();
    body.append("file", file.files[0]);
    body.append("name", name.value.trim() || file.files[0].name.replace(/\.csv$/i, ""));
    body.append("units", units.value);
    body.append("bc", bc.value);
    body.append("description", description.value);
    csvBtn.disabled = true;
    try {
      const x = await post("/exercises/upload", body);
      location.hash = `#/exercises/${x.id}`;
    } catch (e) {
      const lines = (Array.isArray(e.detail) ? e.detail : []).map((d) => capitalise(d.msg || ""));
      csvAlert.textContent = lines.length ? t("exercises.editor.csvNotUploaded", { problems: lines.join(" ") }) : e.message;
      csvAlert.hidden = false;
    } finally {
      csvBtn.disabled = false;
    }
  });

  return () => chart && chart.destroy();
}
