// #/sessions/{id}: the live view. State, progress, loop health and faults; per-joint
// tracking error e = q − q_ref inside its ±φ(t) band and the torques, over the last
// 10 s of the ~30 Hz stream; the 3D view; Start/Pause/Resume/Stop and, when a stop
// is latched, Re-arm (confirmed; it never starts motion). STOP is estop.js's.

import { clearSession, get, post, streamUrl, token } from "../api.js";
import {
  clear,
  DEG,
  failure,
  h,
  JOINT_COLOURS,
  JOINT_SHORT,
  JOINTS,
  num,
  pageTitle,
  STATE_WORDS,
} from "../dom.js";
import { noteSession, noteState, setLatched, watchFrame } from "../estop.js";
import { patientScreenButton } from "../patient_link.js";
import { bandOptions, linesOptions, makePlot, Ring } from "../plots.js";
import { liveTimeline } from "../timeline.js";
import { therapyPanel } from "../therapy.js";
import { mount3d } from "../view3d.js";
import { controllerDetail, controllerWords, details, jointTitle, modeWords, planItem, WORDS } from "../words.js";
import { t } from "../i18n.js";

const WINDOW_S = 10;
const CAPACITY = 1500; // frames kept: 15 s at the stream's 100 Hz
const PLOT_HZ = 15; // [1/s] redraw cycles of the live plots (at most)
const PLOTS_PER_FRAME = 2; // plots redrawn in one animation frame (of 8)
const N = 7;
const ERROR_PLOT_H = 96; // [px] each joint's error plot (less its title): seven fit at 1280×800
const ACTIONS = {
  start: ["idle", "armed"],
  pause: ["running"],
  resume: ["paused"],
  stop: ["armed", "running", "paused"],
};
const LIVE = new Set(["armed", "running", "paused"]);
const DONE = new Set(["completed", "stopped", "faulted", "aborted"]);

export async function render(main, params) {
  const id = Number(params.id);
  pageTitle(t("live.title", { id }));
  clear(main, h("p", { class: "loading" }, t("live.loading")));
  let session;
  let patientCode = "";
  let names = new Map();
  try {
    session = await get(`/sessions/${id}`);
    const [patient, exercises] = await Promise.all([
      get(`/patients/${session.patient_id}`).catch(() => null),
      get("/exercises?limit=500").catch(() => ({ items: [] })),
    ]);
    patientCode = patient ? patient.code : `#${session.patient_id}`;
    names = new Map(exercises.items.map((x) => [x.id, x.name]));
  } catch (e) {
    failure(main, e);
    return;
  }
  pageTitle(t("live.titleWith", { id, code: patientCode }));

  // ---------------------------------------------------------------- the page
  const el = {
    state: h("strong", { id: "session-state", class: "state" }, stateName(session.state)),
    stateWords: h("span", { class: "state-words" }),
    progress: h("progress", { id: "progress", max: "1", value: "0", "aria-label": t("live.progress") }),
    percent: h("span", { class: "percent num" }, "0 %"),
    progressText: h("span", { class: "progress-text" }),
    fault: h("div", { id: "fault", class: "fault", role: "alert", "data-empty": t("live.noFault") }),
    health: h("dl", { id: "loop-health", class: "health", "aria-label": t("live.healthLabel") }),
    link: h("span", { class: "link-state" }, t("live.link.connecting")),
    actionError: h("p", { class: "alert action-error", role: "alert", hidden: true }),
    done: h("p", { class: "done-note", hidden: true }),
  };
  const hv = {};
  // the loop's own figures (the control process measures them: app.runner.LoopStats)
  for (const [key, label] of [
    ["rate", "live.health.rate"],
    ["p99", "live.health.p99"],
    ["max", "live.health.max"],
    ["missed", "live.health.missed"],
    ["cost", "live.health.cost"],
  ]) {
    hv[key] = h("dd", { class: "num" }, "—");
    el.health.append(h("div", {}, h("dt", {}, t(label)), hv[key]));
  }
  const buttons = {
    start: h("button", { type: "button", "data-action": "start" }, t("live.action.start")),
    pause: h("button", { type: "button", "data-action": "pause", class: "secondary" }, t("live.action.pause")),
    resume: h("button", { type: "button", "data-action": "resume", class: "secondary" }, t("live.action.resume")),
    stop: h("button", { type: "button", "data-action": "stop", class: "secondary" }, t("live.action.stop")),
  };
  const rearm = h("button", { type: "button", class: "rearm", hidden: true }, t("live.action.rearm"));
  const dialog = h(
    "dialog",
    { class: "confirm rearm-dialog", "aria-labelledby": "rearm-title", "aria-describedby": "rearm-text" },
    h("h2", { id: "rearm-title" }, t("live.rearm.title", { id })),
    h("p", { id: "rearm-text" }, t("live.rearm.text")),
    h(
      "form",
      { method: "dialog", class: "actions" },
      h("button", { value: "cancel", class: "secondary", autofocus: true }, t("common.cancel")),
      h("button", { value: "confirm", class: "rearm" }, t("live.rearm.confirm")),
    ),
  );

  // ---------------------------------------------------------------- therapy (§3)
  // How the patient takes part: the assistance level of an assistive session (changed
  // live, audited, marked on the plots), the patient's effort and participation, and
  // the rest between repetitions (therapy.js).
  const therapy = therapyPanel(session, { onChange: () => timeline.refresh() });

  const errorBoxes = JOINTS.map((name, j) =>
    h("div", { class: "plot-box plot-err", "data-joint": String(j + 1), title: name }),
  );
  const errorPlots = h(
    "div",
    { id: "error-plots", class: "error-plots", role: "img", "aria-label": t("live.errorPlots") },
    errorBoxes,
  );
  const torqueBox = h("div", { id: "torque-plot", class: "plot-box plot-torque", role: "img", "aria-label": t("live.torquePlot") });
  const viewerBox = h("div", { id: "viewer-box", class: "viewer-box" });
  const eventList = h("ol", { id: "session-events", class: "timeline", "aria-label": t("live.events") });
  const plan = session.exercises
    .map((x) => planItem(names.get(x.exercise_id) || x.exercise_id, x.repetitions, x.speed, x.rest_s))
    .join(t("live.planThen"));

  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, t("live.title", { id })),
      patientScreenButton(id),
      h(
        "p",
        { class: "facts" },
        t("live.facts", {
          code: patientCode,
          mode: modeWords(session.mode),
          controller: controllerWords(session.controller),
          clock: t(session.clock === "realtime" ? "live.clock.realtime" : "live.clock.fast"),
          plant:
            session.plant.kind === "hardware"
              ? t("live.plant.robot", { host: session.plant.host, port: String(session.plant.port) })
              : t("live.plant.sim"),
        }),
      ),
      details(controllerDetail(session.controller)),
    ),
    h("p", { class: "facts plan-text" }, t("live.plan", { plan })),
    h(
      "div",
      { class: "live-grid" },
      h(
        "section",
        { "aria-labelledby": "err-h", class: "errors" },
        h("div", { class: "section-head" }, h("h2", { id: "err-h" }, t("live.errorHeading", { what: WORDS.trackingError })), details(WORDS.trackingErrorDetail)),
        errorPlots,
      ),
      h(
        "div",
        { class: "live-panel" },
        h(
          "section",
          { class: "live-status", "aria-label": t("live.status") },
          h("div", { class: "status-cell" }, h("span", { class: "label" }, t("live.stateLabel")), h("span", { role: "status" }, el.state), el.stateWords),
          h(
            "div",
            { class: "status-cell" },
            h("span", { class: "label" }, t("live.progress")),
            el.progress,
            el.percent,
            el.progressText,
          ),
          h("div", { class: "status-cell wide" }, h("span", { class: "label" }, t("live.fault")), el.fault),
          h("div", { class: "status-cell wide" }, el.health, el.link),
        ),
        h(
          "div",
          { class: "controls", role: "group", "aria-label": t("live.actions") },
          buttons.start,
          buttons.pause,
          buttons.resume,
          buttons.stop,
          rearm,
        ),
        el.done,
        el.actionError,
        therapy.box,
      ),
      h(
        "section",
        { "aria-labelledby": "v-h", class: "side" },
        h("h2", { id: "v-h" }, t("live.view3d")),
        viewerBox,
        h("h2", {}, WORDS.torques),
        torqueBox,
        h(
          "ul",
          { class: "legend", "aria-label": t("live.torqueColours") },
          JOINT_SHORT.map((j, i) => h("li", {}, h("span", { class: "swatch", style: { background: JOINT_COLOURS[i] } }), j)),
        ),
      ),
    ),
    h("section", { "aria-labelledby": "events-h", class: "events" }, h("h2", { id: "events-h" }, t("live.eventsHeading")), eventList),
    dialog,
  );

  // ---------------------------------------------------------------- plots
  // the timeline (timeline.js): listed in words, and a line on the plots at each event
  const timeline = liveTimeline(id, eventList, { onChange: () => [...errCharts, torqueChart].forEach((c) => c.plot.redraw(false, false)) });
  const marks = timeline.marks;
  const empty = () => [[], [], [], []];
  const errCharts = errorBoxes.map((box, j) =>
    makePlot(box, bandOptions({ title: jointTitle(j), colour: JOINT_COLOURS[j], live: WINDOW_S, height: ERROR_PLOT_H, marks }), empty()),
  );
  const torqueChart = makePlot(
    torqueBox,
    linesOptions({ title: "", labels: JOINT_SHORT, colours: JOINT_COLOURS, unit: "", live: WINDOW_S, height: 210, marks }),
    [[], ...JOINT_SHORT.map(() => [])],
  );
  let alive = true;
  const ring = new Ring(37, CAPACITY);
  let cols = defaultColumns();
  // Frames come from the server in bursts (~10 a second); they are released to the
  // plots smoothly, at the pace the session's clock runs (estimated from the bursts),
  // ~150 ms behind the newest, so the window slides at the redraw rate.
  //
  // Redraws are light so that STOP never waits behind them (issue 10; the figures:
  // README, "STOP in the browser"): they run in animation frames (none while the page
  // is hidden), a cycle of all plots at most PLOT_HZ times a second, and at most
  // PLOTS_PER_FRAME plots in one frame, so no single task of the page's main thread
  // draws all eight (the longest task is what a press of STOP may wait for).
  const pending = [];
  let shownT = null;
  let pace = 1; // session seconds per wall second: 1 in real time, more with clock=fast
  let lastBurst = null;
  let lastTick = performance.now();
  let lastT = -Infinity;

  function receive(frames) {
    const now = performance.now();
    const newest = frames[frames.length - 1][cols.t];
    if (session.clock !== "realtime") {
      // clock=fast: the pace over the last second or two of bursts
      if (!lastBurst || newest < lastBurst.t || now - lastBurst.at > 2000) {
        lastBurst = { t: newest, at: now };
      } else if (now - lastBurst.at > 300) {
        const r = (newest - lastBurst.t) / ((now - lastBurst.at) / 1000);
        pace = Math.min(1000, Math.max(1, r));
      }
    }
    for (const f of frames) {
      if (f[cols.t] < lastT - 1e-9) restart(); // a new run restarts the clock
      lastT = f[cols.t];
      pending.push(f);
    }
    // hidden, the page draws nothing (no animation frames): keep the newest only
    if (pending.length > CAPACITY) pending.splice(0, pending.length - CAPACITY);
  }

  function restart() {
    ring.clear();
    pending.length = 0;
    shownT = null;
    lastBurst = null;
    lastT = -Infinity;
  }

  // Release the frames due by now to the ring; true if any was released.
  function release(now) {
    const dt = (now - lastTick) / 1000;
    lastTick = now;
    if (!alive || !pending.length) return false;
    const newest = pending[pending.length - 1][cols.t];
    const lag = 0.15 * Math.max(1, pace);
    shownT = shownT === null ? newest - lag : shownT + dt * pace;
    shownT = Math.min(newest, Math.max(newest - 3 * lag, shownT));
    let k = 0;
    while (k < pending.length && pending[k][cols.t] <= shownT) ring.push(pending[k++]);
    if (!k) return false;
    pending.splice(0, k);
    return true;
  }

  const charts = N + 1; // the joints' error plots, then the torques
  let queue = 0; // plots left to draw in this cycle (drawn from the last down)
  let time = []; // the cycle's time column
  let lastCycle = -Infinity;
  let raf = 0;

  function frame(now) {
    raf = requestAnimationFrame(frame);
    if (!queue) {
      if (now - lastCycle < 1000 / PLOT_HZ - 4) return;
      lastCycle = now;
      if (!release(now)) return;
      time = ring.column(cols.t);
      queue = charts;
    }
    for (let n = 0; n < PLOTS_PER_FRAME && queue; n++) drawChart(charts - queue--);
    if (!queue) window.exorehab.plotUpdates += 1;
  }

  function drawChart(j) {
    if (j === N) {
      torqueChart.plot.setData([time, ...cols.tau.map((c) => ring.column(c))]);
      return;
    }
    const q = ring.column(cols.q[j]);
    const r = ring.column(cols.q_ref[j]);
    const p = ring.column(cols.phi[j], (v) => v * DEG);
    const e = q.map((v, k) => (v === null || r[k] === null ? null : (v - r[k]) * DEG));
    errCharts[j].plot.setData([time, e, p, p.map((v) => (v === null ? null : -v))]);
  }
  raf = requestAnimationFrame(frame);

  // ---------------------------------------------------------------- state
  let busy = false;
  const view = {
    state: session.state,
    fault: session.fault,
    latched: session.latched,
    progress: session.progress,
    exerciseIndex: session.exercise_index,
    repetition: session.repetition,
    repetitionsDone: session.repetitions_done,
    loop: session.loop_health,
  };

  // The stream tells a fault in the runtime's English, at once; the REST answers write
  // it in the reader's language (the server's catalogue). A fault the REST has worded
  // keeps its words when the stream repeats the English.
  let heard = null; // the last fault the stream told
  let worded = null; // [the stream's fault when the REST answered, the REST's words]

  function apply(s, fromStream = false) {
    if (!s) return;
    if (typeof s.state === "string" && s.state !== "unavailable") view.state = s.state;
    if ("fault" in s && s.state) {
      if (fromStream) {
        heard = s.fault;
        view.fault = worded && worded[0] === s.fault ? worded[1] : s.fault;
      } else {
        worded = [heard, s.fault];
        view.fault = s.fault;
      }
    }
    if (typeof s.latched === "boolean") view.latched = s.latched;
    if (typeof s.progress === "number") view.progress = s.progress;
    if (typeof s.exercise_index === "number") view.exerciseIndex = s.exercise_index;
    if (typeof s.repetition === "number") view.repetition = s.repetition;
    if (typeof s.repetitions_done === "number") view.repetitionsDone = s.repetitions_done;
    therapy.apply(s);
    const loop = s.loop || s.loop_health;
    if (loop && typeof loop.cycles === "number") view.loop = loop;
    if (!LIVE.has(view.state) && view.state !== "stopped" && view.state !== "faulted") view.latched = false;
    show();
  }

  function show() {
    const st = view.state;
    // by its data-state (which styles the badge), not its text: a page opened on a
    // running session starts with the text already "running" and must style it too
    if (el.state.dataset.state !== st) {
      el.state.textContent = stateName(st);
      el.state.dataset.state = st;
      document.body.dataset.sessionState = st;
      timeline.refresh();
    }
    setText(el.stateWords, STATE_WORDS[st] || "");
    noteState(id, st);
    const fault = view.fault || "";
    setText(el.fault, fault);
    const latched = Boolean(view.latched) || st === "faulted" || st === "aborted";
    setLatched(latched, st === "faulted" ? "fault" : st === "aborted" ? "aborted" : "estop");
    rearm.hidden = !(latched || st === "stopped"); // a stopped session restarts only after a re-arm
    if (rearm.hidden && dialog.open) dialog.close(); // live again (another screen): no re-arm to confirm
    for (const [action, allowed] of Object.entries(ACTIONS)) {
      buttons[action].disabled = busy || !allowed.includes(st) || (action === "start" && latched);
    }
    rearm.disabled = busy;
    const frac = Math.min(1, Math.max(0, view.progress || 0));
    el.progress.value = frac;
    const item = session.exercises[Math.min(view.exerciseIndex || 0, session.exercises.length - 1)];
    const itemName = item ? names.get(item.exercise_id) || item.exercise_id : "";
    setText(el.percent, `${(frac * 100).toFixed(0)} %`);
    // counted from what the measured arm did (the runtime's turning points), never the
    // clock: the plan's items are done in order, so this one's count is the total less
    // the earlier items' repetitions
    const before = session.exercises
      .slice(0, Math.min(view.exerciseIndex || 0, session.exercises.length - 1))
      .reduce((n, x) => n + x.repetitions, 0);
    const doneHere = Math.max(0, (view.repetitionsDone || 0) - before);
    setText(
      el.progressText,
      t("live.progressText", {
        i: (view.exerciseIndex || 0) + 1,
        count: session.exercises.length,
        name: itemName,
        done: Math.min(doneHere, item ? item.repetitions : 1),
        n: item ? item.repetitions : 1,
      }),
    );
    therapy.show(st);
    showHealth();
    // on its own line under the actions; while Re-arm is offered the session has not
    // ended (it may run again), so the note does not say so
    el.done.hidden = !DONE.has(st);
    const kind = rearm.hidden ? "ended" : "rearm";
    if (DONE.has(st) && el.done.dataset.kind !== kind) {
      el.done.dataset.kind = kind;
      const record = h("a", { href: `#/history/${id}` }, t("live.done.record"));
      // the sentence around its link, in the language's own order
      const [before, after = ""] = t(kind === "ended" ? "live.done.ended" : "live.done.rearm").split("{link}");
      clear(el.done, before, record, after);
    }
  }

  function showHealth() {
    const loop = view.loop;
    if (!loop || typeof loop.cycles !== "number") return;
    // the rate is the control process's own count over its last second (paused, the
    // loop still runs at its rate); braked, the loop does not run: show the set rate
    const running = view.state === "running" || view.state === "paused";
    const set = t("live.health.rateSet", { hz: num(1000 / (loop.period_ms || 1), 0) });
    setText(
      hv.rate,
      running && typeof loop.rate_hz === "number" && loop.rate_hz > 0 ? t("live.health.hz", { hz: num(loop.rate_hz, 0) }) : set,
    );
    setText(hv.p99, `${num(loop.lateness_p99_us, 0)} µs`);
    setText(hv.max, `${num(loop.lateness_max_us / 1000, 1)} ms`);
    setText(
      hv.missed,
      typeof loop.missed_per_s === "number"
        ? t("live.health.missedLast", { missed: loop.missed_deadlines, cycles: loop.cycles, last: loop.missed_per_s })
        : t("live.health.missedOf", { missed: loop.missed_deadlines, cycles: loop.cycles }),
    );
    setText(hv.cost, typeof loop.own_cost_p99_us === "number" ? `${num(loop.own_cost_p99_us, 0)} µs` : "—");
    hv.cost.title =
      typeof loop.own_cost_max_us === "number" ? t("live.health.costMax", { ms: num(loop.own_cost_max_us / 1000, 1) }) : "";
    el.health.classList.toggle("warn", loop.lateness_max_us > 5000 || loop.missed_deadlines > 0);
  }

  // ---------------------------------------------------------------- actions
  async function act(action) {
    busy = true;
    show();
    el.actionError.hidden = true;
    try {
      apply(await post(`/sessions/${id}/${action}`));
      if (action === "start" || action === "rearm") restart();
    } catch (e) {
      el.actionError.textContent = t(`live.couldNot.${action}`, { why: e.message });
      el.actionError.hidden = false;
    } finally {
      busy = false;
      show();
    }
  }
  for (const [action, b] of Object.entries(buttons)) b.addEventListener("click", () => act(action));
  rearm.addEventListener("click", () => {
    dialog.returnValue = "";
    dialog.showModal();
  });
  dialog.addEventListener("close", () => {
    if (dialog.returnValue === "confirm") act("rearm");
    else rearm.focus();
  });
  const onEstop = (event) => {
    if (event.detail && event.detail.id === id) apply(event.detail);
  };
  document.addEventListener("exorehab:estop", onEstop);

  // ---------------------------------------------------------------- stream
  let ws = null;
  let retry = 0;
  let retryTimer = null;

  function connect() {
    if (!alive) return;
    const sock = new WebSocket(streamUrl(id));
    const used = token();
    ws = sock;
    sock.addEventListener("open", () => {
      if (sock !== ws) return;
      retry = 0;
      el.link.textContent = t("live.link.connected");
      el.link.classList.remove("warn");
    });
    sock.addEventListener("message", (event) => {
      if (sock !== ws) return; // replaced (a new token): the new socket carries on
      let msg;
      try {
        msg = JSON.parse(event.data);
      } catch {
        return;
      }
      if (Array.isArray(msg.columns)) {
        cols = columnIndex(msg.columns);
        return;
      }
      if (msg.state === "unavailable") {
        el.link.textContent = t("live.link.unavailable");
        return;
      }
      if (msg.state) apply(msg, true);
      const frames = Array.isArray(msg.frames) ? msg.frames : [];
      if (frames.length) {
        window.exorehab.frames += frames.length;
        receive(frames);
      }
    });
    sock.addEventListener("close", (event) => {
      if (!alive || sock !== ws) return;
      if (event.code === 4401 && token() && token() !== used) {
        connect(); // refused with an older token than the page now holds
        return;
      }
      if (event.code === 4401) {
        clearSession();
        location.hash = `#/login?next=${encodeURIComponent(`#/sessions/${id}`)}`;
        return;
      }
      if (event.code === 4404) {
        el.link.textContent = t("live.link.refused");
        return;
      }
      retry = Math.min(retry + 1, 5);
      el.link.textContent = t("live.link.reconnecting");
      el.link.classList.add("warn");
      retryTimer = setTimeout(connect, 500 * retry);
    });
  }
  connect();

  // The REST status once a second: exercise and repetition, and the state when no
  // control process is running (the stream then has none to tell).
  const poll = setInterval(async () => {
    if (busy) return;
    try {
      const s = await get(`/sessions/${id}`);
      noteSession(s); // where STOP goes (estop_url)
      apply(s);
    } catch {
      // a lost request: the next one will do
    }
  }, 1000);

  show();
  mount3d(viewerBox, "session", id, token()).then(watchFrame);

  // The token was refreshed (api.js): the stream and the 3D view carry the old one,
  // which the server refuses once it expires. The stream moves to a new socket at once
  // (the old one's frames are ignored from then on); the 3D view gets a new view token
  // and is mounted again (a few seconds of loading, once per token lifetime).
  const onToken = () => {
    if (!alive) return;
    clearTimeout(retryTimer);
    const old = ws;
    connect();
    if (old) old.close(1000, "a new token");
    mount3d(viewerBox, "session", id, token()).then(watchFrame);
  };
  document.addEventListener("exorehab:token", onToken);

  return () => {
    alive = false;
    clearInterval(poll);
    cancelAnimationFrame(raf);
    clearTimeout(retryTimer);
    document.removeEventListener("exorehab:estop", onEstop);
    document.removeEventListener("exorehab:token", onToken);
    if (ws) ws.close(1000, "page left");
    for (const c of errCharts) c.destroy();
    torqueChart.destroy();
    timeline.destroy();
    if (dialog.open) dialog.close();
  };
}

// The state's short name on the badge ("running"; its data-state is the state's id).
function stateName(state) {
  return t(`live.state.${state}`);
}

// Write a text only when it changes (a status message every ~100 ms: unchanged texts
// cost the page no style or layout work).
function setText(node, text) {
  if (node.textContent !== text) node.textContent = text;
}

function defaultColumns() {
  const names = ["t", "state"];
  for (const g of ["q", "q_ref", "phi", "tau", "s"]) for (let j = 1; j <= 7; j++) names.push(`${g}${j}`);
  return columnIndex(names);
}

function columnIndex(names) {
  const at = (name) => names.indexOf(name);
  const group = (g) => Array.from({ length: 7 }, (_, j) => at(`${g}${j + 1}`));
  return { t: at("t"), q: group("q"), q_ref: group("q_ref"), phi: group("phi"), tau: group("tau") };
}
