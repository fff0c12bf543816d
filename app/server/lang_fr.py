"""The server's French: ``MESSAGES`` (English template → French template, for
``i18n.tr``) and ``WORDS`` (the words messages put in them). French as a clinician in
Québec or Europe reads it: « séance », « exercice », « amplitude articulaire »,
« thérapeute », « réarmer », « arrêt d'urgence », a space before « : ». The joints'
and states' words are static/js/lang/fr.js's (tests/server/test_i18n_messages)."""

from __future__ import annotations

__all__ = ["JOINT_WORDS", "MESSAGES", "PYDANTIC", "WORDS"]

JOINT_WORDS = (  # static/js/lang/fr.js "joint.word.0".."joint.word.6"
    "Abduction de l'épaule",
    "Flexion de l'épaule",
    "Rotation de l'épaule",
    "Coude",
    "Rotation de l'avant-bras",
    "Déviation du poignet",
    "Flexion du poignet",
)

WORDS: dict[str, dict[str, str]] = {
    # the built-in library's names and descriptions (control.trajectories.EXERCISES),
    # by exercise id (exercises.builtin_words)
    "exercise": {
        "elbow-flexion": "Flexion/extension du coude",
        "shoulder-flexion": "Flexion verticale de l'épaule",
        "shoulder-rotation": "Rotation interne/externe de l'épaule",
        "forearm-pronation": "Pronation/supination de l'avant-bras",
        "wrist-flexion": "Flexion/extension du poignet",
        "diagonal-reaching": "Atteinte en diagonale",
        "drinking": "Tâche de boire",
        "cartesian-square": "Carré cartésien",
        "seed-2dof-steps": "Échelons lisses de l'article, 2 DDL",
    },
    "exercise-description": {
        "elbow-flexion": "J4 10° ↔ 100°, bras le long du tronc ; minimum-jerk, cycle de 10 s.",
        "shoulder-flexion": "J2 0° ↔ 90°, coude presque tendu (J4 10°) ; minimum-jerk, 10 s.",
        "shoulder-rotation": "J3 0 → +40° → −40° → 0, coude à 90° ; minimum-jerk, 8 s.",
        "forearm-pronation": "J5 0 → +60° → −60° → 0, coude à 90° ; vitesse de croisière, 8 s.",
        "wrist-flexion": "J7 0 → +40° → −40° → 0, coude à 90° ; vitesse de croisière, 6 s.",
        "diagonal-reaching": "J1 0→60°, J2 0→75°, J4 90→10° ensemble, puis retour ; "
        "minimum-jerk, 12 s.",
        "drinking": "J2 30°, J5 45° maintenus ; J4 20° → 120° → 20° (main à la bouche) ; "
        "minimum-jerk, 10 s.",
        "cartesian-square": "La poignée trace un carré de 0,15 m dans le plan frontal (IK sur "
        "J1, J2, J4), 16 s.",
        "seed-2dof-steps": "Éq. 51-52 de l'article source, pour le bras plan à deux segments, 5 s.",
    },
    "state": {  # a session's state, in a sentence ("la séance 3 est {state}")
        "idle": "prévue",
        "armed": "armée",
        "running": "en cours",
        "paused": "en pause",
        "completed": "terminée",
        "stopped": "arrêtée",
        "faulted": "arrêtée par un défaut",
        "aborted": "interrompue",
        "ending": "en train de finir",  # a lease's holder whose process is ending
    },
    "mode": {  # a session's mode ("la séance 3 est {mode}")
        "passive": "passive",
        "active": "active",
        "assistive": "assistée",
    },
    "part": {  # what an assessment asks the patient to relax ("Relâchez {part}")
        "shoulder": "l'épaule",
        "elbow": "le coude",
        "forearm": "l'avant-bras",
        "wrist": "le poignet",
    },
    "action": {  # what a session's action does ("impossible de {action} …")
        "start": "démarrer",
        "pause": "mettre en pause",
        "resume": "reprendre",
        "stop": "arrêter",
        "estop": "déclencher l'arrêt d'urgence de",
        "rearm": "réarmer",
    },
}

MESSAGES: dict[str, str] = {
    # the server and its limits
    "not authenticated": "non authentifié",
    "Not authenticated": "non authentifié",
    "Not Found": "introuvable",
    "Method Not Allowed": "méthode non permise",
    "the change conflicts with existing data (a duplicate, or a record in use)": (
        "la modification contredit des données existantes (un doublon, ou un "
        "enregistrement utilisé)"
    ),
    "a value cannot be stored (out of range)": (
        "une valeur ne peut pas être enregistrée (hors limites)"
    ),
    "the request body is larger than {n} bytes ({size}), the limit here": (
        "le corps de la requête dépasse {n} octets ({size}), la limite ici"
    ),
    "the server is busy (no place for this request in {wait} s): try again": (
        "le serveur est occupé (aucune place pour cette requête en {wait} s) : réessayez"
    ),
    "live streams": "flux en direct",
    "too many {what} open for this user (at most {n}): close one and try again": (
        "trop de {what} ouverts pour cet utilisateur (au plus {n}) : fermez-en un et réessayez"
    ),
    "too many {what} open on this server (at most {n}): try again later": (
        "trop de {what} ouverts sur ce serveur (au plus {n}) : réessayez plus tard"
    ),
    "the control runtime is not configured on this server": (
        "le système de commande n'est pas configuré sur ce serveur"
    ),
    "the control runtime could not start it: {why}": (
        "le système de commande n'a pas pu la démarrer : {why}"
    ),
    "the 3D view's listener is not running": "le serveur de la vue 3D ne tourne pas",
    # sign-in, tokens, users
    "incorrect username or password": "nom d'utilisateur ou mot de passe incorrect",
    "failed sign-ins": "connexions échouées",
    "wrong current passwords": "mots de passe actuels erronés",
    "too many {attempts} for this account from this address: try again in {wait} s": (
        "trop de {attempts} pour ce compte depuis cette adresse : réessayez dans {wait} s"
    ),
    "too many {attempts} from this address: try again in {wait} s": (
        "trop de {attempts} depuis cette adresse : réessayez dans {wait} s"
    ),
    "token expired: sign in again": "jeton expiré : reconnectez-vous",
    "invalid token": "jeton invalide",
    "user unknown or deactivated": "utilisateur inconnu ou désactivé",
    "signed out (a sign-out, a password or role change): sign in again": (
        "déconnecté (une déconnexion, un changement de mot de passe ou de rôle) : reconnectez-vous"
    ),
    "signed out after {minutes} minutes without activity: sign in again": (
        "déconnecté après {minutes} minutes sans activité : reconnectez-vous"
    ),
    "signed out: sign in again": "déconnecté : reconnectez-vous",
    "this needs the admin role": "il faut le rôle administrateur",
    "password must have at least {n} characters": (
        "le mot de passe doit compter au moins {n} caractères"
    ),
    "password must have at most {n} characters": (
        "le mot de passe doit compter au plus {n} caractères"
    ),
    "password must not be blank": "le mot de passe ne doit pas être vide",
    "it follows a common pattern": "il suit un modèle courant",
    "password is too easy to guess ({why}): choose a longer one, e.g. four or more "
    "unrelated words, avoiding common passwords, names, keyboard rows, repeats and the "
    "username": (
        "le mot de passe est trop facile à deviner ({why}) : choisissez-en un plus long, "
        "p. ex. quatre mots sans rapport ou plus, en évitant les mots de passe courants, "
        "les noms, les suites de touches du clavier, les répétitions et le nom "
        "d'utilisateur"
    ),
    "username {name} is taken (names ignore case)": (
        "le nom d'utilisateur {name} est déjà pris (sans distinction de casse)"
    ),
    "you cannot deactivate or demote yourself; ask another admin": (
        "vous ne pouvez pas vous désactiver ni vous rétrograder vous-même ; demandez à un "
        "autre administrateur"
    ),
    "this is the last active admin": "c'est le dernier administrateur actif",
    "the current password is wrong": "le mot de passe actuel est erroné",
    "user {id} not found": "utilisateur {id} introuvable",
    # the request's fields (schemas)
    "text must not contain NUL characters": "le texte ne doit pas contenir de caractère NUL",
    "text must be valid Unicode (no unpaired surrogates)": (
        "le texte doit être de l'Unicode valide (sans demi-code isolé)"
    ),
    "must be {what} written with the digits 0-9": "doit être {what} écrit avec les chiffres 0-9",
    "an integer": "un nombre entier",
    "a decimal number": "un nombre décimal",
    "{value} is not on Borg's CR10 scale: give 0 to 10 in steps of 0.5 (e.g. 0.5, 3 or 7.5)": (
        "{value} n'est pas sur l'échelle CR10 de Borg : donnez 0 à 10 par pas de 0,5 "
        "(p. ex. 0,5, 3 ou 7,5)"
    ),
    "{fields} cannot be null: leave the field out to keep it": (
        "{fields} ne peut pas être nul : omettez le champ pour le garder"
    ),
    # patients
    "patient {id} not found": "patient {id} introuvable",
    "a therapist can only own patients themself": (
        "un thérapeute ne peut être responsable que de ses propres patients"
    ),
    "no active user with id {id}": "aucun utilisateur actif avec l'identifiant {id}",
    "you already have a patient with code {code}": "vous avez déjà un patient au code {code}",
    "user {id} already has a patient with code {code}": (
        "l'utilisateur {id} a déjà un patient au code {code}"
    ),
    "session {id} is live and did not confirm the narrowed range of motion ({why}); the "
    "edit was not saved: stop the session, then edit again": (
        "la séance {id} est en cours et n'a pas confirmé l'amplitude articulaire réduite "
        "({why}) ; la modification n'a pas été enregistrée : arrêtez la séance, puis "
        "modifiez à nouveau"
    ),
    "patient {id} has {n} session(s), which are kept as records": (
        "le patient {id} a {n} séance(s), conservée(s) au dossier"
    ),
    "{day} is not a day of a course of therapy": "{day} n'est pas un jour d'un traitement",
    "the last day ({last}) is before the first day ({first})": (
        "le dernier jour ({last}) précède le premier ({first})"
    ),
    # the range of motion against the device (validation)
    "the range of motion ({what}) needs {n} values, one per joint J1 to J{n}; got {got}": (
        "l'amplitude articulaire ({what}) demande {n} valeurs, une par articulation de J1 "
        "à J{n} ; reçu {got}"
    ),
    "lowest angles": "angles les plus bas",
    "highest angles": "angles les plus hauts",
    "{joint}: {value} is past the device's limit of {bound}": (
        "{joint} : {value} dépasse la limite de l'appareil ({bound})"
    ),
    "{joint}: the range must start below where it ends ({lower} is not below {upper})": (
        "{joint} : l'amplitude doit commencer sous sa fin ({lower} n'est pas inférieur à {upper})"
    ),
    # an exercise's reference against the limits (validation)
    "(at {t} s)": "(à {t} s)",
    "patient's": "du patient",
    "device's": "de l'appareil",
    "{joint}: the exercise's reference is not a finite number {at}": (
        "{joint} : la consigne de l'exercice n'est pas un nombre fini {at}"
    ),
    "{joint}: the exercise reaches {value}, past the {whose} limit of {bound} {at}": (
        "{joint} : l'exercice atteint {value}, au-delà de la limite {whose} ({bound}) {at}"
    ),
    "{joint}: the exercise moves at up to {value}, over the {whose} speed limit of {bound} {at}": (
        "{joint} : l'exercice va jusqu'à {value}, au-delà de la limite de vitesse {whose} "
        "({bound}) {at}"
    ),
    "{joint}: the exercise accelerates at up to {value}, over the {whose} acceleration "
    "limit of {bound} {at}": (
        "{joint} : l'exercice accélère jusqu'à {value}, au-delà de la limite "
        "d'accélération {whose} ({bound}) {at}"
    ),
    "{joint}: the exercise needs up to {value}, over the {whose} torque limit of {bound} {at}": (
        "{joint} : l'exercice demande jusqu'à {value}, au-delà de la limite de couple "
        "{whose} ({bound}) {at}"
    ),
    "{joint}: the exercise reaches {value}, over the {whose} limit of {bound} {at}": (
        "{joint} : l'exercice atteint {value}, au-delà de la limite {whose} ({bound}) {at}"
    ),
    "{joint}: the exercise would move at up to {peak}°/s (from {t} s); at most "
    "{allowed}°/s is allowed ({share}% of the {limit}°/s safety limit: the arm overshoots "
    "its reference), so play it slower": (
        "{joint} : l'exercice irait jusqu'à {peak} °/s (dès {t} s) ; au plus {allowed} °/s "
        "est permis ({share} % de la limite de sécurité de {limit} °/s : le bras dépasse "
        "sa consigne), jouez-le donc plus lentement"
    ),
    # exercises
    "exercise {id} not found": "exercice {id} introuvable",
    "exercise {id} is for a {dof}-DoF arm, not the {n}-DoF {device}: it is not in the "
    "clinical library": (
        "l'exercice {id} est pour un bras à {dof} degrés de liberté, pas pour le {device} "
        "à {n} : il n'est pas dans la bibliothèque clinique"
    ),
    "speed must be in (0, {max}], got {got}": "la vitesse doit être dans ]0, {max}], reçu {got}",
    "repetitions must be in 1..{max}, got {got}": (
        "les répétitions doivent être de 1 à {max}, reçu {got}"
    ),
    "the file is not UTF-8 text (byte {at})": "le fichier n'est pas du texte UTF-8 (octet {at})",
    "line {n}: the header must be {header} (time [s], then joints J1..J7)": (
        "ligne {n} : l'en-tête doit être {header} (le temps [s], puis les articulations J1..J7)"
    ),
    "line {n}: more than {max} waypoints": "ligne {n} : plus de {max} points de passage",
    "line {n}: expected {count} values (t, q1..q7), got {got}": (
        "ligne {n} : {count} valeurs attendues (t, q1..q7), reçu {got}"
    ),
    "line {n}: {names} not a finite decimal number": (
        "ligne {n} : {names} n'est pas un nombre décimal fini"
    ),
    "line {n}: a value is too large": "ligne {n} : une valeur est trop grande",
    "line {n}": "ligne {n}",
    "the file is empty: expected the header {header}": (
        "le fichier est vide : l'en-tête {header} est attendu"
    ),
    "at least 2 waypoints are needed, got {got}": (
        "il faut au moins 2 points de passage, reçu {got}"
    ),
    "at most {max} waypoints, got {got}": "au plus {max} points de passage, reçu {got}",
    "{where}: expected {n} joint positions (J1..J{n}), got {got}": (
        "{where} : {n} positions articulaires attendues (J1..J{n}), reçu {got}"
    ),
    "{where}: t is not a finite number": "{where} : t n'est pas un nombre fini",
    "{where}: J{j} is not a finite number": "{where} : J{j} n'est pas un nombre fini",
    "{where}: the first waypoint must be at t = 0 s": (
        "{where} : le premier point de passage doit être à t = 0 s"
    ),
    "{where}: t = {t} s does not come after the previous waypoint's t = {before} s (times "
    "must increase strictly)": (
        "{where} : t = {t} s ne vient pas après le t = {before} s du point précédent (les "
        "temps doivent croître strictement)"
    ),
    "{where}: the exercise would last {t} s; at most {max} s": (
        "{where} : l'exercice durerait {t} s ; au plus {max} s"
    ),
    "{where} (t = {t} s): {joint}: {value} is past the device's limit of {bound}": (
        "{where} (t = {t} s) : {joint} : {value} dépasse la limite de l'appareil ({bound})"
    ),
    "the spline through the waypoints breaks a device limit: {why}": (
        "la courbe par les points de passage franchit une limite de l'appareil : {why}"
    ),
    "the file is larger than {n} bytes": "le fichier dépasse {n} octets",
    "exercise {id} is built in (part of the library): it cannot be deleted": (
        "l'exercice {id} est intégré (il fait partie de la bibliothèque) : il ne peut pas "
        "être supprimé"
    ),
    "exercise {id} is used by {n} session(s), which are kept as records": (
        "l'exercice {id} est utilisé par {n} séance(s), conservée(s) au dossier"
    ),
    "exercise {id} cannot be played for patient {patient}: {why}": (
        "l'exercice {id} ne peut pas être joué pour le patient {patient} : {why}"
    ),
    "exercise {id} cannot be fitted to patient {patient}: {why}": (
        "l'exercice {id} ne peut pas être adapté au patient {patient} : {why}"
    ),
    "{name} (fitted to {code})": "{name} (adapté à {code})",
    "{name}, scaled into the range of motion of patient {code}": (
        "{name}, mis à l'échelle de l'amplitude articulaire du patient {code}"
    ),
    # assessments
    "1 ({first}) to {n} ({last})": "1 ({first}) à {n} ({last})",
    "choose at least one joint to assess: {every}": (
        "choisissez au moins une articulation à évaluer : {every}"
    ),
    "{j} is not one of the device's joints: {every}": (
        "{j} n'est pas une articulation de l'appareil : {every}"
    ),
    "{joint} (J{j}) is named twice: name each joint once": (
        "{joint} (J{j}) est nommée deux fois : nommez chaque articulation une fois"
    ),
    "up (+)": "vers le haut (+)",
    "down (−)": "vers le bas (−)",
    "Relax your {part}: the robot moves it slowly {way}{which}": (
        "Relâchez {part} : le robot l'amène lentement {way}{which}"
    ),
    "Relax your {part}: the robot brings it back{which}": (
        "Relâchez {part} : le robot l'amène au point de départ{which}"
    ),
    "Relax your {part}: the robot moves it to the test position{which}": (
        "Relâchez {part} : le robot l'amène à la position de test{which}"
    ),
    "{joint}: push up as hard as you can": "{joint} : poussez vers le haut aussi fort que possible",
    "{joint}: push down as hard as you can": (
        "{joint} : poussez vers le bas aussi fort que possible"
    ),
    "{joint}: rest": "{joint} : repos",
    "{joint}: move as far as you can, {way}": "{joint} : bougez aussi loin que possible, {way}",
    "assessment {id} not found": "évaluation {id} introuvable",
    "a strength assessment proposes no range of motion: its results are kept as they are": (
        "une évaluation de la force ne propose pas d'amplitude articulaire : ses résultats "
        "sont conservés tels quels"
    ),
    "this assessment has no results to accept (it has not completed)": (
        "cette évaluation n'a pas de résultats à accepter (elle n'est pas terminée)"
    ),
    # sessions
    "session {id} not found": "séance {id} introuvable",
    "plant: {why}": "robot : {why}",
    "unknown controller {name}; choose one of {names}": (
        "contrôleur {name} inconnu ; choisissez parmi {names}"
    ),
    "invalid gains for {controller}: {why}": "gains invalides pour {controller} : {why}",
    'a hardware plant needs "host" and "port" (the robot target or its emulator: exorehab '
    "emulator --port P)": (
        'un robot matériel demande "host" et "port" (la cible du robot ou son émulateur : '
        "exorehab emulator --port P)"
    ),
    'a hardware plant runs in real time: use "clock": "realtime"': (
        'un robot matériel fonctionne en temps réel : utilisez "clock": "realtime"'
    ),
    "patient_capability is the simulated patient's: a real patient moves as they can": (
        "patient_capability est celle du patient simulé : un vrai patient bouge comme il le peut"
    ),
    "exercises[{i}]: unknown exercise {id}": "exercises[{i}] : exercice {id} inconnu",
    "the plan does not fit this patient: {why}": (
        "le programme ne convient pas à ce patient : {why}"
    ),
    "session {id} was signed off by {who} at {at} (UTC): its record is final and cannot be "
    "changed": (
        "la séance {id} a été validée par {who} le {at} (UTC) : son dossier est définitif "
        "et ne peut plus être modifié"
    ),
    "pain after the session": "la douleur après la séance",
    "fatigue": "la fatigue",
    "the sign-off": "la validation",
    " and ": " et ",
    " or ": " ou ",
    "{what} can be recorded once the session has ended; session {id} is {state} (pain "
    "before the session and notes can be recorded now)": (
        "{what} : à enregistrer une fois la séance finie ; la séance {id} est {state} (la "
        "douleur avant la séance et les notes peuvent être enregistrées maintenant)"
    ),
    "exercise {id} no longer exists": "l'exercice {id} n'existe plus",
    "this was an assessment's run, which is not restarted: start a new one": (
        "c'était le passage d'une évaluation, qui ne se relance pas : commencez-en une nouvelle"
    ),
    "only the session's own therapist changes its assistance": (
        "seul le thérapeute de la séance en change l'assistance"
    ),
    "session {id} is {mode}: only an assistive session has an assistance level": (
        "la séance {id} est {mode} : seule une séance assistée a un niveau d'assistance"
    ),
    "the assistance changes while the session is live; session {id} is {state}": (
        "l'assistance se change pendant la séance ; la séance {id} est {state}"
    ),
    "session {id} has ended: its assistance no longer changes": (
        "la séance {id} est finie : son assistance ne change plus"
    ),
    "the control runtime could not change the assistance: {why}": (
        "le système de commande n'a pas pu changer l'assistance : {why}"
    ),
    "unknown action {name}; actions: {names}": "action {name} inconnue ; actions : {names}",
    "cannot {action} a session that is {state}; {action} is allowed when {states}": (
        "impossible de {action} une séance {state} ; c'est possible quand elle est {states}"
    ),
    "session {id} was signed off by {who} on {at} UTC: its record is final, so it is not "
    "run again; plan a new session": (
        "la séance {id} a été validée par {who} le {at} UTC : son dossier est définitif, "
        "elle ne se relance donc pas ; planifiez une nouvelle séance"
    ),
    "the robot at {target} is in use by session {holder} ({state}); stop that session first": (
        "le robot à {target} est utilisé par la séance {holder} ({state}) ; arrêtez d'abord "
        "cette séance"
    ),
    "the control runtime could not {action} the session: {why}": (
        "le système de commande n'a pas pu {action} la séance : {why}"
    ),
    "session {id} has no telemetry yet": "la séance {id} n'a pas encore de télémétrie",
    # teaching by demonstration
    "no exercise {id} to demonstrate": "aucun exercice {id} à démontrer",
    "a demonstration is the simulated arm's: on the robot, your hands guide it": (
        "une démonstration est celle du bras simulé : sur le robot, vos mains le guident"
    ),
    "session {id} has no recording yet": "la séance {id} n'a pas encore d'enregistrement",
    "the recording runs from {first} s to {last} s": "l'enregistrement va de {first} s à {last} s",
    "{t} s is before the recording: {where}": "{t} s est avant l'enregistrement : {where}",
    "{t} s is after the recording: {where}": "{t} s est après l'enregistrement : {where}",
    "{t} s is after the recording ends: {where}": (
        "{t} s est après la fin de l'enregistrement : {where}"
    ),
    "the end ({end} s) must come after the start ({start} s)": (
        "la fin ({end} s) doit venir après le début ({start} s)"
    ),
    "from {start} s to {end} s is {length} s: an exercise needs at least {min} s of the "
    "recording": (
        "de {start} s à {end} s, cela fait {length} s : un exercice demande au moins {min} s "
        "de l'enregistrement"
    ),
    "the window holds no recorded movement": "la fenêtre ne contient aucun mouvement enregistré",
    "this recording cannot be an exercise: {why}": (
        "cet enregistrement ne peut pas devenir un exercice : {why}"
    ),
    "Recorded in session {id} ({start}–{end} s), smoothed": (
        "Enregistré pendant la séance {id} ({start}–{end} s), lissé"
    ),
    # why the safety layer stopped a session (app.reasons: app/safety.py, the worker)
    "emergency stop pressed by {who}": "arrêt d'urgence actionné par {who}",
    "emergency stop pressed: torque off, latched until re-armed": (
        "arrêt d'urgence actionné : couple coupé, verrouillé jusqu'au réarmement"
    ),
    "the control loop stalled for {ms} ms": "la boucle de commande s'est arrêtée {ms} ms",
    "the control loop missed {n} periods within one second": (
        "la boucle de commande a manqué {n} périodes en une seconde"
    ),
    "no fresh sensor data for {n} control periods": (
        "aucune nouvelle mesure des capteurs pendant {n} périodes de commande"
    ),
    "{joint}: its sensor reports an invalid value": (
        "{joint} : son capteur donne une valeur invalide"
    ),
    "{joint}: {deg}° is outside its range of motion of {lo}° to {hi}°": (
        "{joint} : {deg}° est hors de son amplitude de {lo}° à {hi}°"
    ),
    "{joint}: moving at {speed}°/s (mean over {ms} ms) exceeds the limit {limit}°/s": (
        "{joint} : une vitesse de {speed}°/s (moyenne sur {ms} ms) dépasse la limite de {limit}°/s"
    ),
    "{joint}: the tracking error stayed outside its band for {ms} ms": (
        "{joint} : l'erreur de suivi est restée hors de sa bande pendant {ms} ms"
    ),
    "the controller produced an invalid torque": "le contrôleur a produit un couple invalide",
    "the dashboard server disconnected from the control runtime: protective stop": (
        "le serveur du tableau de bord s'est déconnecté du contrôle : arrêt de protection"
    ),
    "the dashboard server did not answer for {s} s (busy): protective stop": (
        "le serveur du tableau de bord n'a pas répondu pendant {s} s (occupé) : arrêt de protection"
    ),
    "the dashboard server did not answer for {s} s: protective stop": (
        "le serveur du tableau de bord n'a pas répondu pendant {s} s : arrêt de protection"
    ),
    "the dashboard server ended while the session was moving: protective stop": (
        "le serveur du tableau de bord s'est arrêté pendant le mouvement : arrêt de protection"
    ),
}

PYDANTIC: dict[str, str] = {  # pydantic's error types, from their ctx (errors.py)
    "missing": "est obligatoire",
    "extra_forbidden": "n'est pas un champ de ce formulaire",
    "greater_than": "doit être supérieur à {gt}",
    "greater_than_equal": "doit être supérieur ou égal à {ge}",
    "less_than": "doit être inférieur à {lt}",
    "less_than_equal": "doit être inférieur ou égal à {le}",
    "multiple_of": "doit être un multiple de {multiple_of}",
    "finite_number": "doit être un nombre fini",
    "string_too_short": "doit compter au moins {min_length} caractère(s)",
    "string_too_long": "doit compter au plus {max_length} caractère(s)",
    "too_short": "doit compter au moins {min_length} élément(s), pas {actual_length}",
    "too_long": "doit compter au plus {max_length} élément(s), pas {actual_length}",
    "literal_error": "doit être {expected}",
    "enum": "doit être {expected}",
    "string_pattern_mismatch": "doit correspondre au motif {pattern}",
    "string_type": "doit être un texte",
    "float_parsing": "doit être un nombre",
    "float_type": "doit être un nombre",
    "int_parsing": "doit être un nombre entier",
    "int_type": "doit être un nombre entier",
    "int_from_float": "doit être un nombre entier",
    "bool_parsing": "doit être oui ou non (true ou false)",
    "bool_type": "doit être oui ou non (true ou false)",
    "list_type": "doit être une liste",
    "dict_type": "doit être un objet",
    "model_type": "doit être un objet",
    "model_attributes_type": "doit être un objet",
    "date_parsing": "doit être une date (AAAA-MM-JJ)",
    "date_from_datetime_parsing": "doit être une date (AAAA-MM-JJ)",
    "date_type": "doit être une date (AAAA-MM-JJ)",
    "datetime_parsing": "doit être une date et une heure (ISO 8601)",
    "datetime_from_date_parsing": "doit être une date et une heure (ISO 8601)",
    "datetime_type": "doit être une date et une heure (ISO 8601)",
    "json_invalid": "JSON invalide : {error}",
    "json_type": "doit être du JSON",
}
