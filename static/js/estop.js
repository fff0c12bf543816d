// The emergency stop: one fixed button (#estop, first in the tab order) that POSTs
// the stop with fetch directly: no other module, no WebSocket and never the 3D view is
// in its path, so it works when those lag or fail.
//
// Where it goes: the session's `estop_url` (GET /api/v1/sessions/{id}; the control
// runtime's own listener, which shares nothing with the web process, app/runtime/estop.py),
// absolute (the listener's own host or port: another origin, allowed by the dashboard's
// CSP connect-src, app/server/headers.py csp()) or relative (/estop/12 behind the proxy).
// It is a CORS *simple* request (POST, text/plain, the login token in the body): no
// preflight round trip before the stop. If the session has no estop_url, or the
// listener does not confirm (unreachable, refused, an answer that is not a stop), the
// dashboard's POST /api/v1/sessions/{id}/estop is tried at once: stopping twice is
// harmless, not stopping is not.
//
// It shows while a session is live: on that session's live page (where Escape
// presses it too) and on every other page until the session is seen to end.
//
// As fast as the page allows (issue 10: click → receipt p99 <= 100 ms; the figures of
// `exorehab bench --only browser` and the alternatives measured: README, "STOP in the
// browser"):
// - STOP acts on `pointerdown` of the primary button (as a hardware e-stop acts on
//   press, not release): the browser's mouseup round trip is not waited for. The click
//   that follows a pointer press is not a second press; a click without a pointer
//   (Enter or Space on the focused button: `detail` 0) presses. Escape acts on keydown.
// - the request is made before it is needed (prepare(): URL, body and options, for the
//   session and login token); press() hands it to fetch before anything else (no await,
//   no DOM work, no JSON building first), then updates the page.
// - the connection to the listener is opened before the first press and kept open
//   (warm(): a GET /estop/healthz, then every WARM_MS while the button shows), so no
//   press waits for a TCP (or, behind the proxy, TLS) handshake.

import { API, token } from "./api.js";
import { t } from "./i18n.js";

const LIVE_KEY = "exorehab.live";
const LIVE_STATES = new Set(["armed", "running", "paused"]);

const bar = () => document.getElementById("estop-bar");
const button = () => document.getElementById("estop");
const help = () => document.getElementById("estop-help");
const latchedNote = () => document.getElementById("estop-latched");

let target = null; // the session the button stops
const estopUrls = new Map(); // session id → its estop_url (null: the dashboard's endpoint)
const WARM_MS = 20_000; // the listener's connection is used this often (kept open)
let warmTimer = null;
let prepared = null; // the next press's request: {id, url, tok, init}

// The live page and the poll report the session resource: keep where its STOP goes.
export function noteSession(s) {
  if (!s || !Number.isInteger(s.id)) return;
  const url = typeof s.estop_url === "string" && s.estop_url ? s.estop_url : null;
  const known = estopUrls.has(s.id) && estopUrls.get(s.id) === url;
  estopUrls.set(s.id, url);
  if (!known && s.id === target) {
    prepare(s.id);
    warm();
  }
}

// The request a press of session `id` sends (made once per session, URL and token).
export function prepare(id) {
  const url = estopUrls.get(id) || null;
  const tok = token() || "";
  if (prepared && prepared.id === id && prepared.url === url && prepared.tok === tok) return prepared;
  const init = url
    ? {
        // the runtime's listener: a simple request (no preflight), the token in the body
        method: "POST",
        headers: { "Content-Type": "text/plain" },
        body: JSON.stringify({ token: tok }),
        mode: "cors",
        credentials: "omit",
        cache: "no-store",
        priority: "high",
      }
    : null;
  prepared = { id, url, tok, init };
  return prepared;
}

// Open (or keep open) the connection to the listener of the shown session's STOP: the
// same kind of request as the stop (CORS, no credentials: the same connection pool).
function warm() {
  const url = target === null ? null : estopUrls.get(target);
  if (!url) return;
  let health;
  try {
    health = new URL("/estop/healthz", new URL(url, window.location.href)).href;
  } catch {
    return;
  }
  fetch(health, { mode: "cors", credentials: "omit", cache: "no-store" }).catch(() => {});
}

async function learnEstopUrl(id) {
  if (estopUrls.has(id)) return;
  try {
    const response = await fetch(`${API}/sessions/${id}`, {
      headers: { Authorization: `Bearer ${token() || ""}`, Accept: "application/json" },
      cache: "no-store",
    });
    if (response.ok) noteSession(await response.json());
  } catch {
    // unknown for now: STOP uses the dashboard's endpoint
  }
}

async function answer(response) {
  const body = await response.json().catch(() => null);
  if (!response.ok) {
    const why = body && typeof body.detail === "string" ? body.detail : t("live.estop.errorStatus", { status: response.status });
    throw new Error(why);
  }
  return body;
}

// The runtime listener's answer to the stop press() sent.
async function listenerAnswer(id, sent) {
  const body = await answer(await sent);
  if (!body || body.state === undefined) throw new Error("the stop listener gave no state");
  return { ...body, id: Number.isInteger(body.session) ? body.session : id };
}

async function pressDashboard(id) {
  const response = await fetch(`${API}/sessions/${id}/estop`, {
    method: "POST",
    headers: { Authorization: `Bearer ${token() || ""}`, Accept: "application/json" },
    keepalive: true,
    cache: "no-store",
  });
  return answer(response);
}
let onLivePage = false;
let pollTimer = null;

export function liveSession() {
  const v = Number(sessionStorage.getItem(LIVE_KEY));
  return Number.isInteger(v) && v > 0 ? v : null;
}

// The live page reports every state it sees: live states keep the stop on every page.
export function noteState(sessionId, state) {
  if (LIVE_STATES.has(state)) sessionStorage.setItem(LIVE_KEY, String(sessionId));
  else if (liveSession() === sessionId) sessionStorage.removeItem(LIVE_KEY);
}

// the keys of the latched note's words (read in the current language at each use)
const LATCH_TEXT = {
  estop: "estop.latchedBar",
  fault: "live.estop.latchedFault",
  aborted: "live.estop.latchedAborted",
};

// Show (or hide) the latched note beside STOP; `kind` is estop | fault | aborted.
export function setLatched(latched, kind = "estop") {
  const note = latchedNote();
  const text = t(LATCH_TEXT[kind] || LATCH_TEXT.estop);
  if (note.textContent !== text) note.textContent = text;
  note.hidden = !latched;
  bar().classList.toggle("latched", Boolean(latched));
}

// The re-arm dialog (session_live.js: a modal <dialog class="rearm-dialog">, offered
// while the session is stopped). Escape there closes the dialog, as Escape closes any
// dialog: the torque is off, there is nothing to stop. Should the session be live
// again all the same (armed, running or paused: <body data-session-state>, e.g.
// started from another screen before the page's next poll), Escape presses STOP as
// everywhere else, and the dialog is closed after the stop has left, so that nothing
// stays over the page. Escape anywhere else on the live page presses STOP.
function openRearmDialog() {
  return document.querySelector("dialog.rearm-dialog[open]");
}

function onKey(event) {
  if (event.key !== "Escape" || event.repeat || !onLivePage || target === null) return;
  const dialog = openRearmDialog();
  if (dialog && !LIVE_STATES.has(document.body.dataset.sessionState)) return; // the dialog's own Escape
  event.preventDefault();
  press();
  if (dialog) dialog.close();
}

// Press: the stop leaves first (the prepared request), then the page says so. Returns
// the session as the API answers it (or throws).
export function press() {
  const id = target;
  if (id === null) return Promise.resolve(null);
  const req = prepare(id);
  const sent = req.init ? fetch(req.url, req.init) : null;
  return confirm(id, sent);
}

async function confirm(id, sent) {
  const b = button();
  b.classList.add("pressed");
  help().textContent = t("live.estop.stopping");
  try {
    let body = null;
    if (sent) {
      try {
        body = await listenerAnswer(id, sent);
      } catch (e) {
        console.warn(`STOP: the e-stop listener did not confirm (${e.message}); trying the dashboard`);
      }
    }
    if (body === null) body = await pressDashboard(id);
    help().textContent = t(body && body.latched ? "live.estop.stopped" : "live.estop.sent");
    help().removeAttribute("role");
    setLatched(Boolean(body && (body.latched || body.state === "faulted")));
    document.dispatchEvent(new CustomEvent("exorehab:estop", { detail: body }));
    return body;
  } catch (e) {
    help().setAttribute("role", "alert");
    help().textContent = t("live.estop.notConfirmed", { why: e.message });
    throw e;
  } finally {
    b.classList.remove("pressed");
  }
}

function show(id) {
  const again = target === id && warmTimer !== null;
  target = id;
  learnEstopUrl(id);
  bar().hidden = false;
  document.body.classList.add("has-estop");
  if (!again) {
    prepare(id);
    warm();
    clearInterval(warmTimer);
    warmTimer = setInterval(warm, WARM_MS);
  }
}

function hide() {
  target = null;
  clearInterval(warmTimer);
  warmTimer = null;
  bar().hidden = true;
  setLatched(false);
  document.body.classList.remove("has-estop");
}

async function checkStillLive() {
  const id = liveSession();
  if (id === null || onLivePage) return;
  try {
    const response = await fetch(`${API}/sessions/${id}`, {
      headers: { Authorization: `Bearer ${token() || ""}` },
      cache: "no-store",
    });
    if (response.status === 404 || response.status === 401) {
      sessionStorage.removeItem(LIVE_KEY);
    } else if (response.ok) {
      const s = await response.json();
      noteSession(s);
      noteState(id, s.state);
      setLatched(Boolean(s.latched));
    }
  } catch {
    return; // the server is unreachable: keep the button
  }
  if (liveSession() === null && !onLivePage) hide();
}

// Called by the router on every page: `liveId` is the live page's session, or null.
export function placeEstop(liveId) {
  onLivePage = liveId !== null;
  clearInterval(pollTimer);
  pollTimer = null;
  if (!token()) {
    hide();
    return;
  }
  const id = liveId ?? liveSession();
  if (id === null) {
    hide();
    return;
  }
  show(id);
  help().textContent = onLivePage ? t("estop.help") : t("live.estop.helpOther", { id });
  help().removeAttribute("role");
  if (!onLivePage) {
    checkStillLive();
    pollTimer = setInterval(checkStillLive, 3000);
  }
}

export function forgetLive() {
  sessionStorage.removeItem(LIVE_KEY);
}

// Escape inside the 3D view presses STOP too. The view is an iframe from its own origin
// (the viewer listener, another port: its own renderer process, viewer.js), so its key
// events never reach this document: the frame posts {exorehab: "escape"}
// (app/viewer/client.py). Only a message whose source is the watched frame's window
// and whose origin is that frame's (its src's) counts; the frame's key events arrive
// only while it has focus, i.e. on the live page. Watching a new frame drops the old one.
let watched = null;

function frameOrigin(frame) {
  try {
    return new URL(frame.src, window.location.href).origin;
  } catch {
    return null;
  }
}

function onFrameMessage(event) {
  if (watched === null || event.source !== watched.contentWindow) return;
  if (event.origin !== frameOrigin(watched)) return;
  if (!event.data || event.data.exorehab !== "escape") return;
  if (onLivePage && target !== null) press().catch(() => {});
}

export function watchFrame(frame) {
  watched = frame || null;
}

// STOP on the pointer's press; a click presses only when no pointer press came first.
let pointerPressAt = -Infinity;

function onPointerDown(event) {
  if (event.button !== 0 || !event.isPrimary) return;
  pointerPressAt = event.timeStamp;
  press().catch(() => {});
}

function onClick(event) {
  // the click of a pointer press already pressed (detail > 0: a pointer's click)
  if (event.detail > 0 && event.timeStamp - pointerPressAt < 5000) return;
  press().catch(() => {});
}

export function installEstop() {
  button().addEventListener("pointerdown", onPointerDown);
  button().addEventListener("click", onClick);
  document.addEventListener("keydown", onKey, true);
  window.addEventListener("message", onFrameMessage);
}
