// The 3D view, from the viewer's own module (static/js/viewer.js, mountViewer()).
// The import is guarded: without that module, or if it fails, the page works on and
// the box says so. Nothing safety-related goes through the 3D view.

import { t } from "./i18n.js";

export async function mount3d(container, kind, id, token) {
  let mod = null;
  try {
    mod = await import("./viewer.js");
  } catch (e) {
    console.warn("3D view unavailable:", e);
  }
  if (!mod || typeof mod.mountViewer !== "function") {
    container.replaceChildren();
    const p = document.createElement("p");
    p.className = "viewer-missing";
    p.textContent = t("live.view3dMissing");
    container.append(p);
    return null;
  }
  try {
    return await mod.mountViewer(container, kind, id, token);
  } catch (e) {
    console.warn("3D view failed:", e);
    const p = document.createElement("p");
    p.className = "viewer-missing";
    p.textContent = t("live.view3dFailed");
    container.replaceChildren(p);
    return null;
  }
}
