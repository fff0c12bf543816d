// #/sessions/new: plan a session: patient, therapy mode, exercises (each with its
// repetitions and speed), controller, clock and plant. The server checks the plan
// against the patient; its answer is shown at the field it concerns, or at the form.

import { ApiError, getAll, post } from "../api.js";
import { clear, clearErrors, failure, field, h, num, options, pageTitle, showErrors } from "../dom.js";
import { CONTROLLER_IDS, controllerDetail, controllerWords, MODE_IDS, modeWords } from "../words.js";
import { t } from "../i18n.js";
import { plantFields } from "../plant_fields.js";

const modes = () => MODE_IDS.map((id) => [id, t(`mode.name.${id}`)]);

export async function render(main, _params, query) {
  pageTitle(t("live.new.title"));
  clear(main, h("h1", {}, t("live.new.title")), h("p", { class: "loading" }, t("common.loading")));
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
    [["", t("live.new.choosePatient")], ...patients.map((p) => [String(p.id), p.code])],
    query.get("patient") || (patients.length === 1 ? String(patients[0].id) : ""),
  );
  const mode = options(h("select", { name: "mode" }), modes(), "passive");
  const assistance = h("input", {
    name: "assistance",
    type: "text",
    inputmode: "decimal",
    value: "0.5",
  });
  const assistanceField = field(t("live.new.assistance"), assistance, {
    field: "assistance",
    hint: t("live.new.assistanceHint"),
  });
  const controller = options(
    h("select", { name: "controller" }),
    CONTROLLER_IDS.map((id) => [id, controllerWords(id).charAt(0).toUpperCase() + controllerWords(id).slice(1)]),
    "rbf-ftsmc-pp",
  );
  const clock = options(
    h("select", { name: "clock" }),
    [
      ["realtime", t("live.new.clock.realtime")],
      ["fast", t("live.new.clock.fast")],
    ],
    "realtime",
  );
  const place = plantFields(clock);

  const rows = h("ol", { class: "plan" });
  const total = h("p", { class: "hint", role: "status" });
  const addButton = h("button", { type: "button", class: "secondary" }, t("live.new.addExercise"));

  function addRow(exerciseId = exercises[0] ? exercises[0].id : "") {
    const select = options(
      h("select", {}),
      exercises.map((x) => [x.id, t("live.new.exerciseOption", { name: x.name, s: num(x.duration_s, 0) })]),
      exerciseId,
    );
    const reps = h("input", { type: "number", min: "1", max: "100", step: "1", value: "1" });
    const speed = h("input", { type: "text", inputmode: "decimal", value: "1" });
    const rest = h("input", { type: "text", inputmode: "decimal", value: "0", class: "rest-s" });
    const remove = h("button", { type: "button", class: "secondary small" }, t("live.new.remove"));
    const parts = {
      select: field(t("live.new.exercise"), select),
      reps: field(t("live.new.repetitions"), reps),
      speed: field(t("live.new.speed"), speed, { hint: t("live.new.speedHint") }),
      rest: field(t("live.new.rest"), rest, { hint: t("live.new.restHint") }),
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
      const names = [
        ["select", "live.new.exercise", "exercise_id"],
        ["reps", "live.new.repetitions", "repetitions"],
        ["speed", "live.new.speed", "speed"],
        ["rest", "live.new.rest", "rest_s"],
      ];
      for (const [key, label, name] of names) {
        const part = li.parts[key];
        part.wrap.querySelector("label").textContent =
          i === 0 ? t(label) : t("live.new.numbered", { label: t(label), n: i + 1 });
        part.input.dataset.field = `exercises.${i}.${name}`;
      }
      const remove = li.querySelector("button");
      remove.setAttribute("aria-label", t("live.new.removeAria", { n: i + 1 }));
      remove.disabled = items.length === 1;
      const x = byId.get(li.parts.select.input.value);
      const r = Number(li.parts.reps.input.value) || 1;
      const s = Number(String(li.parts.speed.input.value).replace(",", ".")) || 1;
      const pause = Number(String(li.parts.rest.input.value).replace(",", ".")) || 0;
      if (x) seconds += (x.duration_s * r) / s + pause * (r - 1);
    });
    total.textContent = t("live.new.total", { s: Math.round(seconds), n: items.length });
    addButton.disabled = items.length >= 20;
  }

  addButton.addEventListener("click", () => addRow().parts.select.input.focus());
  const showAssist = () => (assistanceField.wrap.hidden = mode.value !== "assistive");
  mode.addEventListener("change", showAssist);

  // short names in the lists (they fit the closed drop-down); what they mean under them
  const modeField = field(t("live.new.mode"), mode, { field: "mode", hint: modeWords(mode.value) });
  mode.addEventListener("change", () => {
    modeField.wrap.querySelector(".hint").textContent = modeWords(mode.value);
  });
  const controllerField = field(t("live.new.controller"), controller, { field: "controller", hint: controllerDetail(controller.value) });
  controller.addEventListener("change", () => {
    controllerField.wrap.querySelector(".hint").textContent = controllerDetail(controller.value);
  });
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const submit = h("button", { type: "submit" }, t("live.new.create"));
  const form = h(
    "form",
    { class: "session-form", novalidate: true },
    h(
      "fieldset",
      {},
      h("legend", {}, t("live.new.legend.patient")),
      h(
        "div",
        { class: "grid" },
        field(t("live.new.patient"), patient, { field: "patient_id" }).wrap,
        modeField.wrap,
        assistanceField.wrap,
      ),
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, t("live.new.legend.plan")),
      rows,
      h("div", { class: "actions" }, addButton),
      total,
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, t("live.new.legend.control")),
      h(
        "div",
        { class: "grid" },
        controllerField.wrap,
        field(t("live.new.clock"), clock, { field: "clock", hint: t("live.new.clockHint") }).wrap,
        place.choice,
      ),
      place.robot,
    ),
    alert,
    h("div", { class: "actions" }, submit),
  );
  addRow();
  showAssist();

  function collect() {
    const fields = {};
    if (!patient.value) fields.patient_id = [t("live.new.check.patient")];
    const plan = [...rows.children].map((li, i) => {
      const r = li.parts.reps.input.value.trim();
      const s = li.parts.speed.input.value.trim().replace(",", ".");
      const reps = Number(r);
      const speed = Number(s);
      if (!r || !Number.isInteger(reps) || reps < 1 || reps > 100)
        fields[`exercises.${i}.repetitions`] = [t("live.new.check.repetitions")];
      if (!s || !Number.isFinite(speed) || speed <= 0 || speed > 4)
        fields[`exercises.${i}.speed`] = [t("live.new.check.speed")];
      const p = li.parts.rest.input.value.trim().replace(",", ".") || "0";
      const rest_s = Number(p);
      if (!Number.isFinite(rest_s) || rest_s < 0 || rest_s > 60)
        fields[`exercises.${i}.rest_s`] = [t("live.new.check.rest")];
      return { exercise_id: li.parts.select.input.value, repetitions: reps, speed, rest_s };
    });
    const body = {
      patient_id: Number(patient.value),
      mode: mode.value,
      exercises: plan,
      controller: controller.value,
      clock: clock.value,
      plant: place.read(fields),
    };
    if (mode.value === "assistive") {
      const a = Number(assistance.value.trim().replace(",", "."));
      if (!assistance.value.trim() || !Number.isFinite(a) || a < 0 || a > 1)
        fields.assistance = [t("live.new.check.assistance")];
      body.assistance = a;
    }
    return { body, fields };
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const { body, fields } = collect();
    if (Object.keys(fields).length) {
      showErrors(form, alert, new ApiError(0, t("error.status.422"), fields));
      return;
    }
    clearErrors(form, alert);
    submit.disabled = true;
    submit.textContent = t("live.new.checking");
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
      submit.textContent = t("live.new.create");
    }
  });

  const noPatients = patients.length
    ? null
    : h("p", { class: "empty" }, ...withLink(t("live.new.noPatients"), h("a", { href: "#/patients/new" }, t("live.new.addOne"))));
  clear(main, h("h1", {}, t("live.new.title")), noPatients, form);
  patient.focus();
}

// A sentence with a link in it ("There is no patient yet: {link} first."): its parts
// around the link, in the language's own order.
function withLink(sentence, link) {
  const [before, after = ""] = sentence.split("{link}");
  return [before, link, after];
}
