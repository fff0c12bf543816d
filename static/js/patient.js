// The patient screen's entry (patient.html): no dashboard frame, no login, no STOP —
// the screen only shows (js/pages/patient_screen.js says what and why).

import { remembered, setLanguage, translateDocument } from "./i18n.js";
import { credentials, render } from "./pages/patient_screen.js";

// The language of the dashboard that opened it (patient_link.js: #…&lang=fr).
setLanguage(new URLSearchParams(location.hash.replace(/^#/, "")).get("lang") || remembered());
translateDocument();

render(document.getElementById("patient-screen"), credentials());
