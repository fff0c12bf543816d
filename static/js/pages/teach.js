// #/teach (?patient={id}): teach and replay. The therapist starts a recording (every
// joint of the robot transparent: the arm goes where their hands take it), guides the
// patient's arm, stops; the recording is plotted per joint, they choose where the
// exercise starts and ends (the plot marks both) and how much to smooth it, and save
// it as a custom exercise, fitted into the patient's range and the speed limits. On
// the simulated arm a simulated therapist's hand plays a demonstration instead.
// STOP is estop.js's, placed for the recording's run as on the live page.
//
// The API: POST /patients/{id}/teach, GET /sessions/{id}, POST /sessions/{id}/stop,
// GET and POST /sessions/{id}/recording (app/server/routers/teach.py).

import { get, getAll, post } from "../api.js";
import { clear, clearErrors, DEG, failure, field, h, JOINT_COLOURS, num, options, pageTitle, showErrors, STATE_WORDS } from "../dom.js";
import { noteSession, noteState, placeEstop } from "../estop.js";
import { linesOptions, makePlot } from "../plots.js";
import { JOINT_WORDS } from "../words.js";

const POLL_MS = 500;
const ENDED = new Set(["completed", "stopped", "faulted", "aborted"]);

export async function render(main, _params, query) {
  pageTitle("Record a movement");
  clear(main, h("p", { class: "loading" }, "Loading…"));
  let patients;
  let library;
  try {
    [patients, library] = await Promise.all([getAll("/patients"), getAll("/exercises", { limit: 500 })]);
  } catch (e) {
    failure(main, e);
    return;
  }
  let timer = null;
  let chart = null;
  let sid = null;

  const patient = h("select", { name: "patient", id: "teach-patient" });
  options(
    patient,
    patients.map((p) => [String(p.id), p.code]),
    query.get("patient") || "",
  );
  const clock = h("select", { name: "clock", id: "teach-clock" });
  options(clock, [
    ["realtime", "Real time (with the patient)"],
    ["fast", "Fast (simulation only)"],
  ]);
  const demo = h("select", { name: "demonstration", id: "teach-demo" });
  options(
    demo,
    [["", "None: I guide the arm"], ...library.map((x) => [x.id, x.name])],
    "elbow-flexion",
  );
  const duration = h("input", { name: "duration_s", type: "text", inputmode: "decimal", id: "teach-duration" });
  const startBtn = h("button", { type: "submit", id: "teach-start" }, "Start recording");
  const stopBtn = h("button", { type: "button", class: "secondary", id: "teach-stop", hidden: true }, "Stop recording");
  const startAlert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { id: "teach-status", role: "status" });
  const bar = h("progress", { id: "teach-progress", max: 1, value: 0 });
  const startForm = h(
    "form",
    { novalidate: true },
    h(
      "div",
      { class: "grid" },
      field("Patient", patient, { field: "patient" }).wrap,
      field("Clock", clock).wrap,
      field("Simulated therapist demonstrates", demo, { hint: "Simulated arm only: a simulated hand guides the arm along this exercise." }).wrap,
      field("Longest recording (s)", duration, { field: "duration_s", hint: "Empty: 60 s, or as long as the demonstration." }).wrap,
    ),
    h("div", { class: "actions" }, startBtn, stopBtn),
    startAlert,
    status,
    bar,
  );
  const trim = h("section", { id: "teach-trim", hidden: true, "aria-labelledby": "trim-h" });

  clear(
    main,
    h("div", { class: "page-head" }, h("h1", {}, "Record a movement (teach and replay)"), h("a", { class: "button secondary", href: "#/exercises" }, "Back to the library")),
    h(
      "p",
      { class: "lede" },
      "The robot becomes transparent on every joint: guide the patient's arm through the movement, then stop. ",
      "Choose where the exercise starts and ends, smooth it, and save it: it is fitted into the patient's range and the speed limits.",
    ),
    startForm,
    trim,
  );

  function startError(e) {
    startAlert.textContent = e && e.message ? e.message : String(e);
    startAlert.hidden = false;
  }

  async function poll() {
    try {
      const s = await get(`/sessions/${sid}`);
      noteSession(s);
      noteState(sid, s.state);
      status.textContent = STATE_WORDS[s.state] || s.state;
      if (s.state === "running") status.textContent = "Recording: guide the arm through the movement.";
      if (s.fault) status.textContent += `: ${s.fault}`;
      bar.value = s.progress || 0;
      if (ENDED.has(s.state)) {
        stopBtn.hidden = true;
        await showRecording();
        return;
      }
    } catch (e) {
      startError(e);
    }
    timer = setTimeout(poll, POLL_MS);
  }

  startForm.addEventListener("submit", async (event) => {
    event.preventDefault();
    startAlert.hidden = true;
    if (!patient.value) {
      startError(new Error("Choose a patient first (or add one on the Patients page)."));
      return;
    }
    const body = { clock: clock.value };
    if (demo.value) body.demonstration = demo.value;
    const d = duration.value.trim().replace(",", ".");
    if (d) body.duration_s = Number(d);
    startBtn.disabled = true;
    trim.hidden = true;
    try {
      const run = await post(`/patients/${patient.value}/teach`, body);
      sid = run.session_id;
      noteSession({ id: sid, estop_url: run.estop_url });
      placeEstop(sid); // STOP for this run, as on the live page
      stopBtn.hidden = false;
      clearTimeout(timer);
      poll();
    } catch (e) {
      startError(e);
    } finally {
      startBtn.disabled = false;
    }
  });

  stopBtn.addEventListener("click", async () => {
    try {
      await post(`/sessions/${sid}/stop`);
    } catch (e) {
      startError(e);
    }
  });

  async function showRecording() {
    let rec;
    for (let tries = 0; ; tries++) {
      try {
        rec = await get(`/sessions/${sid}/recording`);
        break;
      } catch (e) {
        if (tries >= 20) {
          failure(trim, e);
          trim.hidden = false;
          return;
        }
        await new Promise((r) => setTimeout(r, POLL_MS));
      }
    }
    const who = patients.find((p) => String(p.id) === patient.value);
    const win = rec.demonstration || { start_s: rec.start_s, end_s: rec.end_s };
    const startS = h("input", { name: "start_s", type: "text", inputmode: "decimal", value: num(win.start_s, 2), id: "trim-start" });
    const endS = h("input", { name: "end_s", type: "text", inputmode: "decimal", value: num(win.end_s, 2), id: "trim-end" });
    const smoothing = h("input", { name: "smoothing", type: "text", inputmode: "decimal", value: "0.5", id: "trim-smoothing" });
    const name = h("input", { name: "name", type: "text", maxlength: "128", value: `Recorded movement (${who ? who.code : "patient"})`, id: "trim-name" });
    const alert = h("p", { class: "alert", role: "alert", hidden: true, id: "trim-alert" });
    const saved = h("div", { id: "teach-saved", role: "status" });
    const saveBtn = h("button", { type: "submit", id: "teach-save" }, "Save as a custom exercise");
    const plotBox = h("div", { class: "plot-box plot-lg", id: "teach-plot" });
    const form = h(
      "form",
      { novalidate: true },
      h("p", {}, `Recorded from ${num(rec.start_s, 2)} s to ${num(rec.end_s, 2)} s.${rec.demonstration ? " The start and end below are the simulated demonstration's." : ""}`),
      plotBox,
      h("p", { class: "hint" }, "The dashed lines are where the exercise starts and ends."),
      h(
        "div",
        { class: "grid" },
        field("Starts at (s)", startS, { field: "start_s" }).wrap,
        field("Ends at (s)", endS, { field: "end_s" }).wrap,
        field("Smoothing (°)", smoothing, { field: "smoothing", hint: "How far the saved path may stray from the recording (typical, 0 to 10°)." }).wrap,
        field("Name", name, { field: "name" }).wrap,
      ),
      h("div", { class: "actions" }, saveBtn),
      alert,
      saved,
    );
    clear(trim, h("h2", { id: "trim-h" }, "Trim, smooth and save"), form);
    trim.hidden = false;
    const marks = () => [
      { t: Number(startS.value.replace(",", ".")), safety: false },
      { t: Number(endS.value.replace(",", ".")), safety: false },
    ];
    const data = [rec.t, ...JOINT_WORDS.map((_, j) => rec.q.map((row) => row[j] * DEG))];
    if (chart) chart.destroy();
    chart = makePlot(
      plotBox,
      linesOptions({ title: "Recorded joint angles (degrees) against time", labels: JOINT_WORDS, colours: JOINT_COLOURS, unit: "°", height: 260, marks }),
      data,
    );
    for (const input of [startS, endS]) input.addEventListener("input", () => chart.plot.redraw());
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      clearErrors(form, alert);
      clear(saved);
      const numOf = (el) => Number(el.value.trim().replace(",", "."));
      saveBtn.disabled = true;
      try {
        const out = await post(`/sessions/${sid}/recording`, {
          name: name.value,
          start_s: numOf(startS),
          end_s: numOf(endS),
          smoothing: numOf(smoothing),
        });
        const x = out.exercise;
        const slower = out.time_scale > 1.0001 ? `, slowed ${num(out.time_scale, 2)} × to stay within the speed limits` : "";
        clear(
          saved,
          h(
            "p",
            { class: out.validation.ok ? "ok" : "alert" },
            `Saved “${x.name}”: ${num(x.duration_s, 1)} s, within ${num(Math.max(...out.rms_deg), 2)}° (typical) of the recording${slower}. `,
            out.validation.ok ? "It fits this patient. " : "It does not fit this patient as it is. ",
            h("a", { href: `#/exercises/${x.id}`, id: "teach-open" }, "Open the exercise"),
          ),
        );
      } catch (e) {
        showErrors(form, alert, e);
      } finally {
        saveBtn.disabled = false;
      }
    });
  }

  return () => {
    clearTimeout(timer);
    if (chart) chart.destroy();
  };
}
