// #/history/{id}/report: a printable report of one session (print CSS hides the
// navigation; plots are sized to the page).

import { currentUser } from "../api.js";
import { clear, h } from "../dom.js";
import { describePlan, metricsTable, recordPage, recordPlots, summary } from "../record.js";
import { timelineList } from "../timeline.js";

export async function render(main, params) {
  const id = Number(params.id);
  const record = await recordPage(main, id, `Report, session ${id}`);
  if (record === null) return;
  const { session, patient, names, events, telemetry, telemetryError } = record;
  const code = patient ? patient.code : `#${session.patient_id}`;
  const user = currentUser();
  const printed = new Date().toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
  const print = h("button", { type: "button" }, "Print");
  print.addEventListener("click", () => window.print());
  const plots = h("section", { class: "record", "aria-label": "Telemetry plots" });
  const patientFacts = patient
    ? `Patient ${patient.code} · ${patient.arm_side} arm · ${patient.height_m} m, ${patient.mass_kg} kg · MAS ${patient.mas_level}`
    : `Patient ${code}`;
  clear(
    main,
    h(
      "article",
      { class: "report" },
      h(
        "div",
        { class: "no-print actions" },
        print,
        h("a", { class: "button secondary", href: `#/history/${id}` }, "Back to the session"),
      ),
      h("h1", {}, `Session report: session ${id}`),
      h("p", { class: "facts" }, patientFacts),
      h("p", { class: "facts" }, `Printed ${printed}${user ? ` by ${user.username}` : ""} · exorehab`),
      h("p", { class: "facts plan-text" }, `Plan: ${describePlan(session, names)}`),
      summary(record),
      h("h2", {}, "Metrics"),
      metricsTable(record.metrics),
      h("h2", {}, "Events"),
      timelineList(events),
      h("h2", {}, "Telemetry"),
      telemetry
        ? h("p", { class: "hint" }, "Vertical lines mark the events (red: safety stops).")
        : h("p", { class: "empty" }, telemetryError || "No telemetry."),
      plots,
      patient && patient.notes ? h("section", {}, h("h2", {}, "Notes"), h("p", { class: "notes" }, patient.notes)) : null,
    ),
  );
  document.body.classList.add("printing-report");
  const destroy = recordPlots(plots, telemetry, { height: 130, events });
  return () => {
    document.body.classList.remove("printing-report");
    destroy();
  };
}
