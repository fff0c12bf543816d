// The emergency stop: one fixed button (#estop, first in the tab order) that POSTs
// /sessions/{id}/estop with fetch directly: no other module, no WebSocket and never
// the 3D view is in its path, so it works when those lag or fail.
//
// It shows while a session is live: on that session's live page (where Escape
// presses it too) and on every other page until the session is seen to end.

import { API, token } from "./api.js";

const LIVE_KEY = "exorehab.live";
const LIVE_STATES = new Set(["armed", "running", "paused"]);

const bar = () => document.getElementById("estop-bar");
const button = () => document.getElementById("estop");
const help = () => document.getElementById("estop-help");
const latchedNote = () => document.getElementById("estop-latched");

let target = null; // the session the button stops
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

const LATCH_TEXT = {
  estop: "Emergency stop latched: torque is off. Re-arm before starting again.",
  fault: "Stopped by a safety fault: torque is off. Re-arm before starting again.",
  aborted: "Session aborted: torque is off. Re-arm before starting again.",
};

// Show (or hide) the latched note beside STOP; `kind` is estop | fault | aborted.
export function setLatched(latched, kind = "estop") {
  const note = latchedNote();
  const text = LATCH_TEXT[kind] || LATCH_TEXT.estop;
  if (note.textContent !== text) note.textContent = text;
  note.hidden = !latched;
  bar().classList.toggle("latched", Boolean(latched));
}

function onKey(event) {
  if (event.key === "Escape" && !event.repeat && onLivePage && target !== null) {
    event.preventDefault();
    press();
  }
}

// Press: returns the session as the API answers it (or throws).
export async function press() {
  const id = target;
  if (id === null) return null;
  const b = button();
  b.classList.add("pressed");
  help().textContent = "Stopping…";
  try {
    const response = await fetch(`${API}/sessions/${id}/estop`, {
      method: "POST",
      headers: { Authorization: `Bearer ${token() || ""}`, Accept: "application/json" },
      keepalive: true,
      cache: "no-store",
    });
    const body = await response.json().catch(() => null);
    if (!response.ok) {
      const why = body && typeof body.detail === "string" ? body.detail : `error ${response.status}`;
      throw new Error(why);
    }
    help().textContent = body && body.latched ? "Stopped: torque off." : "Stop sent.";
    help().removeAttribute("role");
    setLatched(Boolean(body && (body.latched || body.state === "faulted")));
    document.dispatchEvent(new CustomEvent("exorehab:estop", { detail: body }));
    return body;
  } catch (e) {
    help().setAttribute("role", "alert");
    help().textContent = `E-stop NOT confirmed (${e.message}): use the robot's hardware stop.`;
    throw e;
  } finally {
    b.classList.remove("pressed");
  }
}

function show(id) {
  target = id;
  bar().hidden = false;
  document.body.classList.add("has-estop");
}

function hide() {
  target = null;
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
  help().textContent = onLivePage
    ? "Emergency stop: torque off at once (Esc)"
    : `Emergency stop of live session ${id}`;
  help().removeAttribute("role");
  if (!onLivePage) {
    checkStillLive();
    pollTimer = setInterval(checkStillLive, 3000);
  }
}

export function forgetLive() {
  sessionStorage.removeItem(LIVE_KEY);
}

// Escape inside the 3D view's iframe (same origin) presses STOP too: key events there
// never reach this document. Re-attached on every load of the frame (viser reloads).
export function watchFrame(frame) {
  if (!frame) return;
  const attach = () => {
    try {
      frame.contentWindow.addEventListener("keydown", onKey, true);
    } catch (e) {
      console.warn("STOP: cannot watch keys in the 3D view:", e);
    }
  };
  frame.addEventListener("load", attach);
  attach();
}

export function installEstop() {
  button().addEventListener("click", () => {
    press().catch(() => {});
  });
  document.addEventListener("keydown", onKey, true);
}
