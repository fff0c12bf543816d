// #/history/{id}: one past session: when it ran, outcome, the clinical record (notes,
// pain before and after, fatigue, sign-off: PATCH /sessions/{id}), metrics, plots from
// its telemetry, CSV export (an authorised download) and the printable report.

import { ApiError, download, patch } from "../api.js";
import { BORG_CR10, datesList, signedOffWords } from "../clinical.js";
import { loadClinicZone } from "../dates.js";
import { clear, clearErrors, field, h, options, pageTitle, showErrors } from "../dom.js";
import { describePlan, metricsTable, recordPage, recordPlots, summary } from "../record.js";
import { timelineList } from "../timeline.js";

export async function render(main, params) {
  const id = Number(params.id);
  const record = await recordPage(main, id, `Session ${id}`);
  if (record === null) return;
  await loadClinicZone();
  const { session, patient, names, events, telemetry, telemetryError } = record;
  const code = patient ? patient.code : `#${session.patient_id}`;
  pageTitle(`Session ${id} · ${code}`);
  const note = h("p", { class: "saved", role: "status" });
  const exportButton = h("button", { type: "button", class: "secondary", disabled: !telemetry }, "Export CSV");
  exportButton.addEventListener("click", async () => {
    exportButton.disabled = true;
    note.textContent = "Preparing the CSV…";
    try {
      const name = await download(`/sessions/${id}/telemetry?format=csv`, `session-${id}-telemetry.csv`);
      note.textContent = `Downloaded ${name}.`;
    } catch (e) {
      note.textContent = `Could not export: ${e.message}`;
    } finally {
      exportButton.disabled = false;
    }
  });
  const plots = h("section", { class: "record", "aria-label": "Telemetry plots" });
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, `Session ${id} · patient ${code}`),
      h(
        "div",
        { class: "actions" },
        exportButton,
        h("a", { class: "button secondary", href: `#/history/${id}/report` }, "Printable report"),
        session.live ? h("a", { class: "button", href: `#/sessions/${id}` }, "Live view") : null,
      ),
    ),
    note,
    h("p", { class: "facts plan-text" }, `Plan: ${describePlan(session, names)}`),
    datesList(session),
    summary(record),
    h("h2", { id: "record-h" }, "Clinical record"),
    recordForm(session),
    h("h2", {}, "Metrics"),
    metricsTable(record.metrics),
    h("h2", { id: "events-h" }, "Events"),
    timelineList(events),
    h("h2", {}, "Telemetry"),
    telemetry
      ? h(
          "p",
          { class: "hint" },
          `${telemetry.rows} samples at 100 Hz${telemetry.step > 1 ? ` (every ${telemetry.step}th plotted)` : ""}. Vertical lines mark the events (red: safety stops). Drag across a plot to zoom; double-click to reset.`,
        )
      : h("p", { class: "empty" }, telemetryError || "No telemetry."),
    plots,
  );
  const destroy = recordPlots(plots, telemetry, { events });
  window.exorehab.plotUpdates += 1;
  return destroy;
}

const ENDED = new Set(["completed", "stopped", "faulted", "aborted"]);
const LABELS = {
  notes: "Session notes",
  pain_before: "Pain before",
  pain_after: "Pain after",
  fatigue: "Fatigue",
  signed_off: "Sign-off",
};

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
    [["", "Not recorded"], ...BORG_CR10.map(([v, words]) => [String(v), words ? `${v}: ${words}` : String(v)])],
  );
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { class: "saved", role: "status" });
  const save = h("button", { type: "submit" }, "Save record");
  const signOff = h("button", { type: "button", class: "secondary" }, "Sign off");
  const signed = h("p", { class: "facts", id: "sign-off" });
  const form = h(
    "form",
    { class: "record-form", novalidate: true, "aria-labelledby": "record-h" },
    field("Session notes", notes, { field: "notes", hint: "No names or other identifying details." }).wrap,
    h(
      "div",
      { class: "grid" },
      field("Pain before (0–10)", before, { field: "pain_before", hint: "Visual analogue scale: 0 no pain, 10 worst." }).wrap,
      field("Pain after (0–10)", after, { field: "pain_after", hint: "Once the session has ended." }).wrap,
      field("Fatigue (Borg CR10)", fatigue, { field: "fatigue", hint: "Once the session has ended." }).wrap,
    ),
    alert,
    status,
    signed,
    h(
      "div",
      { class: "actions" },
      save,
      signOff,
      h("span", { class: "hint" }, "Signing off makes the record final: it cannot be changed afterwards."),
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
      ? `${signedOffWords(s)}. The record is final.`
      : ended
        ? "Not signed off yet."
        : "Pain after, fatigue and the sign-off can be recorded once the session has ended.";
  }

  function collect() {
    const body = { notes: notes.value };
    const fields = {};
    const score = (name, input) => {
      const text = input.value.trim().replace(",", ".");
      if (!text) return (body[name] = null);
      const v = Number(text);
      if (!Number.isFinite(v)) fields[name] = ["must be a number from 0 to 10"];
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
      showErrors(form, alert, new ApiError(0, "Please check the record.", fields), { labels: LABELS });
      return;
    }
    clearErrors(form, alert);
    save.disabled = signOff.disabled = true;
    try {
      show(await patch(`/sessions/${session.id}`, { ...body, ...extra }));
      status.textContent = done;
    } catch (e) {
      showErrors(form, alert, e, { labels: LABELS });
      show(session);
    }
  }

  form.addEventListener("submit", (event) => {
    event.preventDefault();
    send({}, "Record saved.");
  });
  signOff.addEventListener("click", () => send({ signed_off: true }, "Record saved and signed off."));
  show(session);
  return form;
}
