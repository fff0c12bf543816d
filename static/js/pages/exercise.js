// #/exercises/{id}: one exercise: θd(t) per joint (from the API's preview), its peak
// figures, the 3D preview, and a check against one patient's limits.

import { get, getAll, post, token } from "../api.js";
import {
  clear,
  DEG,
  failure,
  field,
  h,
  JOINT_COLOURS,
  JOINT_SHORT,
  JOINTS,
  num,
  options,
  pageTitle,
} from "../dom.js";
import { linesOptions, makePlot } from "../plots.js";
import { mount3d } from "../view3d.js";
import { JOINT_WORDS } from "../words.js";

export async function render(main, params) {
  pageTitle("Exercise");
  clear(main, h("p", { class: "loading" }, "Loading the exercise…"));
  let x;
  try {
    x = await get(`/exercises/${encodeURIComponent(params.id)}`);
  } catch (e) {
    failure(main, e);
    return;
  }
  pageTitle(x.name);
  const plotBox = h("div", { class: "plot-box plot-lg", id: "preview-plot" });
  const viewerBox = h("div", { class: "viewer-box", id: "viewer-box" });
  const figures = h(
    "table",
    { class: "figures" },
    h("caption", {}, "Peak figures at speed 1 (robot alone)"),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        h("th", { scope: "col" }, "Joint"),
        h("th", { scope: "col", class: "num" }, "Speed (°/s)"),
        h("th", { scope: "col", class: "num" }, "Acceleration (°/s²)"),
        h("th", { scope: "col", class: "num" }, "Torque (N·m)"),
      ),
    ),
    h(
      "tbody",
      {},
      JOINTS.map((name, i) =>
        h(
          "tr",
          {},
          h("th", { scope: "row" }, name),
          h("td", { class: "num" }, num(x.peak_speed_rad_s[i] * DEG, 1)),
          h("td", { class: "num" }, num(x.peak_acceleration_rad_s2[i] * DEG, 1)),
          h("td", { class: "num" }, num(x.peak_torque_nm[i], 2)),
        ),
      ),
    ),
  );
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, x.name),
      x.kind === "custom"
        ? h("a", { class: "button secondary", href: `#/exercises/new?from=${encodeURIComponent(x.id)}`, id: "edit-copy" }, "Edit a copy")
        : null,
      h("a", { class: "button secondary", href: "#/exercises" }, "Back to the library"),
    ),
    h("p", { class: "lede" }, x.description),
    h(
      "p",
      { class: "facts" },
      `${x.kind === "builtin" ? "Library exercise" : "Custom exercise"} · one repetition ${num(
        x.duration_s,
        1,
      )} s at speed 1 · ${x.repeatable ? "repeatable" : "single pass only"}`,
    ),
    h(
      "div",
      { class: "two-col" },
      h(
        "section",
        { "aria-labelledby": "ref-h" },
        h("h2", { id: "ref-h" }, "Reference θd(t) per joint"),
        plotBox,
      ),
      h("section", { "aria-labelledby": "v3d-h" }, h("h2", { id: "v3d-h" }, "3D preview"), viewerBox),
    ),
    figures,
    checkForm(x),
  );
  const t = x.preview.t;
  const data = [t, ...JOINT_SHORT.map((_, j) => x.preview.q.map((row) => row[j] * DEG))];
  const chart = makePlot(
    plotBox,
    linesOptions({
      title: "θd (degrees) against time",
      labels: JOINT_SHORT,
      colours: JOINT_COLOURS,
      unit: "°",
      height: 260,
    }),
    data,
  );
  // a refreshed token (api.js): the 3D view's token is the old one's age, so a new one
  const mount = () => mount3d(viewerBox, "exercise", x.id, token());
  mount();
  document.addEventListener("exorehab:token", mount);
  return () => {
    chart.destroy();
    document.removeEventListener("exorehab:token", mount);
  };
}

// What a fitted copy changed, in words: the joints whose range was scaled and how
// much slower it plays ("Elbow: 10° to 100° becomes 11° to 94°").
function fitWords(fit) {
  const changed = fit.joints.filter((f) => f.scale < 0.9995 || f.from_deg[0] !== f.to_deg[0]);
  const parts = changed.map(
    (f) =>
      `${JOINT_WORDS[f.joint - 1]}: ${num(f.from_deg[0], 0)}° to ${num(f.from_deg[1], 0)}° becomes ${num(
        f.to_deg[0],
        0,
      )}° to ${num(f.to_deg[1], 0)}°`,
  );
  if (fit.time_scale > 1.0005) parts.push(`it plays ${num(fit.time_scale, 2)} times slower`);
  return parts.length ? `${parts.join("; ")}.` : "Nothing needed changing.";
}

// After a failed check: make a copy scaled into the patient's range (POST …/fit), the
// original untouched, and open it.
function fitButton(x, patientId, out) {
  const button = h("button", { type: "button", id: "fit-exercise" }, "Make a copy that fits this patient");
  button.addEventListener("click", async () => {
    button.disabled = true;
    try {
      const r = await post(`/exercises/${encodeURIComponent(x.id)}/fit?patient_id=${encodeURIComponent(patientId)}`);
      clear(
        out,
        h(
          "p",
          { class: r.validation.ok ? "ok" : "alert", id: "fit-result" },
          `Saved “${r.exercise.name}”. ${fitWords(r)} `,
          r.validation.ok ? "It fits this patient. " : "It still does not fit this patient. ",
          h("a", { href: `#/exercises/${encodeURIComponent(r.exercise.id)}`, id: "fit-open" }, "Open it"),
        ),
      );
    } catch (e) {
      clear(out, h("p", { class: "alert" }, e.message));
    }
  });
  return h("div", { class: "actions" }, button);
}

function checkForm(x) {
  const patient = h("select", { name: "patient" });
  const speed = h("input", { name: "speed", type: "text", inputmode: "decimal", value: "1" });
  const reps = h("input", {
    name: "repetitions",
    type: "number",
    min: "1",
    max: "100",
    step: "1",
    value: "1",
    disabled: !x.repeatable,
  });
  const out = h("div", { class: "check-result", role: "status" });
  const button = h("button", { type: "submit" }, "Check for this patient");
  const form = h(
    "form",
    { class: "check", novalidate: true },
    h("h2", {}, "Check against a patient"),
    h(
      "div",
      { class: "grid" },
      field("Patient", patient).wrap,
      field("Speed", speed, { hint: "1 = as designed; 2 plays twice as fast (max 4)." }).wrap,
      field("Repetitions", reps).wrap,
    ),
    h("div", { class: "actions" }, button),
    out,
  );
  getAll("/patients")
    .then((list) => {
      if (!list.length) {
        patient.append(h("option", { value: "" }, "No patients yet"));
        button.disabled = true;
      }
      options(
        patient,
        list.map((p) => [String(p.id), p.code]),
      );
    })
    .catch((e) => clear(out, h("p", { class: "alert" }, e.message)));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    if (!patient.value) return;
    button.disabled = true;
    clear(out, "Checking…");
    const qs = new URLSearchParams({
      patient_id: patient.value,
      speed: speed.value.trim().replace(",", ".") || "1",
      repetitions: reps.value || "1",
    });
    try {
      const r = await post(`/exercises/${encodeURIComponent(x.id)}/validate?${qs}`);
      clear(
        out,
        h(
          "p",
          { class: r.ok ? "ok" : "alert" },
          r.ok
            ? `Fits this patient: ${num(r.duration_s, 1)} s in all, peak torque ${num(
                Math.max(...r.peak_torque_nm.map(Math.abs)),
                1,
              )} N·m.`
            : `Does not fit this patient (${r.violations.length} problem${r.violations.length === 1 ? "" : "s"}):`,
        ),
        r.ok ? null : h("ul", {}, r.violations.map((v) => h("li", {}, v.message))),
        r.ok ? null : fitButton(x, patient.value, out),
      );
    } catch (e) {
      clear(out, h("p", { class: "alert" }, e.message));
    } finally {
      button.disabled = false;
    }
  });
  return form;
}
