// The patient screen (patient.html, opened from the live view's "Patient screen"
// button): a second window turned to the patient, large and calm — the target, their
// hand, the repetition count and a few plain words. Nothing on it can be clicked or
// typed into: the therapist drives the session from the live view.
//
// It signs in with the session's viewing token (POST /sessions/{id}/view-token, made by
// the live view: static/js/patient_link.js), never a login: the token opens this
// session's live stream (WS /sessions/{id}/stream, the one the live view reads) and
// nothing else, so the window can stand on a monitor facing the patient. The token
// comes in the URL's fragment (never sent to the server, nor in a Referer), is kept in
// this window's sessionStorage for a reload, and taken out of the address bar. A fresh
// one comes over a BroadcastChannel while the live view refreshes its login
// (patient_link.js), so the screen outlives its first token.
//
// The picture: ONE horizontal track, the target as a large ring moving along it, the
// patient's hand as a dot; the ring fills when the dot is inside it. Why not the hand
// in a plane or the 3D arm: those ask the patient to map a projection onto their own
// body and show joints they are not asked to move; one bar of one joint (the one the
// exercise moves most, patient_words.js mainJoint) is read at a glance from across a
// room, needs no numbers or angles, and "keep the dot in the circle" is an instruction
// anyone follows. The ring's size is the tolerance the words praise (GOOD_DEG, or the
// controller's band when wider), so "Well done" means the dot is in the circle.

import {
  CHANNEL,
  countWords,
  DEFAULT_JOINT,
  feedbackWords,
  GOOD_DEG,
  growRange,
  mainJoint,
  Steady,
  taskWords,
  trackingTone,
  trackPosition,
} from "../patient_words.js";

const DEG = 180 / Math.PI;
const ERROR_WINDOW_S = 1.0; // [s of session time] the error the words follow, averaged
const TRACK = { x0: 90, x1: 910 }; // the SVG's track (viewBox 0 0 1000 240)
const RING_PX = [40, 110]; // the target ring's radius, bounds
const STORE = "exorehab.patient-screen";
const DONE = new Set(["completed", "stopped", "faulted", "aborted"]);

/** The session id and the viewing token: from the URL's fragment
 * (#session=12&token=…&lang=fr, then kept for a reload and taken out of the address bar,
 * the language left in it), else as kept by an earlier load of this window. */
export function credentials(loc = location, store = sessionStorage, hist = history) {
  const args = new URLSearchParams(loc.hash.replace(/^#/, ""));
  const session = Number(args.get("session"));
  const token = args.get("token");
  if (Number.isInteger(session) && session > 0 && token) {
    keep(store, session, token);
    const lang = args.get("lang");
    hist.replaceState(null, "", `#session=${session}${lang ? `&lang=${encodeURIComponent(lang)}` : ""}`);
    return { session, token };
  }
  try {
    const kept = JSON.parse(store.getItem(STORE) || "null");
    if (kept && (!session || kept.session === session)) return kept;
  } catch {
    // nothing usable kept
  }
  return null;
}

function keep(store, session, token) {
  store.setItem(STORE, JSON.stringify({ session, token }));
}

export function render(root, creds) {
  const el = {
    task: root.querySelector("#ps-task"),
    picture: root.querySelector("#ps-picture"),
    target: root.querySelector("#ps-target"),
    hand: root.querySelector("#ps-hand"),
    exercise: root.querySelector("#ps-exercise"),
    count: root.querySelector("#ps-count"),
    countBox: root.querySelector(".ps-count-box"),
    words: root.querySelector("#ps-words"),
  };
  const view = {
    state: null,
    exerciseIndex: null,
    repetition: null,
    plan: [],
    link: creds ? "connecting" : "closed",
    tone: null,
  };
  const steady = new Steady();
  let cols = null;
  let joint = DEFAULT_JOINT;
  let spans = null; // per joint: [min, max] of q_ref [°] in this exercise
  let range = null; // the track's [lo, hi] [°]
  let recent = []; // [t, |e| °] of the main joint, the last ERROR_WINDOW_S
  let lastT = -Infinity;
  let latest = null; // {q, ref, band} of the main joint [°]

  function resetExercise() {
    spans = null;
    range = null;
    recent = [];
    latest = null;
  }

  function take(frames) {
    for (const f of frames) {
      const t = f[cols.t];
      if (t < lastT - 1e-9) resetExercise(); // a new run restarts the clock
      lastT = t;
      const refs = cols.q_ref.map((c) => (f[c] === null ? NaN : f[c] * DEG));
      spans = spans || refs.map(() => [Infinity, -Infinity]);
      refs.forEach((r, j) => {
        if (Number.isFinite(r)) spans[j] = [Math.min(spans[j][0], r), Math.max(spans[j][1], r)];
      });
    }
    const chosen = mainJoint(spans.map(([lo, hi]) => hi - lo), joint);
    if (chosen !== joint) {
      joint = chosen;
      range = null;
      recent = [];
    }
    for (const f of frames) {
      const q = f[cols.q[joint]];
      const ref = f[cols.q_ref[joint]];
      if (q === null || ref === null) continue;
      const phi = f[cols.phi[joint]];
      latest = { q: q * DEG, ref: ref * DEG, band: phi === null ? 0 : Math.abs(phi) * DEG };
      recent.push([f[cols.t], Math.abs(latest.q - latest.ref)]);
      range = growRange(range, [latest.q, latest.ref]);
    }
    const since = lastT - ERROR_WINDOW_S;
    recent = recent.filter(([t]) => t >= since);
  }

  function show() {
    const running = view.state === "running";
    if (running && recent.length && latest) {
      const mean = recent.reduce((a, [, e]) => a + e, 0) / recent.length;
      view.tone = steady.offer(trackingTone(mean, latest.band), performance.now());
    }
    setText(el.words, feedbackWords(view));
    el.words.dataset.tone = running ? view.tone || "good" : "calm";
    const { count, exercise } = countWords(view);
    setText(el.count, count);
    el.countBox.hidden = !count || view.link === "closed";
    setText(el.exercise, exercise);
    setText(el.task, running || view.state === "paused" ? taskWords(joint) : "");
    document.body.dataset.state = view.link === "open" ? view.state || "idle" : view.link;
    el.picture.toggleAttribute("hidden", !latest || view.link === "closed"); // an SVG: no .hidden
    if (!latest) return;
    const width = TRACK.x1 - TRACK.x0;
    const at = (deg) => String(Math.round(TRACK.x0 + trackPosition(range, deg) * width));
    const pxPerDeg = width / (range[1] - range[0]);
    const ring = Math.min(RING_PX[1], Math.max(RING_PX[0], Math.max(GOOD_DEG, latest.band) * pxPerDeg));
    el.target.setAttribute("cx", at(latest.ref));
    el.target.setAttribute("r", String(Math.round(ring)));
    el.hand.setAttribute("cx", at(latest.q));
    el.picture.classList.toggle("on-target", Math.abs(latest.q - latest.ref) * pxPerDeg <= ring);
  }

  let ws = null;
  let retry = 0;
  let timer = null;

  function connect() {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    const url = `${scheme}//${location.host}/api/v1/sessions/${creds.session}/stream?token=${encodeURIComponent(creds.token)}`;
    const sock = new WebSocket(url);
    ws = sock;
    sock.addEventListener("message", (event) => {
      if (sock !== ws) return; // replaced (a fresh token): the new socket carries on
      let msg;
      try {
        msg = JSON.parse(event.data);
      } catch {
        return;
      }
      retry = 0;
      view.link = "open";
      if (Array.isArray(msg.columns)) {
        cols = columnIndex(msg.columns);
        view.plan = Array.isArray(msg.repetitions) ? msg.repetitions : [];
        return;
      }
      if (msg.state === "unavailable") {
        view.link = "unavailable";
        show();
        return;
      }
      if ("state" in msg) view.state = msg.state;
      if (Number.isInteger(msg.exercise_index) && msg.exercise_index !== view.exerciseIndex) {
        if (view.exerciseIndex !== null) resetExercise();
        view.exerciseIndex = msg.exercise_index;
      }
      if ("repetition" in msg) view.repetition = msg.repetition;
      if (cols && Array.isArray(msg.frames) && msg.frames.length) take(msg.frames);
      show();
    });
    sock.addEventListener("close", (event) => {
      if (sock !== ws) return;
      // refused: the token expired or was revoked (a sign-out), or the session is not
      // there; the therapist opens the screen again from the live view
      if (event.code === 4401 || event.code === 4404) {
        view.link = "closed";
        show();
        return;
      }
      // anything else (the network, a restarting server, 4429: too many streams): try
      // again, more slowly each time; an ended session keeps its last words meanwhile
      view.link = DONE.has(view.state) ? "open" : "connecting";
      show();
      retry = Math.min(retry + 1, 10);
      timer = setTimeout(connect, 1000 * retry);
    });
  }

  // a fresh viewing token for this session (patient_link.js): the stream moves to it
  // (the old socket's close is then ignored), and a closed screen comes back
  const channel = creds ? new BroadcastChannel(CHANNEL) : null;
  if (channel) {
    channel.addEventListener("message", (event) => {
      const { session, token } = event.data || {};
      if (session !== creds.session || typeof token !== "string" || !token || token === creds.token) return;
      creds = { session, token };
      keep(sessionStorage, session, token);
      clearTimeout(timer);
      const old = ws;
      connect();
      if (old) old.close(1000, "a new token");
    });
  }

  show();
  if (creds) connect();
  return () => {
    clearTimeout(timer);
    if (channel) channel.close();
    if (ws) ws.close(1000, "screen closed");
  };
}

function setText(node, text) {
  if (node.textContent !== text) node.textContent = text;
}

function columnIndex(names) {
  const at = (name) => names.indexOf(name);
  const group = (g) => Array.from({ length: 7 }, (_, j) => at(`${g}${j + 1}`));
  return { t: at("t"), q: group("q"), q_ref: group("q_ref"), phi: group("phi") };
}
