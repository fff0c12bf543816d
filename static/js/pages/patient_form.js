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

const LABELS = {
  code: "Patient code",
  height_m: "Height",
  mass_kg: "Body mass",
  arm_side: "Treated arm",
  upper_arm_m: "Upper-arm length",
  forearm_m: "Forearm length",
  mas_level: "Spasticity (MAS)",
  notes: "Notes",
  diagnosis: "Diagnosis",
  affected_side: "Affected side",
  rom_lower_deg: "Lower limits",
  rom_upper_deg: "Upper limits",
  profile: "Body data",
};

function numberInput(name, attrs = {}) {
  return h("input", { name, type: "text", inputmode: "decimal", autocomplete: "off", ...attrs });
}

export async function render(main, params) {
  const editing = params.id !== undefined;
  pageTitle(editing ? "Edit patient" : "New patient");
  let patient = null;
  if (editing) {
    clear(main, h("p", { class: "loading" }, "Loading the patient…"));
    try {
      patient = await get(`/patients/${params.id}`);
    } catch (e) {
      failure(main, e);
      return;
    }
    pageTitle(`Patient ${patient.code}`);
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
    ["right", "Right"],
    ["left", "Left"],
  ]);
  const upperArm = numberInput("upper_arm_m");
  const forearm = numberInput("forearm_m");
  const mas = options(h("select", { name: "mas_level" }), [
    ["0", "0: no increase in tone"],
    ["1", "1 or 1+: slight increase"],
    ["2", "2: marked increase"],
    ["3", "3: considerable increase"],
    ["4", "4: rigid"],
  ]);
  const notes = h("textarea", { name: "notes", rows: "3", maxlength: "4000" });
  const diagnosis = h("input", { name: "diagnosis", autocomplete: "off", maxlength: "200" });
  const affected = options(h("select", { name: "affected_side" }), [
    ["", "Not recorded"],
    ["left", "Left"],
    ["right", "Right"],
    ["both", "Both"],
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
        h("label", { for: lower[i].id, class: "visually-hidden" }, `${JOINT_SHORT[i]} lower limit (°)`),
        lower[i],
        h("span", { class: "field-error", id: `rom-lower-${i}-err` }),
      ),
      h(
        "td",
        {},
        h("label", { for: upper[i].id, class: "visually-hidden" }, `${JOINT_SHORT[i]} upper limit (°)`),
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
  const save = h("button", { type: "submit" }, "Save patient");
  const form = h(
    "form",
    { class: "patient-form", novalidate: true },
    h(
      "fieldset",
      {},
      h("legend", {}, "Patient"),
      h(
        "div",
        { class: "grid" },
        field("Patient code", code, {
          field: "code",
          hint: "Pseudonymous: 2–32 letters, digits, _ or -. Never a name.",
        }).wrap,
        field("Treated arm", side, { field: "arm_side" }).wrap,
        field("Height (m)", height, { field: "height_m" }).wrap,
        field("Body mass (kg)", mass, { field: "mass_kg" }).wrap,
        field("Upper-arm length (m)", upperArm, {
          field: "upper_arm_m",
          hint: "Optional: blank derives it from the height.",
        }).wrap,
        field("Forearm length (m)", forearm, {
          field: "forearm_m",
          hint: "Optional: blank derives it from the height.",
        }).wrap,
        field("Spasticity (MAS)", mas, {
          field: "mas_level",
          hint: "Modified Ashworth Scale; 1+ counts as 1.",
        }).wrap,
        field("Diagnosis", diagnosis, {
          field: "diagnosis",
          hint: "Searchable in the patient list. No names.",
        }).wrap,
        field("Affected side", affected, {
          field: "affected_side",
          hint: "The side the condition affects (the treated arm is the one in the robot).",
        }).wrap,
      ),
      field("Notes", notes, { field: "notes", hint: "No names or other identifying details." }).wrap,
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, "Range of motion (degrees)"),
      h(
        "p",
        { class: "hint" },
        editing
          ? "The patient's safe range for each joint; the robot never drives a joint outside it."
          : "Leave all blank to use the device's full range, then narrow it to the patient's.",
      ),
      editing
        ? h(
            "p",
            { class: "hint", id: "rom-live-note" },
            "During a session: a narrower range applies at once (the arm stops at the new " +
              "limit, or is held where it is if it is already beyond it); a wider range " +
              "applies from the next session.",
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
              h("th", { scope: "col" }, "Joint"),
              h("th", { scope: "col" }, "Lower (°)"),
              h("th", { scope: "col" }, "Upper (°)"),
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
      h("a", { href: "#/patients", class: "button secondary" }, "Back to the list"),
      patient
        ? h("a", { href: `#/sessions/new?patient=${patient.id}`, class: "button secondary" }, "Plan a session")
        : null,
      patient
        ? h("a", { href: `#/patients/${patient.id}/assess`, class: "button secondary" }, "Assess with the robot")
        : null,
      patient ? h("a", { href: `#/patients/${patient.id}/progress`, class: "button secondary" }, "Progress") : null,
    ),
  );
  const seen = patient
    ? h(
        "p",
        { class: "facts", id: "last-session" },
        "Last session: ",
        patient.last_session_at
          ? h("time", { datetime: patient.last_session_at }, dateTime(patient.last_session_at))
          : "none yet",
        " · ",
        h("a", { href: `#/history?patient=${patient.id}` }, "Sessions"),
        " · ",
        h("a", { href: `#/patients/${patient.id}/progress` }, "Progress"),
        " · ",
        h("a", { href: `#/patients/${patient.id}/report` }, "Course report"),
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
    const need = (name, input, label, optional = false) => {
      const text = input.value.trim().replace(",", ".");
      if (!text) {
        if (optional) body[name] = null;
        else fields[name] = [`enter the ${label}`];
        return;
      }
      const v = Number(text);
      if (!Number.isFinite(v)) fields[name] = [`the ${label} must be a number`];
      else body[name] = v;
    };
    if (!body.code) fields.code = ["enter a patient code"];
    need("height_m", height, "height in metres");
    need("mass_kg", mass, "body mass in kilograms");
    need("upper_arm_m", upperArm, "upper-arm length in metres", true);
    need("forearm_m", forearm, "forearm length in metres", true);
    for (const [name, inputs, word] of [
      ["rom_lower_deg", lower, "lower"],
      ["rom_upper_deg", upper, "upper"],
    ]) {
      const texts = inputs.map((i) => i.value.trim().replace(",", "."));
      if (!editing && texts.every((t) => !t)) continue; // the device's range
      const values = [];
      texts.forEach((t, i) => {
        const v = t ? Number(t) : Number.NaN;
        if (!t) fields[`${name}.${i}`] = [`enter the ${word} limit (or clear the whole column)`];
        else if (!Number.isFinite(v)) fields[`${name}.${i}`] = ["must be a number of degrees"];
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
      showErrors(form, alert, new ApiError(0, "Please check the form.", fields), { labels: LABELS });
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
        status.textContent = `Saved ${saved.code}.`;
      } else {
        sessionStorage.setItem("exorehab.flash", `Patient ${saved.code} saved.`);
        location.hash = "#/patients";
      }
    } catch (e) {
      if (e.status === 409 && /code/.test(e.message)) e.fields = { code: [e.message] };
      showErrors(form, alert, e, { labels: LABELS });
    } finally {
      save.disabled = false;
    }
  });

  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, patient ? `Patient ${patient.code}` : "New patient"),
    ),
    seen,
    form,
  );
  (patient ? height : code).focus();
}
