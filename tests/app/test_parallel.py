"""``app.parallel.pmap``: order, progress, errors, refusals, and the same seeded study's
``results.json`` byte for byte in this process, on 2 local processes and on Dask.

The Dask cluster of these tests is a ``LocalCluster`` of 2 worker processes, every
socket on 127.0.0.1 (checked), the status page on a free port, closed by its
fixture; every wait is bounded.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import pytest

from app.parallel import (
    ExecutorUnavailable,
    TaskFailed,
    add_executor_arguments,
    executor_options,
    pmap,
)

TIMEOUT_S = 120.0  # bound on any one map (a quiet 2-core machine needs a few seconds)


def slow_square(x: int) -> int:
    """On 2 workers item 0 finishes last (the order must still be the items')."""
    time.sleep(1.0 if x == 0 else 0.0)
    return x * x


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError(f"bad item {x}")
    return x


def blas_threads(_: int) -> int:
    from threadpoolctl import threadpool_info

    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def sleep_long(x: int) -> int:
    time.sleep(60.0)
    return x


@pytest.fixture(scope="module")
def dask_address() -> object:
    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        protocol="tcp",
        dashboard_address="127.0.0.1:0",
        worker_dashboard_address=None,
    )
    try:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address
    finally:
        cluster.close(timeout=30)


LOCAL = [{"workers": 1}, {"workers": 2}]


def listening_ips() -> set[str]:
    """The addresses this process and its children listen on (TCP)."""
    import psutil

    me = psutil.Process()
    procs = [me, *me.children(recursive=True)]
    return {c.laddr.ip for p in procs for c in p.net_connections("tcp") if c.status == "LISTEN"}


def test_the_test_cluster_listens_on_127_0_0_1_only(dask_address: str) -> None:
    assert listening_ips() == {"127.0.0.1"}


@pytest.mark.parametrize("kw", LOCAL, ids=["in-process", "2-processes"])
def test_results_keep_the_items_order_and_progress_counts(kw: dict[str, int]) -> None:
    calls: list[tuple[int, int]] = []
    out = pmap(slow_square, range(6), progress=lambda d, t: calls.append((d, t)), **kw)
    assert out == [0, 1, 4, 9, 16, 25]
    assert calls == [(i, 6) for i in range(1, 7)]


def test_on_dask_the_order_is_kept_and_progress_counts(dask_address: str) -> None:
    calls: list[tuple[int, int]] = []
    out = pmap(
        slow_square,
        range(6),
        executor="dask",
        address=dask_address,
        progress=lambda d, t: calls.append((d, t)),
        timeout=TIMEOUT_S,
    )
    assert out == [0, 1, 4, 9, 16, 25]
    assert calls == [(i, 6) for i in range(1, 7)]


def test_dask_without_an_address_starts_and_closes_its_own_local_cluster() -> None:
    assert pmap(slow_square, [2, 3], executor="dask", workers=2, timeout=TIMEOUT_S) == [4, 9]


@pytest.mark.parametrize("kw", LOCAL, ids=["in-process", "2-processes"])
def test_a_failing_task_names_the_task_item_and_cause(kw: dict[str, int]) -> None:
    with pytest.raises(TaskFailed, match=r"task 4 of 6 failed on 3: ValueError: bad item 3") as e:
        pmap(fail_on_three, range(6), timeout=TIMEOUT_S, **kw)
    assert isinstance(e.value.__cause__, ValueError)
    assert e.value.index == 3 and e.value.item == 3


def test_a_failing_task_on_dask_names_the_task_item_and_cause(dask_address: str) -> None:
    with pytest.raises(TaskFailed, match=r"task 4 of 6 failed on 3: ValueError: bad item 3") as e:
        pmap(fail_on_three, range(6), executor="dask", address=dask_address, timeout=TIMEOUT_S)
    assert isinstance(e.value.__cause__, ValueError)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"executor": "ray"}, "executor must be one of local, dask, not 'ray'"),
        ({"workers": 0}, "workers must be an integer >= 1, not 0"),
        ({"workers": -2}, "workers must be an integer >= 1"),
        ({"workers": 1.5}, "workers must be an integer >= 1"),
        ({"workers": True}, "workers must be an integer >= 1"),
        ({"address": "tcp://127.0.0.1:1"}, "--address needs a cluster executor"),
        ({"executor": "dask", "address": " "}, "--address must not be empty"),
        ({"timeout": 0.0}, "timeout must be > 0"),
    ],
)
def test_bad_executor_workers_address_and_timeout_are_refused(
    kw: dict[str, object], message: str
) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        pmap(slow_square, [1], **kw)  # type: ignore[arg-type]


def test_the_timeout_bounds_the_map_and_stops_the_workers() -> None:
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match=r"2 of 2 tasks unfinished after 2\.0 s"):
        pmap(sleep_long, [1, 2], workers=2, timeout=2.0)
    assert time.monotonic() - t0 < 55.0  # the 60 s tasks were not waited for


def test_every_task_runs_with_one_blas_thread_on_every_executor(dask_address: str) -> None:
    assert pmap(blas_threads, [0, 1], workers=1) == [1, 1]
    assert pmap(blas_threads, [0, 1], workers=2, timeout=TIMEOUT_S) == [1, 1]
    assert pmap(blas_threads, [0, 1], executor="dask", address=dask_address) == [1, 1]


def test_dask_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed → ImportError
    with pytest.raises(ExecutorUnavailable, match=r"optional extra 'cluster'"):
        pmap(slow_square, [1], executor="dask")


def test_the_shared_command_line_options() -> None:
    p = argparse.ArgumentParser()
    add_executor_arguments(p)
    args = p.parse_args(["--workers", "3", "--executor", "dask", "--address", "tcp://h:8786"])
    assert executor_options(args) == {"workers": 3, "executor": "dask", "address": "tcp://h:8786"}
    assert executor_options(p.parse_args([])) == {
        "workers": None,
        "executor": "local",
        "address": None,
    }
    with pytest.raises(SystemExit, match="--address needs a cluster executor"):
        executor_options(p.parse_args(["--address", "tcp://h:8786"]))
    with pytest.raises(SystemExit, match="workers must be an integer >= 1, not 0"):
        executor_options(p.parse_args(["--workers", "0"]))
    with pytest.raises(SystemExit):
        p.parse_args(["--executor", "ray"])


def first_difference(a: bytes, b: bytes) -> str:
    for i, (x, y) in enumerate(zip(a.splitlines(), b.splitlines(), strict=False)):
        if x != y:
            return f"line {i + 1}: {x!r} != {y!r}"
    return f"lengths {len(a)} != {len(b)}"


def test_a_seeded_study_gives_the_same_results_json_on_every_executor(
    tmp_path: Path, dask_address: str
) -> None:
    """A tiny population (2 patients; rbf-ftsmc-pp with its pre-trained RBF and
    pd-gravity; 0.3 s of the elbow exercise) in this process, on 2 local processes
    and on the Dask cluster: ``results.json`` byte for byte. Wall time lives in
    ``timing.json``, which is not compared."""
    from app.population import population

    runs = {
        "serial": {"workers": 1},
        "local2": {"workers": 2},
        "dask": {"executor": "dask", "address": dask_address},
    }
    texts = {}
    for name, kw in runs.items():
        population(
            2,
            tmp_path / name,
            seed=7,
            controllers=("rbf-ftsmc-pp", "pd-gravity"),
            exercises=("elbow-flexion",),
            duration=0.3,
            progress=False,
            figures=False,
            **kw,  # type: ignore[arg-type]
        )
        texts[name] = (tmp_path / name / "results.json").read_bytes()
        assert b"wall_s" not in texts[name] and b"realtime_factor" not in texts[name]
    for name in ("local2", "dask"):
        assert texts[name] == texts["serial"], first_difference(texts["serial"], texts[name])
    assert b'"runs_per_min"' in (tmp_path / "dask" / "timing.json").read_bytes()


def test_the_studies_bench_section_maps_a_fixed_batch_of_real_runs() -> None:
    from app.bench import SECTIONS
    from app.bench_studies import batch

    assert "studies" in SECTIONS
    tasks = batch()
    assert tasks == batch() and len(tasks) == 16
    assert {t.controller for t in tasks} == {"ftsmc-pp", "pd-gravity"}
    assert {t.patient.id for t in tasks} == {f"P{i:03d}" for i in range(1, 9)}


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie (read from /proc)."""
    from pathlib import Path

    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def _pool_workers(parent: int) -> list[int]:
    """``parent``'s children but its multiprocessing resource tracker."""
    import subprocess
    from pathlib import Path

    out = subprocess.run(["pgrep", "-P", str(parent)], capture_output=True, text=True).stdout
    pids = []
    for pid in (int(x) for x in out.split()):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except FileNotFoundError:
            continue
        if b"resource_tracker" not in cmd:
            pids.append(pid)
    return pids


def test_a_sigterm_to_a_local_map_takes_its_workers_with_it() -> None:
    """SIGTERM to a process mapping on 2 local workers ends the workers too (they ran
    on, orphaned, before). Bounded waits only; nothing is timed."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    script = (
        "import time\nfrom app.parallel import pmap\nprint('go', flush=True)\n"
        "pmap(time.sleep, [120.0, 120.0], workers=2)\n"
    )
    root = Path(__file__).resolve().parents[2]
    parent = subprocess.Popen([sys.executable, "-c", script], cwd=root, stdout=subprocess.PIPE)
    got: list[int] = []
    try:
        assert parent.stdout is not None and parent.stdout.readline().strip() == b"go"
        deadline = time.monotonic() + 60
        while len(got := _pool_workers(parent.pid)) < 2:
            assert time.monotonic() < deadline, f"the pool never started: {got}"
            time.sleep(0.1)
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 30
        while alive := [p for p in got if _alive(p)]:
            assert time.monotonic() < deadline, f"workers {alive} outlived their parent"
            time.sleep(0.1)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for p in got:  # never leave one behind, whatever failed
            if _alive(p):
                os.kill(p, signal.SIGKILL)
