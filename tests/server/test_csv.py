"""The telemetry CSV (``GET /sessions/{id}/telemetry?format=csv``): a header that names
every column with its unit, and ``units=deg`` giving the joint angles in degrees,
converted exactly, the rest unchanged. One short session on the simulated arm (the fast
clock), read both ways."""

from __future__ import annotations

import csv
import io
import math

import pytest

from .test_sessions import _act, _patient, _session, _wait

N = 7
ANGLE_GROUPS = ("q", "q_ref", "e", "phi")


def _expected_header(angles: str) -> list[str]:
    cols = ["t_s", "state"]
    for g in ("q", "q_ref", "e", "phi"):
        cols += [f"{g}_J{j}_{angles}" for j in range(1, N + 1)]
    cols += [f"tau_J{j}_Nm" for j in range(1, N + 1)]
    cols += [f"s_J{j}_au" for j in range(1, N + 1)]
    return cols


def _get(client, actor, sid, **params) -> tuple[list[str], list[dict[str, str]], str]:
    r = client.get(
        f"/api/v1/sessions/{sid}/telemetry",
        params={"format": "csv", **params},
        headers=actor.headers,
    )
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/csv")
    reader = csv.DictReader(io.StringIO(r.text))
    rows = list(reader)
    return list(reader.fieldnames or []), rows, r.headers["content-disposition"]


@pytest.fixture
def ended_session(client, team):
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice))
    _act(client, alice, sid, "start")
    done = _wait(client, alice, sid, ("completed",), timeout=120)
    assert done["state"] == "completed", done
    proc = client.app.state.runtime.get(sid)
    assert proc.ended.wait(30)  # the telemetry file is complete and closed
    return sid


def test_the_csv_header_carries_units_and_deg_converts_exactly(client, team, ended_session):
    alice, sid = team.alice, ended_session
    head_rad, rad, name_rad = _get(client, alice, sid)
    head_deg, deg, name_deg = _get(client, alice, sid, units="deg")
    assert head_rad == _expected_header("rad")
    assert head_deg == _expected_header("deg")
    assert name_rad.endswith('-telemetry.csv"') and name_deg.endswith('-telemetry-deg.csv"')
    running = [r for r in rad if r["state"] == "running"]
    assert len(rad) == len(deg) and len(running) > 50
    # the elbow moved: the numbers compared below are not all zeros
    assert max(abs(float(r["q_J4_rad"])) for r in running) > math.radians(45)
    for r, d in zip(rad, deg, strict=True):
        assert (d["t_s"], d["state"]) == (r["t_s"], r["state"])
        for j in range(1, N + 1):
            for g in ANGLE_GROUPS:
                x = float(r[f"{g}_J{j}_rad"])
                assert float(d[f"{g}_J{j}_deg"]) == math.degrees(x) or (
                    math.isnan(x) and d[f"{g}_J{j}_deg"] == "nan"
                ), (g, j, r[f"{g}_J{j}_rad"], d[f"{g}_J{j}_deg"])
            # torques and the sliding variable are not angles: the same text either way
            assert d[f"tau_J{j}_Nm"] == r[f"tau_J{j}_Nm"]
            assert d[f"s_J{j}_au"] == r[f"s_J{j}_au"]
    # e is q − q_ref in each file's own units
    for row, unit in ((running[-1], "rad"), (deg[rad.index(running[-1])], "deg")):
        q, ref, e = (float(row[f"{g}_J4_{unit}"]) for g in ("q", "q_ref", "e"))
        assert e == pytest.approx(q - ref, abs=1e-9)


def test_an_unknown_unit_is_422_naming_the_choices(client, team, ended_session):
    r = client.get(
        f"/api/v1/sessions/{ended_session}/telemetry",
        params={"format": "csv", "units": "grad"},
        headers=team.alice.headers,
    )
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "units"]
    assert "'rad' or 'deg'" in r.json()["detail"][0]["msg"]
