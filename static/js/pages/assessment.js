// Assessment with the robot (#/patients/{id}/assess): start an active range-of-motion
// assessment, follow its progress and the instruction in force, then accept (or edit)
// the range it proposes into the patient's record. STOP is estop.js's, placed on this
// page for the assessment's run as on the live page (Escape presses it too).
//
// The API: POST/GET /api/v1/patients/{id}/assessments, POST …/{aid}/accept
// (app/server/routers/assessments.py).

import { get, post } from "../api.js";
import { clear, failure, h, JOINTS, pageTitle, STATE_WORDS } from "../dom.js";
import { noteSession, noteState, placeEstop } from "../estop.js";

const POLL_MS = 500;
const ENDED = new Set(["completed", "stopped", "faulted", "aborted"]);
const deg = (v) => (v === null || v === undefined ? "—" : `${Math.round(v)}°`);

export async function render(main, params) {
  const pid = Number(params.id);
  const patient = await get(`/patients/${pid}`);
  pageTitle(`Assessment: ${patient.code}`);
  let timer = null;

  const joints = JOINTS.map((name, j) =>
    h(
      "label",
      { class: "check", style: { display: "inline-flex", alignItems: "center", gap: "0.4em", margin: "0.2em 1.5em 0.2em 0" } },
      h("input", { type: "checkbox", value: String(j + 1), checked: j === 3, style: { width: "auto", margin: "0" } }),
      name,
    ),
  );
  const clock = h(
    "select",
    { id: "assess-clock" },
    h("option", { value: "realtime" }, "Real time (with the patient)"),
    h("option", { value: "fast" }, "Fast (simulation only)"),
  );
  const startBtn = h("button", { type: "button", id: "assess-start" }, "Start the assessment");
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { id: "assess-status", role: "status" });
  const instruction = h("p", { id: "assess-instruction", class: "instruction" });
  const bar = h("progress", { id: "assess-progress", max: 1, value: 0 });
  const result = h("div", { id: "assess-result" });
  const past = h("div", { id: "assess-list" });

  clear(
    main,
    h("h1", {}, `Assessment with the robot: ${patient.code}`),
    h(
      "p",
      {},
      "Active range of motion: the robot follows the arm, one joint at a time; ask the patient to move ",
      "as far as they can each way when the instruction says so.",
    ),
    h("fieldset", {}, h("legend", {}, "Joints to assess"), h("div", { style: { display: "flex", flexWrap: "wrap" } }, ...joints)),
    h("label", {}, "Clock ", clock),
    h("div", { class: "actions" }, startBtn, h("a", { href: `#/patients/${pid}`, class: "button secondary" }, "Back to the patient")),
    alert,
    status,
    instruction,
    bar,
    result,
    h("h2", {}, "Earlier assessments"),
    past,
  );

  function showError(e) {
    alert.hidden = false;
    alert.textContent = e && e.message ? e.message : String(e);
  }

  function table(a) {
    const rows = a.joints.map((n) => {
      const j = n - 1;
      const lo = h("input", { type: "number", step: "1", value: String(a.proposed_lower_deg[j]), "aria-label": `${JOINTS[j]} lower (°)`, dataset: { joint: String(j), side: "lower" } });
      const hi = h("input", { type: "number", step: "1", value: String(a.proposed_upper_deg[j]), "aria-label": `${JOINTS[j]} upper (°)`, dataset: { joint: String(j), side: "upper" } });
      return h(
        "tr",
        {},
        h("th", { scope: "row" }, JOINTS[j]),
        h("td", {}, `${deg(a.results.lower_deg[j])} to ${deg(a.results.upper_deg[j])}`),
        h("td", {}, `${deg(patient.rom_lower_deg[j])} to ${deg(patient.rom_upper_deg[j])}`),
        h("td", {}, lo, " to ", hi),
      );
    });
    const accept = h("button", { type: "button", id: "assess-accept" }, "Accept this range of motion");
    accept.addEventListener("click", async () => {
      const lower = [...patient.rom_lower_deg];
      const upper = [...patient.rom_upper_deg];
      a.joints.forEach((n) => {
        lower[n - 1] = a.proposed_lower_deg[n - 1];
        upper[n - 1] = a.proposed_upper_deg[n - 1];
      });
      for (const input of result.querySelectorAll("input[data-joint]")) {
        const v = Number(input.value);
        (input.dataset.side === "lower" ? lower : upper)[Number(input.dataset.joint)] = v;
      }
      try {
        const done = await post(`/patients/${pid}/assessments/${a.id}/accept`, { rom_lower_deg: lower, rom_upper_deg: upper });
        patient.rom_lower_deg = done.accepted_lower_deg;
        patient.rom_upper_deg = done.accepted_upper_deg;
        clear(result, h("p", { id: "assess-accepted", role: "status" }, "Accepted: the patient's range of motion is updated."));
        refreshList();
      } catch (e) {
        showError(e);
      }
    });
    return h(
      "div",
      {},
      h(
        "table",
        { class: "assess" },
        h("thead", {}, h("tr", {}, h("th", {}, "Joint"), h("th", {}, "Measured"), h("th", {}, "Current range"), h("th", {}, "Proposed (edit if needed)"))),
        h("tbody", {}, ...rows),
      ),
      h("div", { class: "actions" }, accept),
    );
  }

  async function refreshList() {
    const rows = await get(`/patients/${pid}/assessments`);
    clear(
      past,
      rows.length === 0
        ? h("p", {}, "None yet.")
        : h(
            "ul",
            {},
            ...rows.map((a) =>
              h(
                "li",
                {},
                `${new Date(a.created_at).toLocaleString()}: ${a.joints.map((n) => JOINTS[n - 1]).join(", ")} — `,
                a.accepted_at ? "accepted" : STATE_WORDS[a.state] || a.state,
              ),
            ),
          ),
    );
  }

  function show(a) {
    noteSession({ id: a.session_id, estop_url: a.estop_url });
    noteState(a.session_id, a.state);
    status.textContent = STATE_WORDS[a.state] || a.state;
    if (a.fault) status.textContent += `: ${a.fault}`;
    bar.value = a.progress || 0;
    instruction.textContent = a.instruction || "";
    if (a.results && a.proposed_lower_deg && !a.accepted_at) clear(result, table(a));
  }

  async function poll(aid) {
    try {
      const a = await get(`/patients/${pid}/assessments/${aid}`);
      show(a);
      const waiting = a.state === "completed" && !a.results;
      if (!ENDED.has(a.state) || waiting) timer = setTimeout(() => poll(aid), POLL_MS);
      else refreshList();
    } catch (e) {
      showError(e);
    }
  }

  startBtn.addEventListener("click", async () => {
    alert.hidden = true;
    const chosen = joints.map((l) => l.querySelector("input")).filter((i) => i.checked).map((i) => Number(i.value));
    if (chosen.length === 0) {
      showError(new Error("Choose at least one joint to assess."));
      return;
    }
    startBtn.disabled = true;
    clear(result);
    try {
      const a = await post(`/patients/${pid}/assessments`, { kind: "rom-active", joints: chosen, clock: clock.value });
      placeEstop(a.session_id); // STOP for this run, as on the live page
      show(a);
      poll(a.id);
    } catch (e) {
      showError(e);
    } finally {
      startBtn.disabled = false;
    }
  });

  try {
    await refreshList();
  } catch (e) {
    failure(past, e);
  }
  return () => clearTimeout(timer);
}
