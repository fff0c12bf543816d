"""``static/js/dates.js``: every date and time in the clinic's time zone, not the
computer's (run in Node with a different ``TZ``, so a formatter that forgot the zone
shows the machine's time and fails)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from .conftest import STATIC

NODE_SCRIPT = """
globalThis.window = globalThis;
globalThis.sessionStorage = { getItem: () => null, setItem() {}, removeItem() {} };
const d = await import(process.argv[1]);
const out = {};
for (const zone of JSON.parse(process.argv[2])) {
  d.setClinicZone(zone);
  out[zone] = {
    dateTime: d.dateTime("2026-03-01T23:30:00Z"),
    date: d.date("2026-03-01T23:30:00Z"),
    dayOf: d.dayOf("2026-03-01T23:30:00Z"),
    summer: d.dateTime("2026-07-01T12:00:00+00:00"),
  };
}
out.day = d.day("2026-03-02");
out.missing = [d.dateTime(null), d.date(""), d.dayOf("not a date"), d.day("2026-3-2")];
console.log(JSON.stringify(out));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="Node.js is not installed")
def test_dates_are_the_clinics_whatever_the_computers_zone() -> None:
    zones = ["UTC", "Europe/Paris", "America/Montreal"]
    env = {**os.environ, "TZ": "Asia/Kolkata"}  # +05:30: the computer is elsewhere
    module = str(STATIC / "js" / "dates.js")
    command = ["node", "--input-type=module", "-e", NODE_SCRIPT, module, json.dumps(zones)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=60, env=env, check=True)
    got = json.loads(done.stdout)
    assert got["UTC"] == {
        "dateTime": "1 Mar 2026, 23:30",
        "date": "1 Mar 2026",
        "dayOf": "2026-03-01",
        "summer": "1 Jul 2026, 12:00",
    }
    assert got["Europe/Paris"] == {  # UTC+1 in winter, +2 in summer
        "dateTime": "2 Mar 2026, 00:30",
        "date": "2 Mar 2026",
        "dayOf": "2026-03-02",
        "summer": "1 Jul 2026, 14:00",
    }
    assert got["America/Montreal"]["dateTime"] == "1 Mar 2026, 18:30"
    assert got["day"] == "2 Mar 2026"  # a calendar day, shifted by no zone
    assert got["missing"] == ["—", "—", "", "—"]
