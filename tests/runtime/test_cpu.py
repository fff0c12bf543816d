"""Where the control loops run (``EXOREHAB_RT_CPU``, app.runtime.cpu)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from app.runtime.cpu import allowed_cpus, resolve_rt_cpu

AFFINITY = hasattr(os, "sched_setaffinity")


@pytest.mark.skipif(not AFFINITY, reason="no sched_setaffinity on this OS")
def test_auto_takes_the_last_allowed_cpu_and_leaves_a_single_one_alone() -> None:
    assert resolve_rt_cpu("auto", {0, 1, 2, 3}) == 3
    assert resolve_rt_cpu("AUTO", {2, 5}) == 5
    assert resolve_rt_cpu("auto", {0}) is None  # nothing left for the server otherwise
    assert resolve_rt_cpu("off", {0, 1}) is None
    assert resolve_rt_cpu(" 1 ", {0, 1}) == 1


@pytest.mark.skipif(not AFFINITY, reason="no sched_setaffinity on this OS")
def test_a_cpu_outside_the_allowed_ones_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"not a CPU this server may use \(\[0, 1\]\)"):
        resolve_rt_cpu("7", {0, 1})
    with pytest.raises(ValueError, match="auto, off or a CPU number"):
        resolve_rt_cpu("fast", {0, 1})


def test_the_setting_is_checked_when_the_server_starts() -> None:
    from pydantic import ValidationError

    from app.server import Settings

    with pytest.raises(ValidationError, match="EXOREHAB_RT_CPU"):
        Settings(rt_cpu="everything")


@pytest.mark.skipif(not AFFINITY or len(allowed_cpus()) < 2, reason="needs two CPUs")
def test_pin_restricts_the_process_that_calls_it() -> None:
    cpu = max(allowed_cpus())
    code = (
        "import os; from app.runtime.cpu import pin; "
        f"assert pin({{{cpu}}}); print(sorted(os.sched_getaffinity(0)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert out.stdout.strip() == f"[{cpu}]"
    assert len(allowed_cpus()) >= 2  # the parent (this test) was not touched
