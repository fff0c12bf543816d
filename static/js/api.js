// The REST client: bearer token from sessionStorage, JSON in and out, and the API's
// errors turned into plain words (FastAPI 422 lists, 409/404 strings, 401/429); the
// token refreshed before it expires while the page is in use (POST /auth/refresh).

import { language, t } from "./i18n.js";

export const API = "/api/v1";
const TOKEN_KEY = "exorehab.token";
const TOKEN_AT_KEY = "exorehab.token_at"; // when this page received it (this clock, ms)
const USER_KEY = "exorehab.user";

export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function currentUser() {
  try {
    return JSON.parse(sessionStorage.getItem(USER_KEY) || "null");
  } catch {
    return null;
  }
}

function storeToken(accessToken) {
  sessionStorage.setItem(TOKEN_KEY, accessToken);
  sessionStorage.setItem(TOKEN_AT_KEY, String(Date.now()));
  scheduleRefresh();
}

export function setSession(accessToken, user) {
  storeToken(accessToken);
  sessionStorage.setItem(USER_KEY, JSON.stringify(user));
}

export function clearSession() {
  clearTimeout(refreshTimer);
  sessionStorage.removeItem(TOKEN_KEY);
  sessionStorage.removeItem(TOKEN_AT_KEY);
  sessionStorage.removeItem(USER_KEY);
}

// -- the sliding refresh ---------------------------------------------------------------
// A token lasts EXOREHAB_TOKEN_MINUTES from its making. While the page is in use (a
// key, a click, a touch, the wheel, or an API request since the token came), it is
// exchanged for a fresh one (POST /auth/refresh: same user, same token version) a few
// minutes before it expires. The moment is reckoned from the token's lifetime (exp −
// iat, read from its payload) and when this page received it, so a computer whose
// clock is off refreshes on time all the same. The server does not count a refresh as
// activity: its idle timeout still signs out a user who does nothing, and a revoked
// token is never refreshed. A failed refresh changes nothing here: a 401 takes the
// normal path (the login page, saying why); anything else is tried again at a later
// use, until the token expires and the next request answers 401.
const REFRESH_BEFORE_MS = 5 * 60_000;
const REFRESH_RETRY_MS = 30_000;
let refreshTimer = null;
let refreshing = false;
let lastUse = 0; // this clock, ms
let retryAfter = 0;

// The payload of a JWT ({} when it is not one).
function claims(tok) {
  try {
    const b64 = tok.split(".")[1].replace(/-/g, "+").replace(/_/g, "/");
    return JSON.parse(atob(b64.padEnd(Math.ceil(b64.length / 4) * 4, "="))) || {};
  } catch {
    return {};
  }
}

// When (this clock, ms) the token was received (0: not known) and is due for a refresh.
function refreshPlan(tok) {
  const { iat, exp } = claims(tok);
  if (!Number.isFinite(iat) || !Number.isFinite(exp) || exp <= iat) return null;
  const lifetime = (exp - iat) * 1000;
  const received = Number(sessionStorage.getItem(TOKEN_AT_KEY)) || 0;
  const from = received || iat * 1000; // unknown: the server's clock is the best guess
  return { received, due: from + lifetime - Math.min(REFRESH_BEFORE_MS, lifetime / 2) };
}

function scheduleRefresh() {
  clearTimeout(refreshTimer);
  const plan = token() && refreshPlan(token());
  if (plan) refreshTimer = setTimeout(maybeRefresh, Math.max(0, plan.due - Date.now()));
}

async function maybeRefresh() {
  const tok = token();
  const plan = tok && refreshPlan(tok);
  const now = Date.now();
  if (!plan || refreshing || now < plan.due || now < retryAfter || lastUse < plan.received) {
    return; // not due, or the page has not been used since the token came
  }
  refreshing = true;
  try {
    const fresh = await request("POST", "/auth/refresh", { use: false });
    if (token() === tok) {
      // not signed out meanwhile: keep it, and tell the pages whose sockets carry the
      // old one (a live stream, a 3D view), which the server closes when it expires
      storeToken(fresh.access_token);
      document.dispatchEvent(new CustomEvent("exorehab:token"));
    }
  } catch {
    retryAfter = Date.now() + REFRESH_RETRY_MS; // a 401 has signed the page out already
  } finally {
    refreshing = false;
  }
}

// The page is in use: refresh now if the token is due (else at its time).
function noteUse() {
  lastUse = Date.now();
  maybeRefresh();
}

// (a browser page only: the UI tests import these modules in Node, where window is a stub)
if (typeof window !== "undefined" && typeof window.addEventListener === "function") {
  for (const type of ["pointerdown", "keydown", "wheel"]) {
    window.addEventListener(type, noteUse, { capture: true, passive: true });
  }
  scheduleRefresh(); // a token kept over a reload
}

// Signs out on the server (POST /auth/logout: every token of this user is refused from
// then on, on every device), and forgets the token here whatever the answer (already
// signed out, no network: the token still expires).
export async function logout() {
  const tok = token();
  clearSession();
  if (!tok) return;
  try {
    await fetch(`${API}/auth/logout`, {
      method: "POST",
      headers: { Authorization: `Bearer ${tok}` },
    });
  } catch {
    // unreachable server: nothing more to do here
  }
}

// Called with the error when a request answers 401 (the app sends the user to login).
let onUnauthorized = () => {};
export function setUnauthorizedHandler(fn) {
  onUnauthorized = fn;
}

// An error answer: `message` is one sentence for the user; `fields` maps a field path
// ("code", "rom_lower_deg.3", "exercises.0.speed") to its messages.
export class ApiError extends Error {
  constructor(status, message, fields = {}, retryAfter = null) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.fields = fields;
    this.retryAfter = retryAfter;
  }
}

// pydantic's error types in words (lang: "error.field.*"); other types keep the
// server's message, which it writes in the language the request asks for.
const PLAIN = {
  missing: "missing",
  float_parsing: "number",
  float_type: "number",
  int_parsing: "whole",
  int_type: "whole",
  int_from_float: "whole",
  finite_number: "finite",
  bool_parsing: "bool",
  literal_error: "choice",
  extra_forbidden: "extra",
  string_pattern_mismatch: "pattern",
};

// One pydantic error in plain words ("Input should be greater than 0" → "must be greater than 0").
export function plainMessage(err) {
  if (PLAIN[err.type]) return t(`error.field.${PLAIN[err.type]}`);
  if (!err.msg) return t("error.field.invalid");
  let msg = String(err.msg);
  msg = msg.replace(/^Value error, /, "");
  msg = msg.replace(/^Input should be /, "must be ");
  msg = msg.replace(/^String should have /, "must have ");
  msg = msg.replace(/^List should have /, "must have ");
  return msg;
}

// {detail: [...]} | {detail: "text"} → ApiError fields and message.
export function parseError(status, body, retryAfter = null) {
  const detail = body && typeof body === "object" ? body.detail : body;
  if (Array.isArray(detail)) {
    const fields = {};
    const lines = [];
    for (const err of detail) {
      const loc = (err.loc || []).filter((p, i) => !(i === 0 && (p === "body" || p === "query")));
      const key = loc.join(".");
      const text = plainMessage(err);
      (fields[key] ||= []).push(text);
      lines.push(key ? `${key}: ${text}` : text);
    }
    const message =
      lines.length === 1
        ? t("error.checkOne", { problem: lines[0] })
        : t("error.checkMany", { n: lines.length });
    const err = new ApiError(status, message, fields, retryAfter);
    err.detail = detail; // the raw list: loc and ctx (the exercise editor places a problem in its cell)
    return err;
  }
  if (typeof detail === "string" && detail) {
    const text = detail.charAt(0).toUpperCase() + detail.slice(1);
    return new ApiError(status, /[.!?]$/.test(text) ? text : `${text}.`, {}, retryAfter);
  }
  const known = [400, 401, 403, 404, 409, 413, 422, 429, 503];
  return new ApiError(
    status,
    known.includes(status) ? t(`error.status.${status}`) : t("error.status.other", { status }),
  );
}

async function readBody(response) {
  const type = response.headers.get("content-type") || "";
  if (response.status === 204) return null;
  if (type.includes("application/json")) {
    try {
      return await response.json();
    } catch {
      return null;
    }
  }
  return await response.text();
}

// fetch with the token; resolves to the parsed body (or the Response when raw) and
// rejects with an ApiError. `body` objects are sent as JSON; URLSearchParams as a form.
// `use: false`: the page's own housekeeping, not the user's use of it (the refresh).
export async function request(
  method,
  path,
  { body, raw = false, auth = true, signal, use = true } = {},
) {
  // the server writes its messages in the language asked for (the user's choice)
  const headers = { Accept: "application/json", "Accept-Language": language() };
  const tok = token();
  if (auth && tok) headers.Authorization = `Bearer ${tok}`;
  if (auth && use) noteUse();
  let payload;
  if (body instanceof URLSearchParams || body instanceof FormData) {
    payload = body;
  } else if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(API + path, { method, headers, body: payload, signal });
  } catch (e) {
    if (e && e.name === "AbortError") throw e;
    throw new ApiError(0, t("error.unreachable"));
  }
  if (!response.ok) {
    const retry = response.headers.get("retry-after");
    const err = parseError(response.status, await readBody(response), retry);
    // a 401 for a token no longer in hand (refreshed, or signed out meanwhile) is not
    // this page's: the next request, with the token in hand, tells
    if (response.status === 401 && auth && token() === tok) onUnauthorized(err);
    // sent with no token at all: the page was signed out while it worked (the login
    // already says why); a page must not cover that with "Not authenticated."
    if (response.status === 401 && auth && !tok) err.signedOut = true;
    throw err;
  }
  return raw ? response : readBody(response);
}

export const get = (path, opts) => request("GET", path, opts);
export const post = (path, body, opts = {}) => request("POST", path, { ...opts, body });
export const patch = (path, body, opts = {}) => request("PATCH", path, { ...opts, body });

export async function login(username, password) {
  const form = new URLSearchParams({ username, password });
  const tok = await request("POST", "/auth/token", { body: form, auth: false });
  storeToken(tok.access_token);
  try {
    const me = await get("/users/me");
    setSession(tok.access_token, me);
    return me;
  } catch (e) {
    clearSession();
    throw e;
  }
}

// Every item of a paged list (`limit` per page, bounded by `max` items).
export async function getAll(path, { limit = 200, max = 5000 } = {}) {
  const items = [];
  const sep = path.includes("?") ? "&" : "?";
  for (let offset = 0; offset < max; offset += limit) {
    const page = await get(`${path}${sep}limit=${limit}&offset=${offset}`);
    items.push(...page.items);
    if (items.length >= page.total || page.items.length === 0) break;
  }
  return items;
}

// Download an authorised file (the API wants a bearer header, so no plain link).
export async function download(path, fallbackName) {
  const response = await request("GET", path, { raw: true });
  const blob = await response.blob();
  const disposition = response.headers.get("content-disposition") || "";
  const match = /filename="?([^";]+)"?/.exec(disposition);
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url;
  a.download = match ? match[1] : fallbackName;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
  return a.download;
}

// The live stream's URL (browsers cannot send headers on a WebSocket).
export function streamUrl(sessionId) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const tok = encodeURIComponent(token() || "");
  return `${scheme}//${location.host}${API}/sessions/${sessionId}/stream?token=${tok}`;
}
