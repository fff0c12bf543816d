// #/patients: the therapist's patients (pseudonymous codes), with links to edit and
// to plan a session.

import { getAll } from "../api.js";
import { clear, failure, h, JOINT_SHORT, num, pageTitle, takeFlash } from "../dom.js";

export async function render(main) {
  pageTitle("Patients");
  const flash = takeFlash();
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, "Patients"),
      h("a", { class: "button", href: "#/patients/new" }, "New patient"),
    ),
    h("p", { class: "saved", role: "status" }, flash || ""),
    h("p", { class: "loading" }, "Loading the patients…"),
  );
  let patients;
  try {
    patients = await getAll("/patients");
  } catch (e) {
    failure(main, e);
    return;
  }
  main.querySelector(".loading").remove();
  if (!patients.length) {
    main.append(
      h(
        "p",
        { class: "empty" },
        "No patients yet. ",
        h("a", { href: "#/patients/new" }, "Add the first patient"),
        ".",
      ),
    );
    return;
  }
  const rows = patients.map((p) =>
    h(
      "tr",
      {},
      h("th", { scope: "row", id: `patient-${p.id}` }, h("a", { href: `#/patients/${p.id}` }, p.code)),
      h("td", {}, p.arm_side),
      h("td", { class: "num" }, num(p.height_m, 2)),
      h("td", { class: "num" }, num(p.mass_kg, 1)),
      h("td", { class: "num" }, String(p.mas_level)),
      h("td", { class: "rom" }, romSummary(p)),
      h(
        "td",
        { class: "row-actions" },
        h(
          "a",
          { href: `#/sessions/new?patient=${p.id}`, "aria-describedby": `patient-${p.id}` },
          "Plan a session",
        ),
      ),
    ),
  );
  main.append(
    h(
      "div",
      { class: "table-wrap" },
      h(
        "table",
        { class: "list" },
        h("caption", { class: "visually-hidden" }, "Patients"),
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            h("th", { scope: "col" }, "Code"),
            h("th", { scope: "col" }, "Arm"),
            h("th", { scope: "col", class: "num" }, "Height (m)"),
            h("th", { scope: "col", class: "num" }, "Mass (kg)"),
            h("th", { scope: "col", class: "num" }, "MAS"),
            h("th", { scope: "col" }, "Range of motion (°)"),
            h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, "Actions")),
          ),
        ),
        h("tbody", {}, rows),
      ),
    ),
  );
}

function romSummary(p) {
  return JOINT_SHORT.map(
    (j, i) => `${j} ${Math.round(p.rom_lower_deg[i])}…${Math.round(p.rom_upper_deg[i])}`,
  ).join(" · ");
}
