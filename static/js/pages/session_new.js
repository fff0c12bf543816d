// #/sessions/new: plan a session: patient, therapy mode, exercises (each with its
// repetitions and speed), controller, clock and plant. The server checks the plan
// against the patient; its answer is shown at the field it concerns, or at the form.

import { ApiError, getAll, post } from "../api.js";
import { clear, clearErrors, failure, field, h, num, options, pageTitle, showErrors } from "../dom.js";
import { CONTROLLER_IDS, controllerDetail, controllerWords, MODE_IDS, modeWords } from "../words.js";
import { t } from "../i18n.js";

const modes = () => MODE_IDS.map((id) => [id, t(`mode.name.${id}`)]);

export async function render(main, _params, query) {
  pageTitle("New session");
  clear(main, h("h1", {}, "New session"), h("p", { class: "loading" }, "Loading…"));
  let patients;
  let exercises;
  try {
    [patients, exercises] = await Promise.all([getAll("/patients"), getAll("/exercises")]);
  } catch (e) {
    failure(main, e);
    return;
  }
  const byId = new Map(exercises.map((x) => [x.id, x]));

  const patient = options(
    h("select", { name: "patient_id", required: true }),
    [["", "Choose a patient…"], ...patients.map((p) => [String(p.id), p.code])],
    query.get("patient") || (patients.length === 1 ? String(patients[0].id) : ""),
  );
  const mode = options(h("select", { name: "mode" }), modes(), "passive");
  const assistance = h("input", {
    name: "assistance",
    type: "text",
    inputmode: "decimal",
    value: "0.5",
  });
  const assistanceField = field("Assistance share (0 to 1)", assistance, {
    field: "assistance",
    hint: "0: the patient does everything; 1: the robot does everything.",
  });
  const controller = options(
    h("select", { name: "controller" }),
    CONTROLLER_IDS.map((id) => [id, controllerWords(id).charAt(0).toUpperCase() + controllerWords(id).slice(1)]),
    "rbf-ftsmc-pp",
  );
  const clock = options(
    h("select", { name: "clock" }),
    [
      ["realtime", "Real time"],
      ["fast", "Fast (simulation only)"],
    ],
    "realtime",
  );
  const plant = options(
    h("select", { name: "plant" }),
    [
      ["sim", "Simulated arm"],
      ["hardware", "Hardware robot"],
    ],
    "sim",
  );
  const host = h("input", { name: "host", autocomplete: "off", spellcheck: "false" });
  const port = h("input", { name: "port", type: "number", min: "1", max: "65535", step: "1" });
  const stale = h("input", { name: "stale_ms", type: "number", min: "5", max: "100", step: "1" });
  const hardware = h(
    "div",
    { class: "grid", hidden: true },
    field("Robot host", host, { field: "plant.host", hint: "The target's address, e.g. 192.168.10.2." }).wrap,
    field("Robot port", port, { field: "plant.port" }).wrap,
    field("Link timeout (ms)", stale, {
      field: "plant.stale_ms",
      hint: "Optional, 5–100 (default 10): no fresh state for this long stops the session.",
    }).wrap,
  );

  const rows = h("ol", { class: "plan" });
  const total = h("p", { class: "hint", role: "status" });
  const addButton = h("button", { type: "button", class: "secondary" }, "Add exercise");

  function addRow(exerciseId = exercises[0] ? exercises[0].id : "") {
    const select = options(
      h("select", {}),
      exercises.map((x) => [x.id, `${x.name} (${num(x.duration_s, 0)} s)`]),
      exerciseId,
    );
    const reps = h("input", { type: "number", min: "1", max: "100", step: "1", value: "1" });
    const speed = h("input", { type: "text", inputmode: "decimal", value: "1" });
    const rest = h("input", { type: "text", inputmode: "decimal", value: "0", class: "rest-s" });
    const remove = h("button", { type: "button", class: "secondary small" }, "Remove");
    const parts = {
      select: field("Exercise", select),
      reps: field("Repetitions", reps),
      speed: field("Speed", speed, { hint: "1 = as designed, 2 = twice as fast (max 4)" }),
      rest: field("Rest between repetitions (s)", rest, { hint: "0 to 60 s, the arm held still at the start" }),
    };
    const li = h(
      "li",
      { class: "plan-row" },
      parts.select.wrap,
      parts.reps.wrap,
      parts.speed.wrap,
      parts.rest.wrap,
      remove,
    );
    li.parts = parts;
    remove.addEventListener("click", () => {
      li.remove();
      renumber();
      (rows.querySelector("select") || addButton).focus();
    });
    select.addEventListener("change", () => {
      const x = byId.get(select.value);
      reps.disabled = Boolean(x && !x.repeatable);
      if (reps.disabled) reps.value = "1";
      renumber();
    });
    for (const el of [reps, speed, rest]) el.addEventListener("input", renumber);
    const x = byId.get(select.value);
    reps.disabled = Boolean(x && !x.repeatable);
    rows.append(li);
    renumber();
    return li;
  }

  // Labels and error slots follow the row's position: "Exercise", "Exercise 2", …
  function renumber() {
    const items = [...rows.children];
    let seconds = 0;
    items.forEach((li, i) => {
      const suffix = i === 0 ? "" : ` ${i + 1}`;
      const names = [
        ["select", "Exercise", "exercise_id"],
        ["reps", "Repetitions", "repetitions"],
        ["speed", "Speed", "speed"],
        ["rest", "Rest between repetitions (s)", "rest_s"],
      ];
      for (const [key, label, name] of names) {
        const part = li.parts[key];
        part.wrap.querySelector("label").textContent = label + suffix;
        part.input.dataset.field = `exercises.${i}.${name}`;
      }
      const remove = li.querySelector("button");
      remove.setAttribute("aria-label", `Remove exercise ${i + 1}`);
      remove.disabled = items.length === 1;
      const x = byId.get(li.parts.select.input.value);
      const r = Number(li.parts.reps.input.value) || 1;
      const s = Number(String(li.parts.speed.input.value).replace(",", ".")) || 1;
      const pause = Number(String(li.parts.rest.input.value).replace(",", ".")) || 0;
      if (x) seconds += (x.duration_s * r) / s + pause * (r - 1);
    });
    total.textContent = `About ${Math.round(seconds)} s of exercise in all (${items.length} item${
      items.length === 1 ? "" : "s"
    }), after a short approach to the start pose.`;
    addButton.disabled = items.length >= 20;
  }

  addButton.addEventListener("click", () => addRow().parts.select.input.focus());
  const showAssist = () => (assistanceField.wrap.hidden = mode.value !== "assistive");
  mode.addEventListener("change", showAssist);
  plant.addEventListener("change", () => {
    hardware.hidden = plant.value !== "hardware";
    if (plant.value === "hardware") clock.value = "realtime";
    clock.querySelector('option[value="fast"]').disabled = plant.value === "hardware";
  });

  // short names in the lists (they fit the closed drop-down); what they mean under them
  const modeField = field("Mode", mode, { field: "mode", hint: modeWords(mode.value) });
  mode.addEventListener("change", () => {
    modeField.wrap.querySelector(".hint").textContent = modeWords(mode.value);
  });
  const controllerField = field("Controller", controller, { field: "controller", hint: controllerDetail(controller.value) });
  controller.addEventListener("change", () => {
    controllerField.wrap.querySelector(".hint").textContent = controllerDetail(controller.value);
  });
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const submit = h("button", { type: "submit" }, "Create session");
  const form = h(
    "form",
    { class: "session-form", novalidate: true },
    h(
      "fieldset",
      {},
      h("legend", {}, "Patient and therapy"),
      h(
        "div",
        { class: "grid" },
        field("Patient", patient, { field: "patient_id" }).wrap,
        modeField.wrap,
        assistanceField.wrap,
      ),
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, "Plan (played in order)"),
      rows,
      h("div", { class: "actions" }, addButton),
      total,
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, "Control"),
      h(
        "div",
        { class: "grid" },
        controllerField.wrap,
        field("Clock", clock, { field: "clock", hint: "Fast: the simulation runs as fast as the computer can." }).wrap,
        field("Plant", plant, { field: "plant.kind" }).wrap,
      ),
      hardware,
    ),
    alert,
    h("div", { class: "actions" }, submit),
  );
  addRow();
  showAssist();

  function collect() {
    const fields = {};
    if (!patient.value) fields.patient_id = ["choose a patient"];
    const plan = [...rows.children].map((li, i) => {
      const r = li.parts.reps.input.value.trim();
      const s = li.parts.speed.input.value.trim().replace(",", ".");
      const reps = Number(r);
      const speed = Number(s);
      if (!r || !Number.isInteger(reps) || reps < 1 || reps > 100)
        fields[`exercises.${i}.repetitions`] = ["enter a whole number from 1 to 100"];
      if (!s || !Number.isFinite(speed) || speed <= 0 || speed > 4)
        fields[`exercises.${i}.speed`] = ["enter a speed above 0 and at most 4"];
      const p = li.parts.rest.input.value.trim().replace(",", ".") || "0";
      const rest_s = Number(p);
      if (!Number.isFinite(rest_s) || rest_s < 0 || rest_s > 60)
        fields[`exercises.${i}.rest_s`] = ["enter a rest from 0 to 60 seconds"];
      return { exercise_id: li.parts.select.input.value, repetitions: reps, speed, rest_s };
    });
    const body = {
      patient_id: Number(patient.value),
      mode: mode.value,
      exercises: plan,
      controller: controller.value,
      clock: clock.value,
      plant: { kind: plant.value },
    };
    if (mode.value === "assistive") {
      const a = Number(assistance.value.trim().replace(",", "."));
      if (!assistance.value.trim() || !Number.isFinite(a) || a < 0 || a > 1)
        fields.assistance = ["enter a share from 0 to 1"];
      body.assistance = a;
    }
    if (plant.value === "hardware") {
      if (!host.value.trim()) fields["plant.host"] = ["enter the robot's host"];
      const p = Number(port.value);
      if (!port.value || !Number.isInteger(p) || p < 1 || p > 65535)
        fields["plant.port"] = ["enter a port from 1 to 65535"];
      body.plant = { kind: "hardware", host: host.value.trim(), port: p };
      if (stale.value) body.plant.stale_ms = Number(stale.value);
    }
    return { body, fields };
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const { body, fields } = collect();
    if (Object.keys(fields).length) {
      showErrors(form, alert, new ApiError(0, "Please check the form.", fields));
      return;
    }
    clearErrors(form, alert);
    submit.disabled = true;
    submit.textContent = "Checking the plan…";
    try {
      const s = await post("/sessions", body);
      location.hash = `#/sessions/${s.id}`;
    } catch (e) {
      const m = /^Exercises\[(\d+)\][^:]*: (.*)$/.exec(e.message || "");
      if (m && !Object.keys(e.fields || {}).length) {
        e.fields = { [`exercises.${m[1]}.exercise_id`]: [m[2]] };
      } else if (/^Patient \d+ not found/.test(e.message || "")) {
        e.fields = { patient_id: [e.message] };
      } else if (/controller/i.test(e.message || "") && e.status === 422 && !Object.keys(e.fields).length) {
        e.fields = { controller: [e.message] };
      }
      showErrors(form, alert, e);
    } finally {
      submit.disabled = false;
      submit.textContent = "Create session";
    }
  });

  const noPatients = patients.length
    ? null
    : h("p", { class: "empty" }, "There is no patient yet: ", h("a", { href: "#/patients/new" }, "add one"), " first.");
  clear(main, h("h1", {}, "New session"), noPatients, form);
  patient.focus();
}
