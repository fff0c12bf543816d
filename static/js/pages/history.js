// #/history: every session (newest first), with when it ran (the clinic's time zone),
// its patient, plan, outcome and whether its record is signed off.

import { getAll } from "../api.js";
import { dateTime, loadClinicZone } from "../dates.js";
import { clear, failure, field, h, options, pageTitle } from "../dom.js";
import { stateWord } from "../clinical.js";
import { has, t } from "../i18n.js";

const LIVE = new Set(["armed", "running", "paused"]);

// A session's mode in one word ("passive"); the server's value if the catalogue does
// not know it.
function modeWord(mode) {
  return has(`patients.progress.mode.${mode}`) ? t(`patients.progress.mode.${mode}`) : mode;
}

export async function render(main, _params, query) {
  pageTitle(t("history.title"));
  clear(main, h("h1", {}, t("history.title")), h("p", { class: "loading" }, t("history.loading")));
  let sessions;
  let patients;
  try {
    [sessions, patients] = await Promise.all([getAll("/sessions"), getAll("/patients"), loadClinicZone()]);
  } catch (e) {
    failure(main, e);
    return;
  }
  const codes = new Map(patients.map((p) => [p.id, p.code]));
  const filter = options(
    h("select", { name: "patient" }),
    [["", t("history.allPatients")], ...patients.map((p) => [String(p.id), p.code])],
    query.get("patient") || "",
  );
  const body = h("tbody");
  const count = h("p", { class: "hint", role: "status" });

  function fill() {
    const chosen = filter.value ? Number(filter.value) : null;
    const shown = sessions.filter((s) => chosen === null || s.patient_id === chosen);
    clear(
      body,
      shown.map((s) => {
        const live = LIVE.has(s.state);
        return h(
          "tr",
          {},
          h(
            "th",
            { scope: "row" },
            h("a", { href: live ? `#/sessions/${s.id}` : `#/history/${s.id}` }, t("patients.progress.session", { id: s.id })),
          ),
          h("td", { class: "when" }, when(s)),
          h("td", {}, codes.get(s.patient_id) || `#${s.patient_id}`),
          h("td", {}, modeWord(s.mode)),
          h("td", {}, s.controller),
          h("td", {}, s.exercises.map((x) => `${x.exercise_id} × ${x.repetitions}`).join(", ")),
          h("td", {}, h("span", { class: `badge state-${s.state}` }, stateWord(s.state))),
          h("td", { class: "fault-cell" }, s.fault || ""),
          h("td", {}, s.signed_off_at ? t("history.signedOffBy", { user: s.signed_off_by }) : ""),
          h(
            "td",
            { class: "row-actions" },
            live
              ? h("a", { href: `#/sessions/${s.id}` }, t("history.liveView"))
              : h("a", { href: `#/history/${s.id}/report`, "aria-label": t("history.reportOf", { id: s.id }) }, t("history.report")),
          ),
        );
      }),
    );
    count.textContent = t("patients.progress.count", { n: shown.length });
  }
  filter.addEventListener("change", fill);
  fill();
  clear(
    main,
    h("h1", {}, t("history.title")),
    sessions.length
      ? h("div", { class: "toolbar" }, field(t("history.showOf"), filter).wrap, count)
      : h("p", { class: "empty" }, t("history.none"), h("a", { href: "#/sessions/new" }, t("history.planFirst")), "."),
    sessions.length
      ? h(
          "div",
          { class: "table-wrap" },
          h(
            "table",
            { class: "list" },
            h("caption", { class: "visually-hidden" }, t("patients.form.sessions")),
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                [
                  t("patients.progress.col.session"),
                  t("patients.progress.col.date"),
                  t("history.col.patient"),
                  t("patients.progress.col.mode"),
                  t("history.col.controller"),
                  t("history.col.plan"),
                  t("history.col.state"),
                  t("history.col.fault"),
                  t("history.col.record"),
                ].map((text) => h("th", { scope: "col" }, text)),
                h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, t("patients.col.actions"))),
              ),
            ),
            body,
          ),
        )
      : null,
  );
}

// When it ran (or, never started, when it was planned).
function when(s) {
  const at = s.started_at || s.created_at;
  const el = h("time", { datetime: at }, dateTime(at));
  return s.started_at ? el : h("span", {}, t("history.planned"), el);
}
