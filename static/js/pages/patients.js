// #/patients?q=…&sort=…: the therapist's patients (pseudonymous codes), searched by code
// or diagnosis and sorted on the server (GET /patients?q=&sort=), with the date of
// each one's last session and links to edit, to plan a session and to the progress.

import { getAll } from "../api.js";
import { date, loadClinicZone } from "../dates.js";
import { clear, failure, field, h, JOINT_SHORT, options, pageTitle, takeFlash } from "../dom.js";
import { has, t } from "../i18n.js";

const SORTS = () => [
  ["created", t("patients.sort.oldest")],
  ["-created", t("patients.sort.newest")],
  ["code", t("patients.sort.codeAZ")],
  ["-code", t("patients.sort.codeZA")],
  ["-last_session", t("patients.sort.lastRecent")],
  ["last_session", t("patients.sort.lastLongAgo")],
];

// A side in words: "Left" (the list's column) or "left" (inside a sentence); the
// server's value itself if it is not one the catalogue knows.
export function sideWord(side, { capital = false } = {}) {
  const key = `patients.${capital ? "side" : "sideWord"}.${side}`;
  return has(key) ? t(key) : side;
}
const SEARCH_DELAY_MS = 250;

export async function render(main, _params, query) {
  pageTitle(t("patients.title"));
  const flash = takeFlash();
  const search = h("input", {
    type: "search",
    name: "q",
    autocomplete: "off",
    maxlength: "100",
    value: query.get("q") || "",
  });
  const sorts = SORTS();
  const chosen = sorts.some(([v]) => v === query.get("sort")) ? query.get("sort") : "created";
  const sort = options(h("select", { name: "sort" }), sorts, chosen);
  const count = h("p", { class: "hint", role: "status" });
  const list = h("div", { class: "patients-list" }, h("p", { class: "loading" }, t("patients.loading")));
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, t("patients.title")),
      h("a", { class: "button", href: "#/patients/new" }, t("patients.new")),
    ),
    h("p", { class: "saved", role: "status" }, flash || ""),
    h(
      "div",
      { class: "toolbar" },
      field(t("patients.search"), search, { hint: t("patients.searchHint") }).wrap,
      field(t("patients.sortBy"), sort).wrap,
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
      ? t("patients.countMatch", { n: patients.length, q })
      : t("patients.count", { n: patients.length });
    if (!patients.length) {
      clear(
        list,
        q
          ? h("p", { class: "empty" }, t("patients.noMatch", { q }))
          : h("p", { class: "empty" }, t("patients.none"), h("a", { href: "#/patients/new" }, t("patients.addFirst")), "."),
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
      h("td", {}, p.affected_side ? sideWord(p.affected_side, { capital: true }) : "—"),
      h("td", {}, sideWord(p.arm_side)),
      h(
        "td",
        { class: "last-session" },
        p.last_session_at ? h("time", { datetime: p.last_session_at }, date(p.last_session_at)) : t("patients.noneYet"),
      ),
      h("td", { class: "num" }, String(p.mas_level)),
      h("td", { class: "rom" }, romSummary(p)),
      h(
        "td",
        { class: "row-actions" },
        h(
          "a",
          { href: `#/sessions/new?patient=${p.id}`, "aria-describedby": `patient-${p.id}` },
          t("patients.plan"),
        ),
        " ",
        h(
          "a",
          { href: `#/patients/${p.id}/progress`, "aria-describedby": `patient-${p.id}` },
          t("patients.progress"),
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
      h("caption", { class: "visually-hidden" }, t("patients.title")),
      h(
        "thead",
        {},
        h(
          "tr",
          {},
          h("th", { scope: "col" }, t("patients.col.code")),
          h("th", { scope: "col" }, t("patients.col.diagnosis")),
          h("th", { scope: "col" }, t("patients.col.affected")),
          h("th", { scope: "col" }, t("patients.col.arm")),
          h("th", { scope: "col" }, t("patients.col.last")),
          h("th", { scope: "col", class: "num" }, t("patients.col.mas")),
          h("th", { scope: "col" }, t("patients.col.rom")),
          h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, t("patients.col.actions"))),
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
