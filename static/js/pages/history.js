// #/history: every session (newest first), with when it ran (the clinic's time zone),
// its patient, plan, outcome and whether its record is signed off.

import { getAll } from "../api.js";
import { dateTime, loadClinicZone } from "../dates.js";
import { clear, failure, field, h, options, pageTitle } from "../dom.js";

const LIVE = new Set(["armed", "running", "paused"]);

export async function render(main, _params, query) {
  pageTitle("History");
  clear(main, h("h1", {}, "History"), h("p", { class: "loading" }, "Loading the sessions…"));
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
    [["", "All patients"], ...patients.map((p) => [String(p.id), p.code])],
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
            h("a", { href: live ? `#/sessions/${s.id}` : `#/history/${s.id}` }, `Session ${s.id}`),
          ),
          h("td", { class: "when" }, when(s)),
          h("td", {}, codes.get(s.patient_id) || `#${s.patient_id}`),
          h("td", {}, s.mode),
          h("td", {}, s.controller),
          h("td", {}, s.exercises.map((x) => `${x.exercise_id} × ${x.repetitions}`).join(", ")),
          h("td", {}, h("span", { class: `badge state-${s.state}` }, s.state)),
          h("td", { class: "fault-cell" }, s.fault || ""),
          h("td", {}, s.signed_off_at ? `Signed off (${s.signed_off_by})` : ""),
          h(
            "td",
            { class: "row-actions" },
            live
              ? h("a", { href: `#/sessions/${s.id}` }, "Live view")
              : h("a", { href: `#/history/${s.id}/report`, "aria-label": `Report of session ${s.id}` }, "Report"),
          ),
        );
      }),
    );
    count.textContent = `${shown.length} session${shown.length === 1 ? "" : "s"}`;
  }
  filter.addEventListener("change", fill);
  fill();
  clear(
    main,
    h("h1", {}, "History"),
    sessions.length
      ? h("div", { class: "toolbar" }, field("Show sessions of", filter).wrap, count)
      : h("p", { class: "empty" }, "No sessions yet. ", h("a", { href: "#/sessions/new" }, "Plan the first one"), "."),
    sessions.length
      ? h(
          "div",
          { class: "table-wrap" },
          h(
            "table",
            { class: "list" },
            h("caption", { class: "visually-hidden" }, "Sessions"),
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                ["Session", "Date", "Patient", "Mode", "Controller", "Plan", "State", "Fault", "Record"].map((t) =>
                  h("th", { scope: "col" }, t),
                ),
                h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, "Actions")),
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
  return s.started_at ? el : h("span", {}, "planned ", el);
}
