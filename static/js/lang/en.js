// English: every string the dashboard shows, key → text (see ../i18n.js for the rules:
// {name} is a parameter, {one, other} a plural chosen by params.n). fr.js has the same
// keys in the same sections; tests/ui/test_i18n.py keeps the two in step.
//
// Keys are "area.what"; one section per part of the dashboard, in this order.

export default {
  // -- common: words many pages use -----------------------------------------------------
  "common.save": "Save",
  "common.cancel": "Cancel",
  "common.close": "Close",
  "common.delete": "Delete",
  "common.edit": "Edit",
  "common.back": "Back",
  "common.yes": "yes",
  "common.no": "no",
  "common.none": "none",
  "common.loading": "Loading…",
  "common.details": "details",
  "common.degrees": "degrees",
  "common.print": "Print",
  "common.download": "Download",
  "common.search": "Search",
  "common.notRecorded": "not recorded",

  // -- app: the frame, navigation, sign-out (index.html, app.js) ------------------------
  "app.title": "exorehab",
  "app.skip": "Skip to content",
  "app.nav": "Main",
  "app.nav.patients": "Patients",
  "app.nav.exercises": "Exercises",
  "app.nav.sessions": "New session",
  "app.nav.history": "History",
  "app.nav.users": "Users",
  "app.signOut": "Sign out",
  "app.language": "Language",
  "app.who": "{user} ({role})",
  "app.notFound": "Not found",
  "app.pageNotFound": "Page not found",
  "app.goStart": "Go to the start page",
  "app.expired": "Your sign-in has expired: please sign in again.",
  "role.admin": "admin",
  "role.therapist": "therapist",
  "estop.button": "STOP",
  "estop.help": "Emergency stop: torque off at once (Esc)",
  "estop.latchedBar": "Emergency stop latched: torque is off. Re-arm before starting again.",

  // -- errors: the API's answers in words (api.js, dom.js) ------------------------------
  "error.field.missing": "is required",
  "error.field.number": "must be a number",
  "error.field.whole": "must be a whole number",
  "error.field.finite": "must be a finite number",
  "error.field.bool": "must be yes or no",
  "error.field.choice": "is not one of the choices",
  "error.field.extra": "is not a field of this form",
  "error.field.pattern": "has characters that are not allowed",
  "error.field.invalid": "is not valid",
  "error.checkOne": "Please check the form: {problem}.",
  "error.checkMany": "Please check the form ({n} problems).",
  "error.correct": { one: "Please correct the marked field.", other: "Please correct the {n} marked fields." },
  "error.status.400": "The request was not understood.",
  "error.status.401": "Please sign in again.",
  "error.status.403": "You are not allowed to do that.",
  "error.status.404": "Not found.",
  "error.status.409": "That is not possible right now.",
  "error.status.413": "The file is too large.",
  "error.status.422": "Please check the form.",
  "error.status.429": "Too many attempts: please wait and try again.",
  "error.status.503": "The server is not ready (the control runtime is unavailable).",
  "error.status.other": "The server answered with an error ({status}).",
  "error.unreachable": "The server cannot be reached: check the network and try again.",

  // -- words: the clinical vocabulary (words.js, dom.js) --------------------------------
  "joint.word.0": "Shoulder abduction",
  "joint.word.1": "Shoulder flexion",
  "joint.word.2": "Shoulder rotation",
  "joint.word.3": "Elbow",
  "joint.word.4": "Forearm rotation",
  "joint.word.5": "Wrist deviation",
  "joint.word.6": "Wrist flexion",
  "joint.name.0": "J1 shoulder horizontal abduction/adduction",
  "joint.name.1": "J2 shoulder flexion/extension",
  "joint.name.2": "J3 shoulder internal/external rotation",
  "joint.name.3": "J4 elbow flexion/extension",
  "joint.name.4": "J5 forearm pronation/supination",
  "joint.name.5": "J6 wrist radial/ulnar deviation",
  "joint.name.6": "J7 wrist flexion/extension",
  "joint.title.0": "J1 shoulder horizontal",
  "joint.title.1": "J2 shoulder flexion",
  "joint.title.2": "J3 shoulder rotation",
  "joint.title.3": "J4 elbow flexion",
  "joint.title.4": "J5 forearm pronation",
  "joint.title.5": "J6 wrist deviation",
  "joint.title.6": "J7 wrist flexion",
  "joint.withNumber": "{word} (J{n})",
  "state.idle": "Planned, not started",
  "state.armed": "Armed: ready to start, holding still",
  "state.running": "Running",
  "state.paused": "Paused: holding the arm",
  "state.completed": "Completed",
  "state.stopped": "Stopped",
  "state.faulted": "Stopped by a safety fault",
  "state.aborted": "Aborted (the server restarted during the session)",
  "controller.rbf-ftsmc-pp": "adaptive (paper)",
  "controller.rbf-ftsmc-pp.detail": "RBF-FTSMC with prescribed performance: the seed paper's law (eq 37)",
  "controller.rbf-ftsmc-pp-hardened": "adaptive, hardened",
  "controller.rbf-ftsmc-pp-hardened.detail": "RBF-FTSMC with prescribed performance, hardened against actuator lag and noise",
  "controller.ftsmc-pp": "sliding mode in a band",
  "controller.ftsmc-pp.detail": "FTSMC with prescribed performance, no RBF",
  "controller.ftsmc": "sliding mode",
  "controller.ftsmc.detail": "fixed-time sliding mode (FTSMC)",
  "controller.nftsmc": "sliding mode, comparison 1",
  "controller.nftsmc.detail": "non-singular FTSMC (the paper's controller 1)",
  "controller.fxtsmc": "sliding mode, comparison 2",
  "controller.fxtsmc.detail": "fixed-time SMC (the paper's controller 2)",
  "controller.pd-gravity": "simple (PD with gravity)",
  "controller.pd-gravity.detail": "PD with gravity compensation",
  "controller.computed-torque": "model-based",
  "controller.computed-torque.detail": "computed torque",
  "controller.computed-torque-dob": "model-based, load estimate",
  "controller.computed-torque-dob.detail": "computed torque with a disturbance observer",
  "mode.passive": "passive (the robot moves the arm)",
  "mode.active": "active (the patient moves, the robot follows)",
  "mode.assistive": "assistive (the robot helps as needed)",
  "mode.name.passive": "Passive",
  "mode.name.active": "Active",
  "mode.name.assistive": "Assistive",
  "metric.max_abs_error": "Largest tracking error (°)",
  "metric.max_abs_error.detail": "max |e| = max |q − q_ref| (°)",
  "metric.iae": "Tracking error over time (°·s)",
  "metric.iae.detail": "IAE: integral of |e| (°·s)",
  "metric.time_outside_band": "Time outside the band (s)",
  "metric.time_outside_band.detail": "time with |e| ≥ φ(t) (s)",
  "metric.tau_rms": "Typical effort (N·m)",
  "metric.tau_rms.detail": "τ rms (N·m)",
  "metric.tau_max": "Peak effort (N·m)",
  "metric.tau_max.detail": "τ max (N·m)",
  "metric.chattering": "Smoothness (lower is smoother)",
  "metric.chattering.detail": "chattering: the torque's total variation per second (N·m/s)",
  "words.trackingError": "Tracking error",
  "words.trackingErrorDetail": "e = q − q_ref in degrees, inside the performance band ±φ(t)",
  "words.torques": "Motor effort (N·m)",
  "words.torquesDetail": "joint torques τ (N·m)",
  "words.smoothness": "Smoothness",
  "plan.item": "{name} × {n} at {pace}{rest}",
  "plan.paceSame": "speed 1 (as designed)",
  "plan.paceSlower": "speed {speed} (slower)",
  "plan.paceFaster": "speed {speed} (faster)",
  "plan.rest": ", {s} s rest between",

  // -- live: the session form, the live view, STOP, plots, the 3D view ------------------
  // (pages/session_new.js, pages/session_live.js, estop.js, plots.js, timeline.js,
  //  therapy.js, viewer.js, view3d.js)

  // -- patient screen: the patient's own window -----------------------------------------
  // (pages/patient_screen.js, patient_words.js, patient_link.js, patient.html)

  // -- patients: list, form, assessment, progress, course report ------------------------
  // (pages/patients.js, pages/patient_form.js, pages/assessment.js, pages/progress.js,
  //  pages/report.js)

  // -- history: past sessions and their record -------------------------------------------
  // (pages/history.js, pages/history_session.js, record.js, clinical.js)

  // -- exercises: library, detail, editor, teach and replay -----------------------------
  // (pages/exercises.js, pages/exercise.js, pages/exercise_editor.js, pages/teach.js)

  // -- users and sign-in -----------------------------------------------------------------
  // (pages/users.js, pages/login.js)

  // -- end --------------------------------------------------------------------------------
};
