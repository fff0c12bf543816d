// The 3D view (viser) in an iframe of the dashboard's own origin.
//
// URL contract (app/viewer/relay.py):
//   /viser/?websocket=<encodeURIComponent(ws[s]://<host>/api/v1/<sessions|exercises>/<id>/viser?token=<bearer>)>
// The WebSocket URL must be absolute: viser opens it from a worker.

const KINDS = { session: "sessions", exercise: "exercises" };

/** The iframe src of the 3D view of a session (id: number) or an exercise (id: string). */
export function viewerSrc(kind, id, token) {
  const collection = KINDS[kind];
  if (!collection) throw new Error(`viewerSrc: kind must be "session" or "exercise", not ${kind}`);
  if (id === undefined || id === null || String(id) === "") throw new Error("viewerSrc: id is required");
  if (!token) throw new Error("viewerSrc: a bearer token is required");
  const scheme = window.location.protocol === "https:" ? "wss:" : "ws:";
  const ws =
    `${scheme}//${window.location.host}/api/v1/${collection}/` +
    `${encodeURIComponent(String(id))}/viser?token=${encodeURIComponent(token)}`;
  return `/viser/?websocket=${encodeURIComponent(ws)}`;
}

/** A token that opens only this one 3D view (POST .../view-token with the login's
 * bearer): the iframe's URL carries it, never the login token, because viser's client
 * shows its server URL in its panel and logs it to the console. */
export async function viewToken(kind, id, token) {
  const collection = KINDS[kind];
  if (!collection) throw new Error(`viewToken: kind must be "session" or "exercise", not ${kind}`);
  const response = await fetch(`/api/v1/${collection}/${encodeURIComponent(String(id))}/view-token`, {
    method: "POST",
    headers: { Authorization: `Bearer ${token}`, Accept: "application/json" },
    cache: "no-store",
  });
  if (!response.ok) throw new Error(`the 3D view was refused (${response.status})`);
  return (await response.json()).token;
}

/** Put the 3D view in `container` (replacing an earlier one); resolves to the iframe. */
export async function mountViewer(container, kind, id, token) {
  const view = await viewToken(kind, id, token);
  const old = container.querySelector("iframe#viewer");
  if (old) old.remove();
  const frame = document.createElement("iframe");
  frame.id = "viewer";
  frame.title = "3D view";
  frame.src = viewerSrc(kind, id, view);
  frame.setAttribute("referrerpolicy", "no-referrer");
  frame.style.width = "100%";
  frame.style.height = "100%";
  frame.style.border = "0";
  container.appendChild(frame);
  return frame;
}
