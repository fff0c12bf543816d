// #/patients/new and #/patients/{id}: a patient's body data, diagnosis, affected side,
// spasticity and range of motion per joint; for a patient seen before, the date of the
// last session and the way to the progress page. The server checks everything against the device (errors come
// back next to their field); nothing typed is lost on an error.

import { ApiError, get, patch, post } from "../api.js";
import { dateTime, loadClinicZone } from "../dates.js";
import {
  clear,
  clearErrors,
  failure,
  field,
  h,
  JOINTS,
  JOINT_SHORT,
  options,
  pageTitle,
  showErrors,
} from "../dom.js";
import { t } from "../i18n.js";

// The fields' names for errors the form cannot place next to a field.
const LABELS = () => ({
  code: t("patients.form.label.code"),
  height_m: t("patients.form.label.height"),
  mass_kg: t("patients.form.label.mass"),
  arm_side: t("patients.form.label.arm"),
  upper_arm_m: t("patients.form.label.upperArm"),
  forearm_m: t("patients.form.label.forearm"),
  mas_level: t("patients.form.label.mas"),
  notes: t("patients.form.label.notes"),
  diagnosis: t("patients.form.label.diagnosis"),
  affected_side: t("patients.form.label.affected"),
  rom_lower_deg: t("patients.form.label.lower"),
  rom_upper_deg: t("patients.form.label.upper"),
  profile: t("patients.form.label.profile"),
});

function numberInput(name, attrs = {}) {
  return h("input", { name, type: "text", inputmode: "decimal", autocomplete: "off", ...attrs });
}

export async function render(main, params) {
  const editing = params.id !== undefined;
  pageTitle(editing ? t("patients.form.editTitle") : t("patients.new"));
  let patient = null;
  if (editing) {
    clear(main, h("p", { class: "loading" }, t("patients.form.loading")));
    try {
      patient = await get(`/patients/${params.id}`);
    } catch (e) {
      failure(main, e);
      return;
    }
    pageTitle(t("patients.form.title", { code: patient.code }));
    await loadClinicZone();
  }

  const code = h("input", {
    name: "code",
    autocomplete: "off",
    spellcheck: "false",
    maxlength: "32",
    required: true,
  });
  const height = numberInput("height_m", { required: true });
  const mass = numberInput("mass_kg", { required: true });
  const side = options(h("select", { name: "arm_side" }), [
    ["right", t("patients.side.right")],
    ["left", t("patients.side.left")],
  ]);
  const upperArm = numberInput("upper_arm_m");
  const forearm = numberInput("forearm_m");
  const mas = options(h("select", { name: "mas_level" }), [
    ["0", t("patients.form.mas0")],
    ["1", t("patients.form.mas1")],
    ["2", t("patients.form.mas2")],
    ["3", t("patients.form.mas3")],
    ["4", t("patients.form.mas4")],
  ]);
  const notes = h("textarea", { name: "notes", rows: "3", maxlength: "4000" });
  const diagnosis = h("input", { name: "diagnosis", autocomplete: "off", maxlength: "200" });
  const affected = options(h("select", { name: "affected_side" }), [
    ["", t("patients.form.notRecorded")],
    ["left", t("patients.side.left")],
    ["right", t("patients.side.right")],
    ["both", t("patients.side.both")],
  ]);
  const lower = JOINT_SHORT.map((j, i) => numberInput(`rom_lower_${i}`, { class: "deg" }));
  const upper = JOINT_SHORT.map((j, i) => numberInput(`rom_upper_${i}`, { class: "deg" }));

  const romRows = JOINTS.map((name, i) => {
    lower[i].id = `rom-lower-${i}`;
    upper[i].id = `rom-upper-${i}`;
    lower[i].dataset.field = `rom_lower_deg.${i}`;
    upper[i].dataset.field = `rom_upper_deg.${i}`;
    lower[i].setAttribute("aria-describedby", `rom-lower-${i}-err`);
    upper[i].setAttribute("aria-describedby", `rom-upper-${i}-err`);
    return h(
      "tr",
      {},
      h("th", { scope: "row" }, name),
      h(
        "td",
        {},
        h("label", { for: lower[i].id, class: "visually-hidden" }, t("patients.form.lowerLimit", { joint: JOINT_SHORT[i] })),
        lower[i],
        h("span", { class: "field-error", id: `rom-lower-${i}-err` }),
      ),
      h(
        "td",
        {},
        h("label", { for: upper[i].id, class: "visually-hidden" }, t("patients.form.upperLimit", { joint: JOINT_SHORT[i] })),
        upper[i],
        h("span", { class: "field-error", id: `rom-upper-${i}-err` }),
      ),
    );
  });

  if (patient) {
    code.value = patient.code;
    height.value = String(patient.height_m);
    mass.value = String(patient.mass_kg);
    side.value = patient.arm_side;
    upperArm.value = patient.upper_arm_m ?? "";
    forearm.value = patient.forearm_m ?? "";
    mas.value = String(patient.mas_level);
    notes.value = patient.notes || "";
    diagnosis.value = patient.diagnosis || "";
    affected.value = patient.affected_side || "";
    patient.rom_lower_deg.forEach((v, i) => (lower[i].value = String(v)));
    patient.rom_upper_deg.forEach((v, i) => (upper[i].value = String(v)));
  }

  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { class: "saved", role: "status" });
  const save = h("button", { type: "submit" }, t("patients.form.save"));
  const form = h(
    "form",
    { class: "patient-form", novalidate: true },
    h(
      "fieldset",
      {},
      h("legend", {}, t("patients.form.legend")),
      h(
        "div",
        { class: "grid" },
        field(t("patients.form.label.code"), code, {
          field: "code",
          hint: t("patients.form.codeHint"),
        }).wrap,
        field(t("patients.form.label.arm"), side, { field: "arm_side" }).wrap,
        field(t("patients.form.heightM"), height, { field: "height_m" }).wrap,
        field(t("patients.form.massKg"), mass, { field: "mass_kg" }).wrap,
        field(t("patients.form.upperArmM"), upperArm, {
          field: "upper_arm_m",
          hint: t("patients.form.optionalHint"),
        }).wrap,
        field(t("patients.form.forearmM"), forearm, {
          field: "forearm_m",
          hint: t("patients.form.optionalHint"),
        }).wrap,
        field(t("patients.form.label.mas"), mas, {
          field: "mas_level",
          hint: t("patients.form.masHint"),
        }).wrap,
        field(t("patients.form.label.diagnosis"), diagnosis, {
          field: "diagnosis",
          hint: t("patients.form.diagnosisHint"),
        }).wrap,
        field(t("patients.form.label.affected"), affected, {
          field: "affected_side",
          hint: t("patients.form.affectedHint"),
        }).wrap,
      ),
      field(t("patients.form.label.notes"), notes, { field: "notes", hint: t("patients.form.notesHint") }).wrap,
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, t("patients.form.romLegend")),
      h(
        "p",
        { class: "hint" },
        editing
          ? t("patients.form.romHintEdit")
          : t("patients.form.romHintNew"),
      ),
      editing
        ? h(
            "p",
            { class: "hint", id: "rom-live-note" },
            t("patients.form.romLive"),
          )
        : null,
      h(
        "div",
        { class: "table-wrap" },
        h(
          "table",
          { class: "rom-table" },
          h(
            "thead",
            {},
            h(
              "tr",
              {},
              h("th", { scope: "col" }, t("patients.form.joint")),
              h("th", { scope: "col" }, t("patients.form.lower")),
              h("th", { scope: "col" }, t("patients.form.upper")),
            ),
          ),
          h("tbody", {}, romRows),
        ),
      ),
    ),
    alert,
    status,
    h(
      "div",
      { class: "actions" },
      save,
      h("a", { href: "#/patients", class: "button secondary" }, t("patients.form.backToList")),
      patient
        ? h("a", { href: `#/sessions/new?patient=${patient.id}`, class: "button secondary" }, t("patients.plan"))
        : null,
      patient
        ? h("a", { href: `#/patients/${patient.id}/assess`, class: "button secondary" }, t("patients.form.assess"))
        : null,
      patient ? h("a", { href: `#/patients/${patient.id}/progress`, class: "button secondary" }, t("patients.progress")) : null,
    ),
  );
  const seen = patient
    ? h(
        "p",
        { class: "facts", id: "last-session" },
        t("patients.form.lastSession"),
        patient.last_session_at
          ? h("time", { datetime: patient.last_session_at }, dateTime(patient.last_session_at))
          : t("patients.noneYet"),
        " · ",
        h("a", { href: `#/history?patient=${patient.id}` }, t("patients.form.sessions")),
        " · ",
        h("a", { href: `#/patients/${patient.id}/progress` }, t("patients.progress")),
        " · ",
        h("a", { href: `#/patients/${patient.id}/report` }, t("patients.form.courseReport")),
      )
    : null;

  function collect() {
    const fields = {};
    const body = {
      code: code.value.trim(),
      arm_side: side.value,
      mas_level: Number(mas.value),
      notes: notes.value,
      diagnosis: diagnosis.value.trim(),
      affected_side: affected.value || null,
    };
    // missing: the message when blank (null: optional); nan: when not a number
    const need = (name, input, missing, nan) => {
      const text = input.value.trim().replace(",", ".");
      if (!text) {
        if (missing === null) body[name] = null;
        else fields[name] = [missing];
        return;
      }
      const v = Number(text);
      if (!Number.isFinite(v)) fields[name] = [nan];
      else body[name] = v;
    };
    if (!body.code) fields.code = [t("patients.form.err.code")];
    need("height_m", height, t("patients.form.err.height"), t("patients.form.err.heightNumber"));
    need("mass_kg", mass, t("patients.form.err.mass"), t("patients.form.err.massNumber"));
    need("upper_arm_m", upperArm, null, t("patients.form.err.upperArmNumber"));
    need("forearm_m", forearm, null, t("patients.form.err.forearmNumber"));
    for (const [name, inputs, missing] of [
      ["rom_lower_deg", lower, t("patients.form.err.lowerMissing")],
      ["rom_upper_deg", upper, t("patients.form.err.upperMissing")],
    ]) {
      const texts = inputs.map((i) => i.value.trim().replace(",", "."));
      if (!editing && texts.every((text) => !text)) continue; // the device's range
      const values = [];
      texts.forEach((text, i) => {
        const v = text ? Number(text) : Number.NaN;
        if (!text) fields[`${name}.${i}`] = [missing];
        else if (!Number.isFinite(v)) fields[`${name}.${i}`] = [t("patients.form.err.degrees")];
        values.push(v);
      });
      body[name] = values;
    }
    if (!editing) {
      if (body.affected_side === null) delete body.affected_side;
      if (body.upper_arm_m === null) delete body.upper_arm_m;
      if (body.forearm_m === null) delete body.forearm_m;
    }
    return { body, fields };
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    status.textContent = "";
    const { body, fields } = collect();
    if (Object.keys(fields).length) {
      showErrors(form, alert, new ApiError(0, t("error.status.422"), fields), { labels: LABELS() });
      return;
    }
    clearErrors(form, alert);
    save.disabled = true;
    try {
      const saved = editing
        ? await patch(`/patients/${patient.id}`, body)
        : await post("/patients", body);
      if (editing) {
        patient = saved;
        status.textContent = t("patients.form.saved", { code: saved.code });
      } else {
        sessionStorage.setItem("exorehab.flash", t("patients.form.savedFlash", { code: saved.code }));
        location.hash = "#/patients";
      }
    } catch (e) {
      if (e.status === 409 && /code/.test(e.message)) e.fields = { code: [e.message] };
      showErrors(form, alert, e, { labels: LABELS() });
    } finally {
      save.disabled = false;
    }
  });

  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, patient ? t("patients.form.title", { code: patient.code }) : t("patients.new")),
    ),
    seen,
    form,
  );
  (patient ? height : code).focus();
}
