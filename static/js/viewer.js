// The 3D view (viser) in an iframe of the dashboard's own origin (/viser/).
//
// Issue 10, "STOP waits behind the 3D view": a same-origin iframe shares the page's
// renderer process and main thread, and viser renders continuously (three.js); with
// software WebGL (SwiftShader, headless Chromium on the 2-core VM) the page's main
// thread stalled for up to 2.6 s and one STOP click reached the server 15 s late.
// What was tried (this session; figures from `python -m app.bench_browser`, see there):
// - sandbox="allow-scripts" without allow-same-origin (an opaque origin): Chromium
//   puts such a frame in its own renderer process only with site isolation on
//   (desktop Chrome; headless shell needs --site-per-process: without it a 3 s busy
//   loop in the frame stalled the parent 3.0 s, with it 21 ms). But viser's client
//   then cannot connect: it opens its WebSocket in a *module* worker from a blob: URL,
//   which an opaque origin may not start (classic blob: workers do start), so the arm
//   never arrives. NOT enabled. What is left to make it work: a Worker shim in the
//   page the dashboard serves (app/viewer/client.py FRAME_HEAD), or /viser/ on an
//   origin of its own (another port) framed with allow-same-origin.
// - STOP itself goes to the runtime's listener (estop.js), and Escape in the frame
//   reaches STOP by postMessage (FRAME_HEAD's forwarder; estop.js checks event.source),
//   which works the same once the frame is isolated.
// Measured with this (same-origin) frame, 3 rounds x 5 clicks, realtime session, the
// arm moving, 2-core VM shared with other work, click -> server receipt (dashboard's
// endpoint): view open p50 9 / p99 63 / max 67 ms, but the page's main thread stalled
// up to 18.8 s (55 gaps > 100 ms): a click in such a stall waits it out; no view: p50
// 36 / p99 104 / max 108 ms (the VM's load), main thread max gap 0.22 s.
//
// URL contract (app/viewer/relay.py):
//   /viser/?websocket=<encodeURIComponent(ws[s]://<host>/api/v1/<sessions|exercises>/<id>/viser?token=<bearer>)>
// The WebSocket URL must be absolute: viser opens it from a worker.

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
  frame.title = "3D view";
  frame.src = viewerSrc(kind, id, view.token, view.base);
  frame.setAttribute("referrerpolicy", "no-referrer");
  frame.style.width = "100%";
  frame.style.height = "100%";
  frame.style.border = "0";
  container.appendChild(frame);
  return frame;
}
