// The live view's "Patient screen" button: opens the patient screen (patient.html,
// js/pages/patient_screen.js) in a window of its own, for a monitor turned to the
// patient. The window gets the session's viewing token (POST …/view-token), never the
// login: it reads this session's live stream and nothing else. "noopener": the window
// has no handle on this page and does not receive a copy of its sessionStorage (where
// the login token is), so the patient's monitor is never signed in as the therapist.
//
// A viewing token lasts as long as a login (EXOREHAB_TOKEN_MINUTES). When this page's
// login is refreshed (api.js: the "exorehab:token" event), a fresh viewing token goes
// to the open patient screens over a BroadcastChannel (same origin only; the screen
// takes one for its own session only), so a long session's screen does not go dark.
// The screen speaks this page's language (lang= in its link: patient.js).

import { post } from "./api.js";
import { h } from "./dom.js";
import { language, t } from "./i18n.js";
import { CHANNEL } from "./patient_words.js";

export function patientScreenUrl(sessionId, viewToken) {
  return (
    `patient.html#session=${encodeURIComponent(sessionId)}&token=${encodeURIComponent(viewToken)}` +
    `&lang=${encodeURIComponent(language())}`
  );
}

export function patientScreenButton(sessionId) {
  const note = h("span", { class: "hint patient-screen-note", role: "status" });
  const button = h(
    "button",
    { type: "button", class: "secondary small", id: "open-patient-screen" },
    t("patientScreen.open"),
  );
  let handing = false;
  async function handOver() {
    if (!button.isConnected) {
      document.removeEventListener("exorehab:token", handOver); // the live view was left
      return;
    }
    try {
      const view = await post(`/sessions/${sessionId}/view-token`);
      const channel = new BroadcastChannel(CHANNEL);
      channel.postMessage({ session: sessionId, token: view.token });
      channel.close();
    } catch {
      // the screen keeps its token until it expires; the button opens a new one
    }
  }
  button.addEventListener("click", async () => {
    button.disabled = true;
    try {
      const view = await post(`/sessions/${sessionId}/view-token`);
      window.open(patientScreenUrl(sessionId, view.token), "_blank", "noopener,popup,width=1280,height=800");
      note.textContent = t("patientScreen.opened");
      if (!handing) {
        handing = true;
        document.addEventListener("exorehab:token", handOver);
      }
    } catch (e) {
      note.textContent = t("patientScreen.failed", { why: e.message });
    } finally {
      button.disabled = false;
    }
  });
  return h("span", { class: "patient-screen-open" }, button, " ", note);
}
