"""The image carries the UI: the Dockerfile copies ``static/`` into the runtime stage
and points ``EXOREHAB_STATIC_DIR`` at it (the non-editable install has no source tree),
and ``.dockerignore`` lets it into the build context."""

from __future__ import annotations

import re

from .conftest import ROOT


def _runtime_stage() -> str:
    text = re.sub(r"\\\n", " ", (ROOT / "Dockerfile").read_text(encoding="utf-8"))
    return text.split("\nFROM ")[-1]


def test_the_runtime_stage_copies_static_where_the_setting_points():
    stage = _runtime_stage()
    copies = re.findall(r"^COPY (?!--from)(\S+) (\S+)\s*$", stage, re.M)
    assert ("static", "/opt/exorehab/static") in copies
    env = re.search(r"EXOREHAB_STATIC_DIR=(\S+)", stage)
    assert env is not None and env.group(1) == "/opt/exorehab/static"
    assert stage.index("COPY static") < stage.index("USER ")


def test_dockerignore_lets_static_in():
    lines = (ROOT / ".dockerignore").read_text(encoding="utf-8").splitlines()
    assert "**" in lines and "!static/" in lines
