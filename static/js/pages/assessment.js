// Assessment with the robot (#/patients/{id}/assess): choose the kind — active range of
// motion (the patient moves, the robot follows), passive range of motion (the robot
// moves the relaxed arm slowly until the patient's resistance) or isometric strength
// (the robot holds the arm still, the patient pushes) — follow its progress and the
// instruction in force, then see the results as a table and a plot: the range per
// joint against the device's limits, or the strength per joint and direction. A range
// of motion can be accepted (or edited) into the patient's record; strength is kept
// as measured. STOP is estop.js's, placed on this page for the assessment's run as on
// the live page (Escape presses it too).
//
// The API: POST/GET /api/v1/patients/{id}/assessments, POST …/{aid}/accept
// (app/server/routers/assessments.py: the results' shape is documented there).

import { get, post } from "../api.js";
import { clear, failure, h, num, pageTitle, STATE_WORDS } from "../dom.js";
import { dateTime } from "../dates.js";
import { noteSession, noteState, placeEstop } from "../estop.js";
import { has, t } from "../i18n.js";
import { JOINT_WORDS } from "../words.js";

const POLL_MS = 500;
const ENDED = new Set(["completed", "stopped", "faulted", "aborted"]);
const deg = (v) => (v === null || v === undefined ? "—" : `${Math.round(v)}°`);
const nm = (v) => (v === null || v === undefined ? "—" : `${num(v, 1)} N·m`);

// The kinds of assessment; t("patients.assess.name.<kind>") names one,
// t("patients.assess.how.<kind>") says how it goes.
export const KINDS = ["rom-active", "rom-passive", "strength"];
const kindName = (kind) => (KINDS.includes(kind) ? t(`patients.assess.name.${kind}`) : kind);
const kindHow = (kind) => t(`patients.assess.how.${kind}`);
const isRom = (kind) => kind !== "strength";
// What ended a passive range ("resistance", "limit"), in words.
const endWords = (e) => {
  if (!e) return t("patients.assess.notReached");
  return has(`patients.assess.end.${e}`) ? t(`patients.assess.end.${e}`) : e;
};

// --------------------------------------------------------------------- plots (SVG)
const xmlns = "http://www.w3.org/2000/svg"; // the SVG namespace (an identifier, never fetched)
function s(tag, attrs = {}, ...children) {
  const el = document.createElementNS(xmlns, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  for (const c of children) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

const PLOT_W = 720;
const LABEL_W = 150;
const ROW_H = 44;

// The frame both plots share: one row per assessed joint, its word on the left, and
// row(g, j, y) drawing the joint's marks into its group from the row's top y.
function jointRows(a, label, row) {
  const joints = a.joints.map((n) => n - 1);
  const svg = s("svg", {
    id: "assess-plot",
    class: "assess-plot",
    viewBox: `0 0 ${PLOT_W} ${joints.length * ROW_H + 30}`,
    role: "img",
    "aria-label": label,
  });
  joints.forEach((j, i) => {
    const y = i * ROW_H + 8;
    const g = s("g", { "data-joint": j }, s("text", { x: 0, y: y + 16, "font-size": 13 }, JOINT_WORDS[j]));
    row(g, j, y);
    svg.append(g);
  });
  return { svg, joints };
}

// The range per assessed joint: the device's range (grey), the patient's current range
// (outline), the measured range (blue), each row on its joint's device scale.
export function romPlot(a, patient) {
  const x0 = LABEL_W;
  const w = PLOT_W - LABEL_W - 20;
  const { svg, joints } = jointRows(a, t("patients.assess.romPlot"), (g, j, y) => {
    const lo = a.device_lower_deg[j];
    const hi = a.device_upper_deg[j];
    const x = (v) => x0 + ((v - lo) / (hi - lo)) * w;
    g.append(
      s("rect", { x: x(lo), y, width: w, height: 20, fill: "#e2e8f0" }),
      s("text", { x: x(lo), y: y + 34, "font-size": 11, fill: "#475569" }, deg(lo)),
      s("text", { x: x(hi), y: y + 34, "font-size": 11, fill: "#475569", "text-anchor": "end" }, deg(hi)),
    );
    const mlo = a.results.lower_deg[j];
    const mhi = a.results.upper_deg[j];
    if (mlo !== null && mhi !== null) {
      g.append(s("rect", { class: "measured", x: x(mlo), y: y + 3, width: Math.max(1, x(mhi) - x(mlo)), height: 14, fill: "#1f5fbf" }));
    }
    for (const [v, anchor, dx] of [[mlo, "end", -3], [mhi, "start", 3]]) {
      if (v !== null) g.append(s("text", { x: x(v) + dx, y: y + 15, "font-size": 11, "text-anchor": anchor }, deg(v)));
    }
    const plo = patient.rom_lower_deg[j];
    const phi = patient.rom_upper_deg[j];
    g.append(s("rect", { x: x(plo), y: y - 1, width: Math.max(1, x(phi) - x(plo)), height: 22, fill: "none", stroke: "#0f172a", "stroke-dasharray": "4 3" }));
  });
  const ly = joints.length * ROW_H + 18;
  svg.append(
    s("rect", { x: x0, y: ly - 9, width: 14, height: 10, fill: "#1f5fbf" }),
    s("text", { x: x0 + 18, y: ly, "font-size": 11 }, t("patients.assess.legendMeasured")),
    s("rect", { x: x0 + 100, y: ly - 9, width: 14, height: 10, fill: "none", stroke: "#0f172a", "stroke-dasharray": "4 3" }),
    s("text", { x: x0 + 118, y: ly, "font-size": 11 }, t("patients.assess.legendCurrent")),
    s("rect", { x: x0 + 300, y: ly - 9, width: 14, height: 10, fill: "#e2e8f0" }),
    s("text", { x: x0 + 318, y: ly, "font-size": 11 }, t("patients.assess.legendDevice")),
  );
  return svg;
}

// Strength per assessed joint: one bar per direction, on a common N·m scale.
export function strengthPlot(a) {
  const r = a.results;
  const top = Math.max(1, ...a.joints.flatMap((n) => [r.up_nm[n - 1] || 0, r.down_nm[n - 1] || 0]));
  const x0 = LABEL_W;
  const w = PLOT_W - LABEL_W - 90;
  const { svg, joints } = jointRows(a, t("patients.assess.strengthPlot"), (g, j, y) => {
    [["up", r.up_nm[j], "#1f5fbf", -2], ["down", r.down_nm[j], "#c2410c", 15]].forEach(([dir, v, colour, dy]) => {
      const len = v === null ? 0 : (v / top) * w;
      g.append(
        s("rect", { class: `bar-${dir}`, x: x0, y: y + dy, width: Math.max(1, len), height: 14, fill: colour }),
        s("text", { x: x0 + len + 4, y: y + dy + 11, "font-size": 11 }, t(dir === "up" ? "patients.assess.up" : "patients.assess.down", { v: nm(v) })),
      );
    });
  });
  svg.append(s("line", { x1: x0, y1: 0, x2: x0, y2: joints.length * ROW_H + 4, stroke: "#0f172a" }));
  return svg;
}

// ------------------------------------------------------------------------- page
export async function render(main, params) {
  const pid = Number(params.id);
  const patient = await get(`/patients/${pid}`);
  pageTitle(t("patients.assess.pageTitle", { code: patient.code }));
  let timer = null;

  const kind = h(
    "select",
    { id: "assess-kind" },
    ...KINDS.map((value) => h("option", { value }, kindName(value))),
  );
  const how = h("p", { id: "assess-how" }, kindHow("rom-active"));
  kind.addEventListener("change", () => {
    how.textContent = kindHow(kind.value);
  });
  const joints = JOINT_WORDS.map((name, j) =>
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
    h("option", { value: "realtime" }, t("patients.assess.clockReal")),
    h("option", { value: "fast" }, t("patients.assess.clockFast")),
  );
  const startBtn = h("button", { type: "button", id: "assess-start" }, t("patients.assess.start"));
  const alert = h("p", { class: "alert", role: "alert", hidden: true });
  const status = h("p", { id: "assess-status", role: "status" });
  const instruction = h("p", { id: "assess-instruction", class: "instruction", "aria-live": "polite" });
  const bar = h("progress", { id: "assess-progress", max: 1, value: 0 });
  const result = h("div", { id: "assess-result" });
  const past = h("div", { id: "assess-list" });

  clear(
    main,
    h("h1", {}, t("patients.assess.title", { code: patient.code })),
    h("label", {}, t("patients.assess.kind"), " ", kind),
    how,
    h("fieldset", {}, h("legend", {}, t("patients.assess.joints")), h("div", { style: { display: "flex", flexWrap: "wrap" } }, ...joints)),
    h("label", {}, t("patients.assess.clock"), " ", clock),
    h("div", { class: "actions" }, startBtn, h("a", { href: `#/patients/${pid}`, class: "button secondary" }, t("patients.assess.back"))),
    alert,
    status,
    instruction,
    bar,
    result,
    h("h2", {}, t("patients.assess.earlier")),
    past,
  );

  function showError(e) {
    alert.hidden = false;
    alert.textContent = e && e.message ? e.message : String(e);
  }

  function romTable(a, editable) {
    const passive = a.kind === "rom-passive";
    const rows = a.joints.map((n) => {
      const j = n - 1;
      const r = a.results;
      const cells = [
        h("th", { scope: "row" }, JOINT_WORDS[j]),
        h("td", {}, t("patients.assess.range", { lo: deg(r.lower_deg[j]), hi: deg(r.upper_deg[j]) })),
      ];
      if (passive) {
        cells.push(h("td", {}, t("patients.assess.ends", { lower: endWords(r.lower_end[j]), upper: endWords(r.upper_end[j]) })));
      }
      cells.push(h("td", {}, t("patients.assess.range", { lo: deg(patient.rom_lower_deg[j]), hi: deg(patient.rom_upper_deg[j]) })));
      cells.push(h("td", {}, t("patients.assess.range", { lo: deg(a.device_lower_deg[j]), hi: deg(a.device_upper_deg[j]) })));
      if (editable) {
        const lo = h("input", { type: "number", step: "1", value: String(a.proposed_lower_deg[j]), "aria-label": t("patients.assess.lowerOf", { joint: JOINT_WORDS[j] }), dataset: { joint: String(j), side: "lower" } });
        const hi = h("input", { type: "number", step: "1", value: String(a.proposed_upper_deg[j]), "aria-label": t("patients.assess.upperOf", { joint: JOINT_WORDS[j] }), dataset: { joint: String(j), side: "upper" } });
        cells.push(h("td", {}, lo, t("patients.assess.to"), hi));
      }
      return h("tr", {}, ...cells);
    });
    const head = [
      t("patients.assess.col.joint"),
      t("patients.assess.col.measured"),
      ...(passive ? [t("patients.assess.col.ended")] : []),
      t("patients.assess.col.current"),
      t("patients.assess.col.device"),
    ];
    if (editable) head.push(t("patients.assess.col.proposed"));
    return h(
      "table",
      { class: "assess" },
      h("thead", {}, h("tr", {}, ...head.map((text) => h("th", {}, text)))),
      h("tbody", {}, ...rows),
    );
  }

  function strengthTable(a) {
    const r = a.results;
    const rows = a.joints.map((n) => {
      const j = n - 1;
      return h(
        "tr",
        {},
        h("th", { scope: "row" }, JOINT_WORDS[j]),
        h("td", { dataset: { dir: "up" } }, nm(r.up_nm[j])),
        h("td", { dataset: { dir: "down" } }, nm(r.down_nm[j])),
        h("td", {}, deg(r.pose_deg[j])),
      );
    });
    return h(
      "table",
      { class: "assess" },
      h("thead", {}, h("tr", {}, h("th", {}, t("patients.assess.col.joint")), h("th", {}, t("patients.assess.col.up")), h("th", {}, t("patients.assess.col.down")), h("th", {}, t("patients.assess.col.held")))),
      h("tbody", {}, ...rows),
    );
  }

  function acceptButton(a) {
    const accept = h("button", { type: "button", id: "assess-accept" }, t("patients.assess.accept"));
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
        clear(result, h("p", { id: "assess-accepted", role: "status" }, t("patients.assess.accepted")));
        refreshList();
      } catch (e) {
        showError(e);
      }
    });
    return accept;
  }

  // The results of `a`: a table and a plot; a range of motion not yet accepted can be
  // edited and accepted.
  function results(a) {
    if (!isRom(a.kind)) {
      return h("div", {}, h("h2", {}, t("patients.assess.results", { kind: kindName(a.kind) })), strengthTable(a), strengthPlot(a), h("p", {}, t("patients.assess.strengthKept")));
    }
    const editable = Boolean(a.proposed_lower_deg) && !a.accepted_at;
    return h(
      "div",
      {},
      h("h2", {}, t("patients.assess.results", { kind: kindName(a.kind) })),
      romTable(a, editable),
      romPlot(a, patient),
      editable ? h("div", { class: "actions" }, acceptButton(a)) : null,
    );
  }

  function summary(a) {
    if (!a.results) return "";
    const r = a.results;
    const parts = a.joints.map((n) => {
      const j = n - 1;
      return isRom(a.kind)
        ? t("patients.assess.summaryRom", { joint: JOINT_WORDS[j], lo: deg(r.lower_deg[j]), hi: deg(r.upper_deg[j]) })
        : t("patients.assess.summaryStrength", { joint: JOINT_WORDS[j], up: nm(r.up_nm[j]), down: nm(r.down_nm[j]) });
    });
    return ` (${parts.join("; ")})`;
  }

  async function refreshList() {
    const rows = await get(`/patients/${pid}/assessments`);
    clear(
      past,
      rows.length === 0
        ? h("p", {}, t("patients.assess.noneYet"))
        : h(
            "ul",
            {},
            ...rows.map((a) =>
              h(
                "li",
                { dataset: { kind: a.kind } },
                t("patients.assess.item", {
                  when: dateTime(a.created_at),
                  kind: kindName(a.kind),
                  joints: a.joints.map((n) => JOINT_WORDS[n - 1]).join(", "),
                }),
                a.accepted_at ? t("patients.assess.acceptedWord") : STATE_WORDS[a.state] || a.state,
                summary(a),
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
    if (a.results && ENDED.has(a.state) && !a.accepted_at) clear(result, results(a));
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
      showError(new Error(t("patients.assess.chooseJoint")));
      return;
    }
    startBtn.disabled = true;
    clear(result);
    try {
      const a = await post(`/patients/${pid}/assessments`, { kind: kind.value, joints: chosen, clock: clock.value });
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
