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

import { ApiError, get, getAll, post } from "../api.js";
import { clear, clearErrors, DEG, failure, field, h, JOINT_COLOURS, num, options, pageTitle, showErrors, STATE_WORDS } from "../dom.js";
import { noteSession, noteState, placeEstop } from "../estop.js";
import { t } from "../i18n.js";
import { plantFields } from "../plant_fields.js";
import { linesOptions, makePlot } from "../plots.js";
import { JOINT_WORDS } from "../words.js";

const POLL_MS = 500;
const ENDED = new Set(["completed", "stopped", "faulted", "aborted"]);

export async function render(main, _params, query) {
  pageTitle(t("exercises.record"));
  clear(main, h("p", { class: "loading" }, t("common.loading")));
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
    ["realtime", t("exercises.teach.clock.realtime")],
    ["fast", t("exercises.teach.clock.fast")],
  ]);
  const demo = h("select", { name: "demonstration", id: "teach-demo" });
  options(
    demo,
    [["", t("exercises.teach.noDemo")], ...library.map((x) => [x.id, x.name])],
    "elbow-flexion",
  );
  // the simulated arm, or the robot (then the therapist's hands guide it: no demonstration)
  const place = plantFields(clock);
  place.select.addEventListener("change", () => {
    demo.disabled = place.isRobot();
    if (place.isRobot()) demo.value = "";
  });
  const duration = h("input", { name: "duration_s", type: "text", inputmode: "decimal", id: "teach-duration" });
  const startBtn = h("button", { type: "submit", id: "teach-start" }, t("exercises.teach.start"));
  const stopBtn = h("button", { type: "button", class: "secondary", id: "teach-stop", hidden: true }, t("exercises.teach.stop"));
  const startAlert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { id: "teach-status", role: "status" });
  const bar = h("progress", { id: "teach-progress", max: 1, value: 0 });
  const startForm = h(
    "form",
    { novalidate: true },
    h(
      "div",
      { class: "grid" },
      field(t("exercises.teach.patient"), patient, { field: "patient" }).wrap,
      field(t("exercises.teach.clock"), clock).wrap,
      place.choice,
      field(t("exercises.teach.demo"), demo, { field: "demonstration", hint: t("exercises.teach.demoHint") }).wrap,
      field(t("exercises.teach.duration"), duration, { field: "duration_s", hint: t("exercises.teach.durationHint") }).wrap,
    ),
    place.robot,
    h("div", { class: "actions" }, startBtn, stopBtn),
    startAlert,
    status,
    bar,
  );
  const trim = h("section", { id: "teach-trim", hidden: true, "aria-labelledby": "trim-h" });

  clear(
    main,
    h("div", { class: "page-head" }, h("h1", {}, t("exercises.teach.title")), h("a", { class: "button secondary", href: "#/exercises" }, t("exercises.back"))),
    h(
      "p",
      { class: "lede" },
      `${t("exercises.teach.lede1")} `,
      t("exercises.teach.lede2"),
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
      const said = s.state === "running" ? t("exercises.teach.recording") : STATE_WORDS[s.state] || s.state;
      status.textContent = s.fault ? t("exercises.teach.fault", { state: said, fault: s.fault }) : said;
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
      startError(new Error(t("exercises.teach.choosePatient")));
      return;
    }
    const fields = {};
    const body = { clock: clock.value, plant: place.read(fields) };
    if (Object.keys(fields).length) {
      showErrors(startForm, startAlert, new ApiError(0, t("error.status.422"), fields));
      return;
    }
    clearErrors(startForm, startAlert);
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
    const startS = h("input", { name: "start_s", type: "text", inputmode: "decimal", value: win.start_s.toFixed(2), id: "trim-start" });
    const endS = h("input", { name: "end_s", type: "text", inputmode: "decimal", value: win.end_s.toFixed(2), id: "trim-end" });
    const smoothing = h("input", { name: "smoothing", type: "text", inputmode: "decimal", value: "0.5", id: "trim-smoothing" });
    const name = h("input", { name: "name", type: "text", maxlength: "128", value: t("exercises.teach.defaultName", { who: who ? who.code : t("exercises.teach.patientWord") }), id: "trim-name" });
    const alert = h("p", { class: "alert", role: "alert", hidden: true, id: "trim-alert" });
    const saved = h("div", { id: "teach-saved", role: "status" });
    const saveBtn = h("button", { type: "submit", id: "teach-save" }, t("exercises.saveCustom"));
    const plotBox = h("div", { class: "plot-box plot-lg", id: "teach-plot" });
    const form = h(
      "form",
      { novalidate: true },
      h("p", {}, t(rec.demonstration ? "exercises.teach.recordedDemo" : "exercises.teach.recorded", { from: num(rec.start_s, 2), to: num(rec.end_s, 2) })),
      plotBox,
      h("p", { class: "hint" }, t("exercises.teach.marks")),
      h(
        "div",
        { class: "grid" },
        field(t("exercises.teach.startsAt"), startS, { field: "start_s" }).wrap,
        field(t("exercises.teach.endsAt"), endS, { field: "end_s" }).wrap,
        field(t("exercises.teach.smoothing"), smoothing, { field: "smoothing", hint: t("exercises.teach.smoothingHint") }).wrap,
        field(t("exercises.teach.name"), name, { field: "name" }).wrap,
      ),
      h("div", { class: "actions" }, saveBtn),
      alert,
      saved,
    );
    clear(trim, h("h2", { id: "trim-h" }, t("exercises.teach.trim")), form);
    trim.hidden = false;
    const marks = () => [
      { t: Number(startS.value.replace(",", ".")), safety: false },
      { t: Number(endS.value.replace(",", ".")), safety: false },
    ];
    const data = [rec.t, ...JOINT_WORDS.map((_, j) => rec.q.map((row) => row[j] * DEG))];
    if (chart) chart.destroy();
    chart = makePlot(
      plotBox,
      linesOptions({ title: t("exercises.teach.plotTitle"), labels: JOINT_WORDS, colours: JOINT_COLOURS, unit: "°", height: 260, marks }),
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
        const said = {
          name: x.name,
          s: num(x.duration_s, 1),
          rms: num(Math.max(...out.rms_deg), 2),
          x: num(out.time_scale, 2),
        };
        clear(
          saved,
          h(
            "p",
            { class: out.validation.ok ? "ok" : "alert" },
            `${t(out.time_scale > 1.0001 ? "exercises.teach.savedSlower" : "exercises.teach.saved", said)} `,
            `${t(out.validation.ok ? "exercises.fit.fits" : "exercises.teach.fitsNot")} `,
            h("a", { href: `#/exercises/${x.id}`, id: "teach-open" }, t("exercises.teach.open")),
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
