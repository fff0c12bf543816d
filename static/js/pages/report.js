// Printable reports (print CSS hides the navigation; plots are sized to the page):
//   #/history/{id}/report                 one session
//   #/patients/{id}/report?from=&to=      a course of therapy: the patient's progress over
//                                         a date range (the clinic's days; pages/progress.js)
// Every date and time is the clinic's (dates.js).

import { currentUser } from "../api.js";
import { datesList, scoresList } from "../clinical.js";
import { dateTime, loadClinicZone } from "../dates.js";
import { clear, h } from "../dom.js";
import { t } from "../i18n.js";
import { describePlan, metricsTable, recordPage, recordPlots, summary } from "../record.js";
import { timelineList } from "../timeline.js";
import { sideWord } from "./patients.js";
import { coursePage, rangeForm, rangeWords, sessionsTable, trendPlots } from "./progress.js";

function printedLine() {
  const user = currentUser();
  const when = dateTime(new Date().toISOString());
  return user
    ? t("patients.report.printedBy", { when, user: user.username })
    : t("patients.report.printed", { when });
}

function patientLine(patient) {
  return [
    t("patients.form.title", { code: patient.code }),
    patient.diagnosis || null,
    patient.affected_side ? t("patients.progress.affected", { side: sideWord(patient.affected_side) }) : null,
    t("patients.report.arm", { side: sideWord(patient.arm_side) }),
    t("patients.report.body", { height: patient.height_m, mass: patient.mass_kg }),
    t("patients.report.mas", { mas: patient.mas_level }),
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
  const print = h("button", { type: "button" }, t("common.print"));
  print.addEventListener("click", () => window.print());
  return print;
}

export async function render(main, params, query) {
  if (params.patient !== undefined) return renderCourse(main, Number(params.patient), query);
  const id = Number(params.id);
  const record = await recordPage(main, id, t("history.report.pageTitle", { id }));
  if (record === null) return;
  await loadClinicZone();
  const { session, patient, names, events, telemetry, telemetryError } = record;
  const code = patient ? patient.code : `#${session.patient_id}`;
  const print = printButton();
  const plots = h("section", { class: "record", "aria-label": t("history.telemetryPlots") });
  const patientFacts = patient ? patientLine(patient) : t("patients.form.title", { code });
  clear(
    main,
    h(
      "article",
      { class: "report" },
      h(
        "div",
        { class: "no-print actions" },
        print,
        h("a", { class: "button secondary", href: `#/history/${id}` }, t("history.report.back")),
      ),
      h("h1", {}, t("history.report.title", { id })),
      h("p", { class: "facts" }, patientFacts),
      h("p", { class: "facts" }, printedLine()),
      h("p", { class: "facts plan-text" }, t("history.plan", { plan: describePlan(session, names) })),
      datesList(session),
      summary(record),
      h("h2", {}, t("history.clinicalRecord")),
      scoresList(session),
      session.notes ? h("p", { class: "notes session-notes" }, session.notes) : null,
      h("h2", {}, t("history.metrics")),
      metricsTable(record.metrics),
      h("h2", {}, t("history.events")),
      timelineList(events),
      h("h2", {}, t("history.telemetry")),
      telemetry
        ? h("p", { class: "hint" }, t("history.report.lines"))
        : h("p", { class: "empty" }, telemetryError || t("history.noTelemetry")),
      plots,
      patient && patient.notes
        ? h("section", {}, h("h2", {}, t("patients.progress.col.notes")), h("p", { class: "notes" }, patient.notes))
        : null,
    ),
  );
  return printing(recordPlots(plots, telemetry, { height: 130, events }));
}

// The course report: the patient, the period, the trends and every session of it.
async function renderCourse(main, id, query) {
  const page = await coursePage(main, id, query, { title: t("patients.form.courseReport"), loading: t("patients.report.loading") });
  if (page === null) return;
  const { from, to, qs, course, patient } = page;
  const sessions = course.sessions;
  const plots = h("section", { class: "progress-plots", "aria-label": t("patients.progress.trendPlots") });
  clear(
    main,
    h(
      "article",
      { class: "report course-report" },
      h(
        "div",
        { class: "no-print actions" },
        printButton(),
        h("a", { class: "button secondary", href: `#/patients/${id}/progress${qs ? `?${qs}` : ""}` }, t("patients.report.back")),
      ),
      rangeForm(`#/patients/${id}/report`, from, to, t("patients.report.changePeriod")),
      h("h1", {}, t("patients.report.title", { code: patient.code })),
      h("p", { class: "facts" }, patientLine(patient)),
      h(
        "p",
        { class: "facts", id: "course-range" },
        t("patients.report.rangeLine", { range: rangeWords(from, to), n: sessions.length, zone: course.time_zone }),
      ),
      h("p", { class: "facts" }, printedLine()),
      sessions.length
        ? [
            h("h2", {}, t("patients.progress.trends")),
            plots,
            h("h2", {}, t("patients.form.sessions")),
            sessionsTable(sessions, { notes: true }),
          ]
        : h("p", { class: "empty" }, t("patients.progress.none")),
      patient.notes
        ? h("section", {}, h("h2", {}, t("patients.progress.col.notes")), h("p", { class: "notes" }, patient.notes))
        : null,
    ),
  );
  return printing(trendPlots(plots, sessions, { height: 150 }));
}
