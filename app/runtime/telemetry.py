"""Telemetry: a shared-memory ring of full-rate frames, and the decimated file.

A **frame** is one control period as a flat float64 record (``frame_columns(n)``):
``t, state, q[n], q_ref[n], phi[n], tau[n], s[n]``. The control process writes frame
``k`` to slot ``k mod capacity`` and only then publishes ``k + 1`` as the write count
(header slot 0), so a reader never sees a frame before it is complete. The reader
(the supervisor thread) copies the frames since its last read; if it fell more than
``capacity`` behind, the oldest are lost and counted.

The **file** keeps every ``decimate``-th frame (100 Hz by default) as raw
little-endian float64 rows, with a JSON sidecar naming the columns; the supervisor
hands it to the OS twice a second (a crash of the server loses at most ~0.5 s) and
fsyncs it every 5 s (a power loss loses at most ~5 s).
"""

from __future__ import annotations

import json
import os
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np
import numpy.typing as npt

__all__ = ["FrameRing", "TelemetryFile", "frame_columns", "read_telemetry"]

Arr = npt.NDArray[np.float64]
GROUPS = ("q", "q_ref", "phi", "tau", "s")


def frame_columns(n: int) -> list[str]:
    cols = ["t", "state"]
    for g in GROUPS:
        cols += [f"{g}{i + 1}" for i in range(n)]
    return cols


def frame_width(n: int) -> int:
    return 2 + len(GROUPS) * n


class FrameRing:
    """A single-writer, single-reader ring of frames in shared memory."""

    HEADER = 8  # float64 slots before the frames; slot 0 = frames written so far

    def __init__(self, n: int, capacity: int = 16384, name: str | None = None) -> None:
        self.n, self.capacity, self.width = n, capacity, frame_width(n)
        size = (self.HEADER + capacity * self.width) * 8
        self.owner = name is None
        self.shm = shared_memory.SharedMemory(name=name, create=self.owner, size=size)
        buf = np.ndarray((self.HEADER + capacity * self.width,), np.float64, self.shm.buf)
        self._header = buf[: self.HEADER]
        self.frames = buf[self.HEADER :].reshape(capacity, self.width)
        if self.owner:
            self._header[:] = 0.0
        self._read = 0
        self.lost = 0

    @property
    def name(self) -> str:
        return self.shm.name

    @property
    def written(self) -> int:
        return int(self._header[0])

    # -- writer (control process) ----------------------------------------------------
    def write(self, t: float, state: int, q: Arr, q_ref: Arr, phi: Arr, tau: Arr, s: Arr) -> None:
        k = int(self._header[0])
        row = self.frames[k % self.capacity]
        n = self.n
        row[0] = t
        row[1] = state
        row[2 : 2 + n] = q
        row[2 + n : 2 + 2 * n] = q_ref
        row[2 + 2 * n : 2 + 3 * n] = phi
        row[2 + 3 * n : 2 + 4 * n] = tau
        row[2 + 4 * n : 2 + 5 * n] = s
        self._header[0] = k + 1  # publish after the frame is complete

    # -- reader (supervisor) -------------------------------------------------------------
    def read_new(self) -> Arr:
        """Frames written since the last call, oldest first: (m, width)."""
        w = self.written
        start = max(self._read, w - self.capacity + 1)
        self.lost += start - self._read
        if w <= start:
            self._read = w
            return np.empty((0, self.width))
        idx = np.arange(start, w) % self.capacity
        out = self.frames[idx].copy()
        self._read = w
        return out

    def close(self) -> None:
        self.shm.close()
        if self.owner:
            self.shm.unlink()


class TelemetryFile:
    """Append-only decimated telemetry: ``<path>.bin`` rows + ``<path>.json`` meta."""

    def __init__(self, path: Path, n: int, dt: float, decimate: int = 10) -> None:
        self.path = path
        self.n, self.decimate = n, decimate
        self.width = frame_width(n)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "columns": frame_columns(n),
            "dtype": "<f8",
            "dt": dt * decimate,
            "decimate": decimate,
            "state_codes": None,
        }
        meta_path = path.with_suffix(".json")
        if not meta_path.exists():
            meta_path.write_text(json.dumps(meta))
        self._f = open(path.with_suffix(".bin"), "ab")  # noqa: SIM115 - kept open
        self._count = 0  # frames seen (for decimation across chunks)
        self.rows = 0

    def append(self, frames: Arr) -> None:
        if frames.size == 0:
            return
        k0 = self._count
        idx = np.arange(frames.shape[0])
        keep = frames[(k0 + idx) % self.decimate == 0]
        self._count += frames.shape[0]
        if keep.size:
            self._f.write(np.ascontiguousarray(keep, dtype="<f8").tobytes())
            self.rows += keep.shape[0]

    def flush(self, sync: bool = True) -> None:
        """Hand the rows to the OS (survives a crash of this process); ``sync`` also
        forces them to disk (survives a power loss). fsync is what stalls a real-time
        loop on this VM (measured: a bare SCHED_FIFO loop's worst case went from 6 ms
        to 24 ms with a 2 Hz fsync beside it), so the supervisor syncs less often."""
        self._f.flush()
        if sync:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


def read_telemetry(path: Path) -> tuple[list[str], Arr]:
    """``(columns, rows)`` of a telemetry file (whatever was flushed)."""
    meta = json.loads(path.with_suffix(".json").read_text())
    cols = meta["columns"]
    raw = np.fromfile(path.with_suffix(".bin"), dtype="<f8")
    usable = raw.size - raw.size % len(cols)  # a torn last row (crash) is dropped
    return cols, raw[:usable].reshape(-1, len(cols))
