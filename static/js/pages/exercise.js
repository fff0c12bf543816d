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
import { t } from "../i18n.js";
import { linesOptions, makePlot } from "../plots.js";
import { mount3d } from "../view3d.js";
import { JOINT_WORDS } from "../words.js";

export async function render(main, params) {
  pageTitle(t("exercises.detail.title"));
  clear(main, h("p", { class: "loading" }, t("exercises.detail.loading")));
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
    h("caption", {}, t("exercises.detail.peakCaption")),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        h("th", { scope: "col" }, t("exercises.detail.col.joint")),
        h("th", { scope: "col", class: "num" }, t("exercises.detail.col.speed")),
        h("th", { scope: "col", class: "num" }, t("exercises.detail.col.acceleration")),
        h("th", { scope: "col", class: "num" }, t("exercises.detail.col.torque")),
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
        ? h("a", { class: "button secondary", href: `#/exercises/new?from=${encodeURIComponent(x.id)}`, id: "edit-copy" }, t("exercises.detail.editCopy"))
        : null,
      h("a", { class: "button secondary", href: "#/exercises" }, t("exercises.back")),
    ),
    h("p", { class: "lede" }, x.description),
    h(
      "p",
      { class: "facts" },
      t("exercises.detail.facts", {
        kind: t(x.kind === "builtin" ? "exercises.detail.builtin" : "exercises.detail.custom"),
        s: num(x.duration_s, 1),
        repeat: t(x.repeatable ? "exercises.detail.repeatable" : "exercises.detail.singlePass"),
      }),
    ),
    h(
      "div",
      { class: "two-col" },
      h(
        "section",
        { "aria-labelledby": "ref-h" },
        h("h2", { id: "ref-h" }, t("exercises.detail.reference")),
        plotBox,
      ),
      h("section", { "aria-labelledby": "v3d-h" }, h("h2", { id: "v3d-h" }, t("exercises.detail.preview3d")), viewerBox),
    ),
    figures,
    checkForm(x),
  );
  const data = [x.preview.t, ...JOINT_SHORT.map((_, j) => x.preview.q.map((row) => row[j] * DEG))];
  const chart = makePlot(
    plotBox,
    linesOptions({
      title: t("exercises.detail.plotTitle"),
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
  const parts = changed.map((f) =>
    t("exercises.fit.joint", {
      joint: JOINT_WORDS[f.joint - 1],
      from0: num(f.from_deg[0], 0),
      from1: num(f.from_deg[1], 0),
      to0: num(f.to_deg[0], 0),
      to1: num(f.to_deg[1], 0),
    }),
  );
  if (fit.time_scale > 1.0005) parts.push(t("exercises.fit.slower", { x: num(fit.time_scale, 2) }));
  return parts.length ? `${parts.join("; ")}.` : t("exercises.fit.nothing");
}

// After a failed check: make a copy scaled into the patient's range (POST …/fit), the
// original untouched, and open it.
function fitButton(x, patientId, out) {
  const button = h("button", { type: "button", id: "fit-exercise" }, t("exercises.fit.button"));
  button.addEventListener("click", async () => {
    button.disabled = true;
    try {
      const r = await post(`/exercises/${encodeURIComponent(x.id)}/fit?patient_id=${encodeURIComponent(patientId)}`);
      clear(
        out,
        h(
          "p",
          { class: r.validation.ok ? "ok" : "alert", id: "fit-result" },
          `${t("exercises.fit.saved", { name: r.exercise.name, changes: fitWords(r) })} `,
          `${t(r.validation.ok ? "exercises.fit.fits" : "exercises.fit.stillNot")} `,
          h("a", { href: `#/exercises/${encodeURIComponent(r.exercise.id)}`, id: "fit-open" }, t("exercises.openIt")),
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
  const button = h("button", { type: "submit" }, t("exercises.check.button"));
  const form = h(
    "form",
    { class: "check", novalidate: true },
    h("h2", {}, t("exercises.check.title")),
    h(
      "div",
      { class: "grid" },
      field(t("exercises.check.patient"), patient).wrap,
      field(t("exercises.check.speed"), speed, { hint: t("exercises.check.speedHint") }).wrap,
      field(t("exercises.check.repetitions"), reps).wrap,
    ),
    h("div", { class: "actions" }, button),
    out,
  );
  getAll("/patients")
    .then((list) => {
      if (!list.length) {
        patient.append(h("option", { value: "" }, t("exercises.check.noPatients")));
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
    clear(out, t("exercises.check.checking"));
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
            ? t("exercises.check.fits", {
                s: num(r.duration_s, 1),
                torque: num(Math.max(...r.peak_torque_nm.map(Math.abs)), 1),
              })
            : t("exercises.check.fitsNot", { n: r.violations.length }),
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
