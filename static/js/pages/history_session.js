// #/history/{id}: one past session: when it ran, outcome, the clinical record (notes,
// pain before and after, fatigue, sign-off: PATCH /sessions/{id}), metrics, plots from
// its telemetry, CSV export (an authorised download) and the printable report.

import { ApiError, download, patch } from "../api.js";
import { BORG_CR10, borgOption, datesList, signedOffWords } from "../clinical.js";
import { loadClinicZone } from "../dates.js";
import { clear, clearErrors, field, h, options, pageTitle, showErrors } from "../dom.js";
import { t } from "../i18n.js";
import { describePlan, metricsTable, recordPage, recordPlots, summary } from "../record.js";
import { timelineList } from "../timeline.js";

export async function render(main, params) {
  const id = Number(params.id);
  const record = await recordPage(main, id, t("patients.progress.session", { id }));
  if (record === null) return;
  await loadClinicZone();
  const { session, patient, names, events, telemetry, telemetryError } = record;
  const code = patient ? patient.code : `#${session.patient_id}`;
  pageTitle(t("history.pageTitle", { id, code }));
  const note = h("p", { class: "saved", role: "status" });
  const exportButton = h("button", { type: "button", class: "secondary", disabled: !telemetry }, t("history.exportCsv"));
  exportButton.addEventListener("click", async () => {
    exportButton.disabled = true;
    note.textContent = t("history.preparing");
    try {
      const name = await download(`/sessions/${id}/telemetry?format=csv`, `session-${id}-telemetry.csv`);
      note.textContent = t("history.downloaded", { name });
    } catch (e) {
      note.textContent = t("history.exportFailed", { message: e.message });
    } finally {
      exportButton.disabled = false;
    }
  });
  const plots = h("section", { class: "record", "aria-label": t("history.telemetryPlots") });
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, t("history.heading", { id, code })),
      h(
        "div",
        { class: "actions" },
        exportButton,
        h("a", { class: "button secondary", href: `#/history/${id}/report` }, t("history.printable")),
        session.live ? h("a", { class: "button", href: `#/sessions/${id}` }, t("history.liveView")) : null,
      ),
    ),
    note,
    h("p", { class: "facts plan-text" }, t("history.plan", { plan: describePlan(session, names) })),
    datesList(session),
    summary(record),
    h("h2", { id: "record-h" }, t("history.clinicalRecord")),
    recordForm(session),
    h("h2", {}, t("history.metrics")),
    metricsTable(record.metrics),
    h("h2", { id: "events-h" }, t("history.events")),
    timelineList(events),
    h("h2", {}, t("history.telemetry")),
    telemetry
      ? h(
          "p",
          { class: "hint" },
          t(telemetry.step > 1 ? "history.samplesThinned" : "history.samples", { n: telemetry.rows, step: telemetry.step }),
        )
      : h("p", { class: "empty" }, telemetryError || t("history.noTelemetry")),
    plots,
  );
  const destroy = recordPlots(plots, telemetry, { events });
  window.exorehab.plotUpdates += 1;
  return destroy;
}

const ENDED = new Set(["completed", "stopped", "faulted", "aborted"]);
const LABELS = () => ({
  notes: t("history.label.notes"),
  pain_before: t("patients.progress.painBefore"),
  pain_after: t("patients.progress.painAfter"),
  fatigue: t("patients.progress.fatigue"),
  signed_off: t("history.label.signOff"),
});

function scoreInput(name) {
  return h("input", { name, type: "text", inputmode: "decimal", autocomplete: "off", class: "score" });
}

// The record's form: notes and pain before at any time; pain after, fatigue and the
// sign-off once the session has ended; nothing once it is signed off (the server says
// the same with a 409, shown here in words).
function recordForm(session) {
  const notes = h("textarea", { name: "session_notes", rows: "3", maxlength: "4000" });
  const before = scoreInput("pain_before");
  const after = scoreInput("pain_after");
  const fatigue = options(
    h("select", { name: "fatigue" }),
    [["", t("patients.form.notRecorded")], ...BORG_CR10.map(([v]) => [String(v), borgOption(v)])],
  );
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { class: "saved", role: "status" });
  const save = h("button", { type: "submit" }, t("history.save"));
  const signOff = h("button", { type: "button", class: "secondary" }, t("history.signOff"));
  const signed = h("p", { class: "facts", id: "sign-off" });
  const form = h(
    "form",
    { class: "record-form", novalidate: true, "aria-labelledby": "record-h" },
    field(t("history.label.notes"), notes, { field: "notes", hint: t("patients.form.notesHint") }).wrap,
    h(
      "div",
      { class: "grid" },
      field(t("history.painBefore"), before, { field: "pain_before", hint: t("history.painHint") }).wrap,
      field(t("history.painAfter"), after, { field: "pain_after", hint: t("history.onceEnded") }).wrap,
      field(t("patients.progress.fatigueBorg"), fatigue, { field: "fatigue", hint: t("history.onceEnded") }).wrap,
    ),
    alert,
    status,
    signed,
    h(
      "div",
      { class: "actions" },
      save,
      signOff,
      h("span", { class: "hint" }, t("history.signOffHint")),
    ),
  );

  function show(s) {
    session = s;
    notes.value = s.notes || "";
    before.value = s.pain_before ?? "";
    after.value = s.pain_after ?? "";
    fatigue.value = s.fatigue === null || s.fatigue === undefined ? "" : String(s.fatigue);
    // as the server has it (PATCH /sessions/{id}): stopped is ended, even while its
    // braked control process lingers (a re-arm is still possible until the sign-off)
    const ended = ENDED.has(s.state);
    const final = Boolean(s.signed_off_at);
    for (const el of [notes, before]) el.disabled = final;
    for (const el of [after, fatigue]) el.disabled = final || !ended;
    save.disabled = final;
    signOff.disabled = final || !ended;
    signed.textContent = final
      ? t("history.final", { signed: signedOffWords(s) })
      : ended
        ? t("history.notYet")
        : t("history.afterEnd");
  }

  function collect() {
    const body = { notes: notes.value };
    const fields = {};
    const score = (name, input) => {
      const text = input.value.trim().replace(",", ".");
      if (!text) return (body[name] = null);
      const v = Number(text);
      if (!Number.isFinite(v)) fields[name] = [t("history.err.score")];
      else body[name] = v;
    };
    score("pain_before", before);
    if (!after.disabled) {
      score("pain_after", after);
      body.fatigue = fatigue.value === "" ? null : Number(fatigue.value);
    }
    return { body, fields };
  }

  async function send(extra, done) {
    status.textContent = "";
    const { body, fields } = collect();
    if (Object.keys(fields).length) {
      showErrors(form, alert, new ApiError(0, t("history.err.check"), fields), { labels: LABELS() });
      return;
    }
    clearErrors(form, alert);
    save.disabled = signOff.disabled = true;
    try {
      show(await patch(`/sessions/${session.id}`, { ...body, ...extra }));
      status.textContent = done;
    } catch (e) {
      showErrors(form, alert, e, { labels: LABELS() });
      show(session);
    }
  }

  form.addEventListener("submit", (event) => {
    event.preventDefault();
    send({}, t("history.saved"));
  });
  signOff.addEventListener("click", () => send({ signed_off: true }, t("history.savedSigned")));
  show(session);
  return form;
}
