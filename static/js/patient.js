// The patient screen's entry (patient.html): no dashboard frame, no login, no STOP —
// the screen only shows (js/pages/patient_screen.js says what and why).

import { credentials, render } from "./pages/patient_screen.js";

render(document.getElementById("patient-screen"), credentials());
