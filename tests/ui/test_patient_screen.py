"""The patient screen's logic (``static/js/patient_words.js``), run in Node: the words a
patient reads for each state and tracking error, the repetition count, the joint the
picture shows and the track's range; and its page, checked as files: nothing on it can
be clicked, no inline script, the token taken out of the address bar.

In a browser: ``tests/e2e/test_patient_screen.py``."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import pytest

from .conftest import STATIC

WORDS = STATIC / "js" / "patient_words.js"
PAGE = STATIC / "js" / "pages" / "patient_screen.js"

NODE_SCRIPT = """
globalThis.window = globalThis;
const w = await import(process.argv[1]);
const page = await import(process.argv[2]);
const out = {};
out.tones = [[0, 0], [4.9, 0], [6, 0], [6, 8], [14, 0], [16, 0], [20, 8], [30, 8], [NaN, 0]]
  .map(([e, b]) => w.trackingTone(e, b));
out.words = Object.fromEntries([
  ["idle", {state: "idle"}], ["none", {state: null}], ["armed", {state: "armed"}],
  ["good", {state: "running", tone: "good"}], ["near", {state: "running", tone: "near"}],
  ["far", {state: "running", tone: "far"}], ["unknown", {state: "running"}],
  ["paused", {state: "paused"}], ["stopped", {state: "stopped"}],
  ["faulted", {state: "faulted"}], ["aborted", {state: "aborted"}],
  ["completed", {state: "completed"}],
  ["lost", {state: "running", link: "connecting"}],
  ["lost after the end", {state: "completed", link: "connecting"}],
  ["refused", {state: "running", link: "closed"}],
  ["unavailable", {state: null, link: "unavailable"}],
].map(([k, v]) => [k, w.feedbackWords(v)]));
const plan = [10, 4];
out.counts = [
  {state: "idle", repetition: null, exerciseIndex: null},
  {state: "armed", repetition: 0, exerciseIndex: 0},
  {state: "running", repetition: 0, exerciseIndex: 0},
  {state: "running", repetition: 2, exerciseIndex: 0},
  {state: "paused", repetition: 9, exerciseIndex: 0},
  {state: "running", repetition: 1, exerciseIndex: 1},
  {state: "running", repetition: 12, exerciseIndex: 7},
  {state: "completed", repetition: 3, exerciseIndex: 1},
].map((v) => w.countWords({...v, plan}));
out.single = w.countWords({state: "running", repetition: 2, exerciseIndex: 0, plan: [10]});
out.noPlan = w.countWords({state: "running", repetition: 2, exerciseIndex: 0, plan: []});
const s = new w.Steady(1500);
out.steady = [["good", 0], ["far", 100], ["far", 1000], ["good", 1200], ["far", 1300],
  ["far", 2900], [null, 3000], ["near", 3100]].map(([t, at]) => s.offer(t, at));
out.joints = [
  w.mainJoint([0, 0, 0, 0, 0, 0, 0]),
  w.mainJoint([1, 2, 0, 2.9, 0, 0, 0]),
  w.mainJoint([0, 40, 0, 90, 0, 0, 0]),
  w.mainJoint([0, 40, 0, 90, 0, 0, 0], 1),
  w.mainJoint([0, 55, 0, 40, 0, 0, 0], 3),
  w.mainJoint([0, 70, 0, 40, 0, 0, 0], 3),
  w.mainJoint([0, 0, 0, 1, 0, 0, 25], 3),
];
const r1 = w.growRange(null, [50, 52]);
const r2 = w.growRange(r1, [55]);
const r3 = w.growRange(r2, [10, 100]);
const r4 = w.growRange(r3, [20, 90]);
out.ranges = [r1, r2, r3, r4 === r3, w.growRange(null, [NaN])];
out.positions = [w.trackPosition([0, 100], 25), w.trackPosition([0, 100], -5),
  w.trackPosition([0, 100], 150), w.trackPosition(null, 3)];
const kept = new Map();
const store = { getItem: (k) => kept.get(k) ?? null, setItem: (k, v) => kept.set(k, v) };
const urls = [];
const hist = { replaceState: (_s, _t, url) => urls.push(url) };
out.creds = [
  page.credentials({ hash: "#session=12&token=abc.def" }, store, hist),
  page.credentials({ hash: "#session=12" }, store, hist),
  page.credentials({ hash: "#session=13" }, store, hist),
  page.credentials({ hash: "" }, { getItem: () => null }, hist),
];
out.urls = urls;
const hist2 = { replaceState: (_s, _t, url) => urls.push(url) };
out.french = page.credentials({ hash: "#session=14&token=x.y&lang=fr" }, store, hist2);
const second = {state: "running", repetition: 2, exerciseIndex: 1, plan: [10, 4]};
out.frenchWords = [w.countWords(second), w.feedbackWords({state: "paused"}), w.taskWords(3)];
const i18n = await import(new URL("./i18n.js", process.argv[1]).href);
i18n.setLanguage("fr");
out.frenchWords.push(w.countWords(second), w.feedbackWords({state: "paused"}));
out.frenchWords.push(w.taskWords(3), w.taskWords(5));
console.log(JSON.stringify(out));
"""


@pytest.fixture(scope="module")
def got() -> dict:
    if shutil.which("node") is None:
        pytest.skip("Node.js is not installed")
    command = ["node", "--input-type=module", "-e", NODE_SCRIPT, WORDS.as_uri(), PAGE.as_uri()]
    done = subprocess.run(command, capture_output=True, text=True, timeout=60, check=True)
    return dict(json.loads(done.stdout))


def test_the_tone_follows_the_tracking_error_and_the_band(got) -> None:
    # within 5° (or the band when wider) good; within 15° (or 3 bands) near; else far
    assert got["tones"] == ["good", "good", "near", "good", "near", "far", "near", "far", None]


def test_the_words_for_each_state_are_plain_and_calm(got) -> None:
    words = got["words"]
    assert words["good"] == "Well done — keep going"
    assert words["unknown"] == words["good"]  # no error known yet: no reproach
    assert words["paused"] == "Rest now"
    assert words["stopped"] == "The therapist has stopped the session"
    assert words["completed"] == "All done — well done!"
    assert words["idle"] == words["none"] == "Your therapist will start the session soon"
    assert words["lost"] == "One moment…"
    assert words["lost after the end"] == words["completed"]  # an ended session keeps its words
    assert words["refused"] == "This screen has closed. Your therapist can open it again."
    assert words["faulted"] == words["aborted"]
    assert len(set(words.values())) == 12  # each situation its own sentence
    engineering = re.compile(
        r"error|fault|token|stream|socket|torque|band|φ|°|rad|controller|latched|estop|"
        r"e-stop|abort|runtime|server|401|404",
        re.I,
    )
    assert not [w for w in words.values() if engineering.search(w)], words


def test_the_repetition_count(got) -> None:
    assert [c["count"] for c in got["counts"]] == [
        "0 of 10",  # not started
        "1 of 10",  # armed: the first is next
        "1 of 10",
        "3 of 10",  # the repetition in progress, 1-based
        "10 of 10",
        "2 of 4",  # the second exercise
        "4 of 4",  # out of range: the last exercise, at most all its repetitions
        "4 of 4",  # completed: all
    ]
    assert [c["exercise"] for c in got["counts"]][4:6] == ["Exercise 1 of 2", "Exercise 2 of 2"]
    assert got["single"] == {"count": "3 of 10", "exercise": ""}  # one exercise: not said
    assert got["noPlan"] == {"count": "", "exercise": ""}


def test_the_words_change_only_once_a_new_tone_holds(got) -> None:
    # far for 900 ms: still good; good again resets; far from 1300 ms holds at 2900 ms
    assert got["steady"] == ["good", "good", "good", "good", "good", "far", "far", "far"]


def test_the_picture_shows_the_joint_that_moves_most(got) -> None:
    assert got["joints"] == [
        3,  # nothing moves: the elbow
        3,  # nothing moves 3° or more
        3,
        3,  # the elbow moves more than 1.5 × the shoulder: it takes over
        3,  # the shoulder moves more, but not 1.5 × the elbow: the elbow stays
        1,  # the shoulder moves 1.5 × the elbow or more: it takes over
        6,  # the elbow barely moves: the wrist takes over
    ]


def test_the_track_only_grows_and_spans_at_least_20_degrees(got) -> None:
    r1, r2, r3, same, none = got["ranges"]
    assert r1[1] - r1[0] == pytest.approx(20) and r1[0] < 50 and r1[1] > 52
    assert r2 == r1  # 55 is inside: unchanged
    assert r3[0] < 10 and r3[1] > 100 and r3[0] <= r1[0]  # grown to hold 10 and 100
    assert same is True  # inside: the very same range (the picture does not jump)
    assert none is None
    assert got["positions"] == [0.25, 0, 1, 0.5]


def test_the_token_comes_in_the_fragment_and_leaves_the_address_bar(got) -> None:
    fresh, reload, other, nothing = got["creds"]
    assert fresh == {"session": 12, "token": "abc.def"}
    assert got["urls"][0] == "#session=12"  # the token taken out of the address bar
    # the language of the dashboard that opened it stays in the address bar (a reload)
    assert got["french"] == {"session": 14, "token": "x.y"}
    assert got["urls"][1:] == ["#session=14&lang=fr"]
    assert reload == fresh  # a reload: the token kept in this window's sessionStorage
    assert other is None  # another session's screen does not take this one's token
    assert nothing is None


def test_the_words_are_the_catalogues_in_the_screens_language(got) -> None:
    en_count, en_rest, en_task, fr_count, fr_rest, fr_task, fr_wrist = got["frenchWords"]
    assert en_count == {"count": "3 of 4", "exercise": "Exercise 2 of 2"}
    assert (en_rest, en_task) == ("Rest now", "Follow the circle with your elbow")
    assert fr_count == {"count": "3 sur 4", "exercise": "Exercice 2 sur 2"}
    assert (fr_rest, fr_task) == ("Reposez-vous", "Suivez le cercle avec votre coude")
    assert fr_wrist == "Suivez le cercle avec votre poignet"


def test_the_page_has_nothing_to_click_and_no_inline_script() -> None:
    html = (STATIC / "patient.html").read_text(encoding="utf-8")
    assert not re.search(r"<(a|button|input|select|textarea|form|details|label)\b", html)
    assert not re.search(r"\s(on\w+|style|tabindex|contenteditable)=", html)
    assert not re.search(r"<script(?![^>]*\bsrc=)[^>]*>", html)
    assert not re.search(r"<style\b", html)
    assert '<script type="module" src="js/patient.js">' in html
    assert '<link rel="stylesheet" href="css/patient.css">' in html
    assert "app.css" not in html and "estop" not in html  # not the dashboard's frame
    page = PAGE.read_text(encoding="utf-8")
    imports = re.findall(r'from "([^"]+)"', page + (STATIC / "js" / "patient.js").read_text())
    # no api.js: the words (patient_words.js) and the language (i18n.js: patient.js sets it)
    assert sorted(set(imports)) == ["../patient_words.js", "./i18n.js", "./pages/patient_screen.js"]
    assert 'createElement("' not in page  # it adds nothing to the markup


def test_the_live_view_opens_it_with_the_view_token_and_noopener() -> None:
    link = (STATIC / "js" / "patient_link.js").read_text(encoding="utf-8")
    assert "/view-token" in link and '"noopener,' in link
    assert "patient.html#session=" in link
    live = (STATIC / "js" / "pages" / "session_live.js").read_text(encoding="utf-8")
    assert "patientScreenButton(id)" in live
