// The single-page app: hash routes, the signed-in frame, and the test hook.
//
//   #/login                    sign in (every route shows it while signed out)
//   #/patients                 list          #/patients/new, #/patients/{id}   form
//   #/patients/{id}/assess     assessment with the robot (active range of motion)
//   #/patients/{id}/progress   trends and two sessions side by side
//   #/patients/{id}/report     the printable course report (?from=&to=)
//   #/exercises                library       #/exercises/{id}                  detail
//   #/exercises/new            the exercise editor (?from={id}: start from that one)
//   #/teach                    teach and replay: record a guided movement (?patient={id})
//   #/sessions/new             set up a session
//   #/sessions/{id}            the live view (STOP, Start/Pause/Resume/Stop, plots)
//   #/history                  past sessions #/history/{id}, #/history/{id}/report
//   #/users                    user management (admins; the nav link shows for them only)
//
// Each page module exports render(main, params, query) and may return a cleanup
// function, called when the user leaves the page (it closes streams and timers).

import { clearSession, currentUser, logout, patch, setSession, setUnauthorizedHandler, token } from "./api.js";
import { loadClinic } from "./dates.js";
import { clear, failure, h, options, pageTitle } from "./dom.js";
import { installEstop, placeEstop } from "./estop.js";
import { language, LANGUAGES, onLanguage, remembered, setLanguage, t } from "./i18n.js";

// The end-to-end tests' hook: frames received from live streams, plot redraws.
window.exorehab = { frames: 0, plotUpdates: 0 };

const ROUTES = [
  [/^\/login$/, "login", () => import("./pages/login.js"), []],
  [/^\/patients$/, "patients", () => import("./pages/patients.js"), []],
  [/^\/patients\/new$/, "patients", () => import("./pages/patient_form.js"), []],
  [/^\/patients\/(\d+)$/, "patients", () => import("./pages/patient_form.js"), ["id"]],
  [/^\/patients\/(\d+)\/assess$/, "patients", () => import("./pages/assessment.js"), ["id"]],
  [/^\/patients\/(\d+)\/progress$/, "patients", () => import("./pages/progress.js"), ["id"]],
  [/^\/patients\/(\d+)\/report$/, "report", () => import("./pages/report.js"), ["patient"]],
  [/^\/exercises$/, "exercises", () => import("./pages/exercises.js"), []],
  [/^\/exercises\/new$/, "exercises", () => import("./pages/exercise_editor.js"), []],
  [/^\/exercises\/([a-z0-9][a-z0-9-]*)$/, "exercises", () => import("./pages/exercise.js"), ["id"]],
  [/^\/teach$/, "exercises", () => import("./pages/teach.js"), []],
  [/^\/sessions\/new$/, "sessions", () => import("./pages/session_new.js"), []],
  [/^\/sessions\/(\d+)$/, "live", () => import("./pages/session_live.js"), ["id"]],
  [/^\/history$/, "history", () => import("./pages/history.js"), []],
  [/^\/history\/(\d+)$/, "history", () => import("./pages/history_session.js"), ["id"]],
  [/^\/history\/(\d+)\/report$/, "report", () => import("./pages/report.js"), ["id"]],
  [/^\/users$/, "users", () => import("./pages/users.js"), []],
];

let cleanup = null;
let generation = 0;

function parseHash() {
  const raw = location.hash.replace(/^#/, "") || "/";
  const [path, qs = ""] = raw.split("?");
  return { path, query: new URLSearchParams(qs) };
}

export function go(hash) {
  if (location.hash === hash) route();
  else location.hash = hash;
}

function signedIn() {
  return Boolean(token() && currentUser());
}

function frame(on, section) {
  document.getElementById("top").hidden = !on;
  const user = currentUser();
  document.getElementById("who").textContent = user
    ? t("app.who", { user: user.username, role: t(`role.${user.role}`) })
    : "";
  if (user && user.language && user.language !== language()) setLanguage(user.language);
  if (user && !user.language) {
    // no choice of the account's own: the clinic's default (GET /clinic)
    loadClinic().then((c) => {
      if (c && !currentUser()?.language && currentUser()?.id === user.id) setLanguage(c.language);
    });
  }
  languagePicker.value = language();
  document.getElementById("nav-users").hidden = !(user && user.role === "admin"); // the API refuses others too
  for (const a of document.querySelectorAll("[data-nav]")) {
    if (a.dataset.nav === section) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  document.body.dataset.page = section || "";
}

async function route() {
  const mine = ++generation;
  if (cleanup) {
    try {
      cleanup();
    } catch (e) {
      console.error(e);
    }
    cleanup = null;
  }
  const main = document.getElementById("main");
  let { path, query } = parseHash();
  if (!signedIn()) {
    if (path !== "/login") {
      const next = location.hash && path !== "/" ? location.hash : "";
      history.replaceState(null, "", next ? `#/login?next=${encodeURIComponent(next)}` : "#/login");
      ({ path, query } = parseHash());
    }
  } else if (path === "/" || path === "/login") {
    history.replaceState(null, "", "#/patients");
    ({ path, query } = parseHash());
  }
  const found = ROUTES.find(([re]) => re.test(path));
  if (!found) {
    frame(signedIn(), "");
    placeEstop(null);
    pageTitle(t("app.notFound"));
    clear(main, h("h1", {}, t("app.pageNotFound")), h("p", {}, h("a", { href: "#/patients" }, t("app.goStart"))));
    return;
  }
  const [re, section, load, names] = found;
  const match = re.exec(path);
  const params = Object.fromEntries(names.map((n, i) => [n, match[i + 1]]));
  frame(section !== "login" && signedIn(), section);
  placeEstop(section === "live" ? Number(params.id) : null);
  try {
    const page = await load();
    if (mine !== generation) return; // the user has moved on
    const result = await page.render(main, params, query);
    if (mine !== generation) {
      if (typeof result === "function") result();
      return;
    }
    cleanup = typeof result === "function" ? result : null;
  } catch (e) {
    if (mine !== generation) return;
    console.error(e);
    failure(main, e);
  }
}

// Signing out keeps the note of a live session: whoever signs in next sees its STOP
// (if the session is theirs to see).
function signOut(message) {
  const back = parseHash().path;
  clearSession();
  if (message) {
    sessionStorage.setItem("exorehab.flash", message);
    go(`#/login?next=${encodeURIComponent(`#${back}`)}`);
  } else {
    go("#/login");
  }
}

// The server says why in words when it signed the user out (idle, sign-out elsewhere, a
// password or role change: "Signed out after 30 minutes without activity: …").
setUnauthorizedHandler((err) => {
  if (!signedIn()) return;
  const said = err && /^(Signed out|Déconnecté)/i.test(err.message) ? err.message : "";
  signOut(said || t("app.expired"));
});

document.getElementById("sign-out").addEventListener("click", async () => {
  await logout();
  signOut("");
});
setLanguage(currentUser()?.language || remembered());

// The language: the account's (kept by the server, PATCH /users/me), else what this
// browser used last. Choosing another one in the frame keeps it for the account and
// shows the page again in it.
const languagePicker = options(
  h("select", { id: "language", "aria-label": t("app.language") }),
  LANGUAGES,
  language(),
);
document.getElementById("language-slot").replaceChildren(languagePicker);
languagePicker.addEventListener("change", async () => {
  const code = languagePicker.value;
  const user = currentUser();
  if (user && token()) setSession(token(), { ...user, language: code }); // before the page is shown again
  setLanguage(code);
  if (!user || !token()) return;
  try {
    const me = await patch("/users/me", { language: code });
    setSession(token(), me);
  } catch (e) {
    console.error(e); // shown in this language all the same; kept at the next choice
  }
});
onLanguage(() => {
  languagePicker.setAttribute("aria-label", t("app.language"));
  route(); // the page again, in the new language
});

installEstop();
window.addEventListener("hashchange", route);
route();
