// #/patients?q=…&sort=…: the therapist's patients (pseudonymous codes), searched by code
// or diagnosis and sorted on the server (GET /patients?q=&sort=), with the date of
// each one's last session and links to edit, to plan a session and to the progress.

import { getAll } from "../api.js";
import { date, loadClinicZone } from "../dates.js";
import { clear, failure, field, h, JOINT_SHORT, options, pageTitle, takeFlash } from "../dom.js";

const SORTS = [
  ["created", "Oldest first"],
  ["-created", "Newest first"],
  ["code", "Code A–Z"],
  ["-code", "Code Z–A"],
  ["-last_session", "Last session, most recent first"],
  ["last_session", "Last session, longest ago first"],
];
const SIDES = { left: "Left", right: "Right", both: "Both" };
const SEARCH_DELAY_MS = 250;

export async function render(main, _params, query) {
  pageTitle("Patients");
  const flash = takeFlash();
  const search = h("input", {
    type: "search",
    name: "q",
    autocomplete: "off",
    maxlength: "100",
    value: query.get("q") || "",
  });
  const chosen = SORTS.some(([v]) => v === query.get("sort")) ? query.get("sort") : "created";
  const sort = options(h("select", { name: "sort" }), SORTS, chosen);
  const count = h("p", { class: "hint", role: "status" });
  const list = h("div", { class: "patients-list" }, h("p", { class: "loading" }, "Loading the patients…"));
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, "Patients"),
      h("a", { class: "button", href: "#/patients/new" }, "New patient"),
    ),
    h("p", { class: "saved", role: "status" }, flash || ""),
    h(
      "div",
      { class: "toolbar" },
      field("Search patients", search, { hint: "Part of the code or of the diagnosis." }).wrap,
      field("Sort by", sort).wrap,
      count,
    ),
    list,
  );
  await loadClinicZone();

  let asked = 0;
  async function fill() {
    const mine = ++asked;
    const q = search.value.trim();
    const params = new URLSearchParams();
    if (q) params.set("q", q);
    if (sort.value !== "created") params.set("sort", sort.value);
    const qs = params.toString();
    // kept in the address (back/forward, reload) without re-rendering the page — only
    // while this page is the one shown: a search answered after the user has moved on
    // (e.g. to a live session) must not take the address back to the patients
    if (location.hash.replace(/^#/, "").split("?")[0] === "/patients") {
      history.replaceState(null, "", `#/patients${qs ? `?${qs}` : ""}`);
    }
    let patients;
    try {
      patients = await getAll(`/patients?${new URLSearchParams({ q, sort: sort.value })}`);
    } catch (e) {
      if (mine === asked) failure(list, e);
      return;
    }
    if (mine !== asked) return; // a newer search is on its way
    count.textContent = q
      ? `${patients.length} patient${patients.length === 1 ? "" : "s"} match “${q}”`
      : `${patients.length} patient${patients.length === 1 ? "" : "s"}`;
    if (!patients.length) {
      clear(
        list,
        q
          ? h("p", { class: "empty" }, `No patient's code or diagnosis contains “${q}”.`)
          : h("p", { class: "empty" }, "No patients yet. ", h("a", { href: "#/patients/new" }, "Add the first patient"), "."),
      );
      return;
    }
    clear(list, table(patients));
  }

  let timer = null;
  search.addEventListener("input", () => {
    clearTimeout(timer);
    timer = setTimeout(fill, SEARCH_DELAY_MS);
  });
  sort.addEventListener("change", fill);
  await fill();
  return () => clearTimeout(timer);
}

function table(patients) {
  const rows = patients.map((p) =>
    h(
      "tr",
      { dataset: { patient: String(p.id) } },
      h("th", { scope: "row", id: `patient-${p.id}` }, h("a", { href: `#/patients/${p.id}` }, p.code)),
      h("td", { class: "diagnosis" }, p.diagnosis || "—"),
      h("td", {}, SIDES[p.affected_side] || "—"),
      h("td", {}, p.arm_side),
      h(
        "td",
        { class: "last-session" },
        p.last_session_at ? h("time", { datetime: p.last_session_at }, date(p.last_session_at)) : "none yet",
      ),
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
        " ",
        h(
          "a",
          { href: `#/patients/${p.id}/progress`, "aria-describedby": `patient-${p.id}` },
          "Progress",
        ),
      ),
    ),
  );
  return h(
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
          h("th", { scope: "col" }, "Diagnosis"),
          h("th", { scope: "col" }, "Affected side"),
          h("th", { scope: "col" }, "Treated arm"),
          h("th", { scope: "col" }, "Last session"),
          h("th", { scope: "col", class: "num" }, "MAS"),
          h("th", { scope: "col" }, "Range of motion (°)"),
          h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, "Actions")),
        ),
      ),
      h("tbody", {}, rows),
    ),
  );
}

function romSummary(p) {
  return JOINT_SHORT.map(
    (j, i) => `${j} ${Math.round(p.rom_lower_deg[i])}…${Math.round(p.rom_upper_deg[i])}`,
  ).join(" · ");
}
