// Printable reports (print CSS hides the navigation; plots are sized to the page):
//   #/history/{id}/report                 one session
//   #/patients/{id}/report?from=&to=      a course of therapy: the patient's progress over
//                                         a date range (the clinic's days; pages/progress.js)
// Every date and time is the clinic's (dates.js).

import { currentUser } from "../api.js";
import { datesList, scoresList } from "../clinical.js";
import { dateTime, loadClinicZone } from "../dates.js";
import { clear, h } from "../dom.js";
import { describePlan, metricsTable, recordPage, recordPlots, summary } from "../record.js";
import { timelineList } from "../timeline.js";
import { coursePage, rangeForm, rangeWords, sessionsTable, trendPlots } from "./progress.js";

function printedLine() {
  const user = currentUser();
  return `Printed ${dateTime(new Date().toISOString())}${user ? ` by ${user.username}` : ""} · exorehab`;
}

function patientLine(patient) {
  return [
    `Patient ${patient.code}`,
    patient.diagnosis || null,
    patient.affected_side ? `affected side: ${patient.affected_side}` : null,
    `${patient.arm_side} arm`,
    `${patient.height_m} m, ${patient.mass_kg} kg`,
    `MAS ${patient.mas_level}`,
  ]
    .filter(Boolean)
    .join(" · ");
}

function printing(destroy) {
  document.body.classList.add("printing-report");
  return () => {
    document.body.classList.remove("printing-report");
    destroy();
  };
}

function printButton() {
  const print = h("button", { type: "button" }, "Print");
  print.addEventListener("click", () => window.print());
  return print;
}

export async function render(main, params, query) {
  if (params.patient !== undefined) return renderCourse(main, Number(params.patient), query);
  const id = Number(params.id);
  const record = await recordPage(main, id, `Report, session ${id}`);
  if (record === null) return;
  await loadClinicZone();
  const { session, patient, names, events, telemetry, telemetryError } = record;
  const code = patient ? patient.code : `#${session.patient_id}`;
  const print = printButton();
  const plots = h("section", { class: "record", "aria-label": "Telemetry plots" });
  const patientFacts = patient ? patientLine(patient) : `Patient ${code}`;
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
      h("p", { class: "facts" }, printedLine()),
      h("p", { class: "facts plan-text" }, `Plan: ${describePlan(session, names)}`),
      datesList(session),
      summary(record),
      h("h2", {}, "Clinical record"),
      scoresList(session),
      session.notes ? h("p", { class: "notes session-notes" }, session.notes) : null,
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
  return printing(recordPlots(plots, telemetry, { height: 130, events }));
}

// The course report: the patient, the period, the trends and every session of it.
async function renderCourse(main, id, query) {
  const page = await coursePage(main, id, query, { title: "Course report", loading: "Loading the course…" });
  if (page === null) return;
  const { from, to, qs, course, patient } = page;
  const sessions = course.sessions;
  const plots = h("section", { class: "progress-plots", "aria-label": "Trend plots" });
  clear(
    main,
    h(
      "article",
      { class: "report course-report" },
      h(
        "div",
        { class: "no-print actions" },
        printButton(),
        h("a", { class: "button secondary", href: `#/patients/${id}/progress${qs ? `?${qs}` : ""}` }, "Back to the progress"),
      ),
      rangeForm(`#/patients/${id}/report`, from, to, "Change the period"),
      h("h1", {}, `Course report: patient ${patient.code}`),
      h("p", { class: "facts" }, patientLine(patient)),
      h(
        "p",
        { class: "facts", id: "course-range" },
        `${rangeWords(from, to)} · ${sessions.length} session${sessions.length === 1 ? "" : "s"} · dates in ${course.time_zone}`,
      ),
      h("p", { class: "facts" }, printedLine()),
      sessions.length
        ? [h("h2", {}, "Trends"), plots, h("h2", {}, "Sessions"), sessionsTable(sessions, { notes: true })]
        : h("p", { class: "empty" }, "No session of this patient started in this period."),
      patient.notes ? h("section", {}, h("h2", {}, "Notes"), h("p", { class: "notes" }, patient.notes)) : null,
    ),
  );
  return printing(trendPlots(plots, sessions, { height: 150 }));
}
