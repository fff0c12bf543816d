// #/history/{id}: one past session: outcome, metrics, plots from its telemetry,
// CSV export (an authorised download) and the printable report.

import { download } from "../api.js";
import { clear, h, pageTitle } from "../dom.js";
import { describePlan, metricsTable, recordPage, recordPlots, summary } from "../record.js";
import { timelineList } from "../timeline.js";

export async function render(main, params) {
  const id = Number(params.id);
  const record = await recordPage(main, id, `Session ${id}`);
  if (record === null) return;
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
    summary(record),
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
