// The 3D view (viser) in an iframe from an origin of its own: the viewer listener
// (app/viewer/listener.py, EXOREHAB_VIEWER_PORT; behind the proxy, port 8443 of the site),
// which serves only viser's page (/viser/) and its WebSocket relays, every answer with
// `Origin-Agent-Cluster: ?1` (app/server/headers.py ViewerHeadersMiddleware).
//
// Why (issue 10, "STOP waits behind the 3D view"): a same-origin iframe shares the
// page's renderer process and main thread, and viser renders continuously (three.js);
// with software WebGL (SwiftShader, headless Chromium on the 2-core VM) the page's main
// thread stalled for seconds (2.6 s, 18.8 s measured) and one STOP click reached the
// server 15 s late. What was tried:
// - sandbox="allow-scripts" (an opaque origin): its own process only with site
//   isolation on (--site-per-process in the headless shell), and viser's client cannot
//   start its module blob: worker there, so the arm never arrives. Not used.
// - another origin (another port of the same host) WITHOUT the header: same site, so
//   the same process (a 3 s busy loop in the frame stalled the parent 3.0 s, with or
//   without --site-per-process).
// - another origin WITH `Origin-Agent-Cluster: ?1`: origin-keyed agent cluster, its own
//   renderer process with no browser flag (busy loop: parent's worst gap 19 ms); desktop
//   Chrome the same. CHOSEN. The dashboard's CSP frame-src names that origin; the view's
//   frame-ancestors names the dashboard's. The page cannot reach into the frame.
// - and the frame renders at most 30 frames a second (app/viewer/client.py FRAME_HEAD
//   caps requestAnimationFrame: the hub changes the scene 30 times a second), less
//   software-WebGL work competing with the page for the CPU.
// - STOP itself goes to the runtime's listener (estop.js); Escape in the frame reaches
//   STOP by postMessage (FRAME_HEAD's forwarder; estop.js checks event.source and the
//   frame's origin).
// Measured: `exorehab bench --only browser --json` (app/bench_browser.py); the figures,
// with and without this view, and what else was changed for STOP (the page's plots
// drawn a few at a time, STOP on pointerdown, the listener's connection kept open):
// README, "STOP in the browser". Before the plots' change the page missed the 100 ms
// target with or without the view (p99 136 ms with it, 117 ms without, load ~3.5):
// the view was no longer the cause once isolated.
//
// URL contract (app/server/routers/viewer.py): POST .../view-token answers
// {token, viewer_url}; the iframe is
//   <viewer_url>/viser/?websocket=<encodeURIComponent(ws[s]://<viewer host>/api/v1/<sessions|exercises>/<id>/viser?token=<view token>)>
// The WebSocket URL must be absolute: viser opens it from a worker.

import { t } from "./i18n.js";

const KINDS = { session: "sessions", exercise: "exercises" };

/** The iframe src of the 3D view of a session (id: number) or an exercise (id: string),
 * on the viewer's own origin `base` (the view-token answer's `viewer_url`). */
export function viewerSrc(kind, id, token, base) {
  const collection = KINDS[kind];
  if (!collection) throw new Error(`viewerSrc: kind must be "session" or "exercise", not ${kind}`);
  if (id === undefined || id === null || String(id) === "") throw new Error("viewerSrc: id is required");
  if (!token) throw new Error("viewerSrc: a bearer token is required");
  if (!base) throw new Error("viewerSrc: the viewer's base URL is required");
  const root = new URL(base);
  if (root.protocol !== "http:" && root.protocol !== "https:") {
    throw new Error(`viewerSrc: the viewer's base URL must be http(s), not ${base}`);
  }
  const prefix = root.pathname.replace(/\/+$/, "");
  const scheme = root.protocol === "https:" ? "wss:" : "ws:";
  const ws =
    `${scheme}//${root.host}${prefix}/api/v1/${collection}/` +
    `${encodeURIComponent(String(id))}/viser?token=${encodeURIComponent(token)}`;
  return `${root.origin}${prefix}/viser/?websocket=${encodeURIComponent(ws)}`;
}

/** A token that opens only this one 3D view (POST .../view-token with the login's
 * bearer): the iframe's URL carries it, never the login token, because viser's client
 * shows its server URL in its panel and logs it to the console. Resolves to
 * {token, base}: base is the viewer's own origin (viewer_url). */
export async function viewToken(kind, id, token) {
  const collection = KINDS[kind];
  if (!collection) throw new Error(`viewToken: kind must be "session" or "exercise", not ${kind}`);
  const response = await fetch(`/api/v1/${collection}/${encodeURIComponent(String(id))}/view-token`, {
    method: "POST",
    headers: { Authorization: `Bearer ${token}`, Accept: "application/json" },
    cache: "no-store",
  });
  if (!response.ok) throw new Error(`the 3D view was refused (${response.status})`);
  const body = await response.json();
  return { token: body.token, base: body.viewer_url };
}

/** Put the 3D view in `container` (replacing an earlier one); resolves to the iframe. */
export async function mountViewer(container, kind, id, token) {
  const view = await viewToken(kind, id, token);
  const old = container.querySelector("iframe#viewer");
  if (old) old.remove();
  const frame = document.createElement("iframe");
  frame.id = "viewer";
  frame.title = t("live.view3d");
  frame.src = viewerSrc(kind, id, view.token, view.base);
  frame.setAttribute("referrerpolicy", "no-referrer");
  frame.style.width = "100%";
  frame.style.height = "100%";
  frame.style.border = "0";
  container.appendChild(frame);
  return frame;
}
