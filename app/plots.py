"""Figures in the manner of the seed paper (Figs 4–7 and 9–12), from recorded runs.

Every figure is made by the same code that computes the numbers: the inputs are the
:class:`app.runner.Recorder` arrays of each controller's run. PNG, headless (Agg).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt

__all__ = [
    "error_figure",
    "handle_path_figure",
    "surface_figure",
    "torque_figure",
    "tracking_figure",
]

Arrays = Mapping[str, npt.NDArray[np.float64]]
Runs = Mapping[str, Arrays]  # controller name → recorder arrays

_COLOURS = {
    "rbf-ftsmc-pp": "#d62728",
    "rbf-ftsmc-pp-hardened": "#ff9896",
    "ftsmc-pp": "#1f77b4",
    "ftsmc": "#2ca02c",
    "nftsmc": "#9467bd",
    "fxtsmc": "#ff7f0e",
    "pd-gravity": "#7f7f7f",
    "computed-torque": "#8c564b",
    "computed-torque-dob": "#e377c2",
}


def _grid(n: int) -> tuple[plt.Figure, Sequence[plt.Axes]]:
    cols = 1 if n <= 2 else 2
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(6.5 * cols, 2.3 * rows + 0.6), sharex=True, squeeze=False
    )
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _save(fig: plt.Figure, path: Path, title: str) -> Path:
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _window(a: Arrays, t_max: float | None) -> npt.NDArray[np.bool_]:
    t = a["t"]
    return t <= t_max if t_max is not None else np.ones(t.shape, bool)


def tracking_figure(runs: Runs, path: Path, title: str, t_max: float | None = None) -> Path:
    """Joint tracking: θd and θ of every controller, one panel per joint (Fig 4 / 9)."""
    first = next(iter(runs.values()))
    n = first["q"].shape[1]
    fig, axes = _grid(n)
    for j, ax in enumerate(axes):
        m = _window(first, t_max)
        ax.plot(first["t"][m], first["q_ref"][m, j], "k--", lw=1.4, label="reference")
        for name, a in runs.items():
            m = _window(a, t_max)
            ax.plot(a["t"][m], a["q"][m, j], lw=1.0, color=_COLOURS.get(name), label=name)
        ax.set_ylabel(f"θ{j + 1} (rad)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=2)
    return _save(fig, path, title)


def error_figure(
    runs: Runs, path: Path, title: str, bands: bool = True, t_max: float | None = None
) -> Path:
    """Tracking error ``θ − θd`` per joint, with the ±φ(t) band shaded (Fig 5 / 10)."""
    first = next(iter(runs.values()))
    n = first["q"].shape[1]
    fig, axes = _grid(n)
    for j, ax in enumerate(axes):
        if bands:
            m = _window(first, t_max)
            phi = first["phi"][m, j]
            ax.fill_between(first["t"][m], -phi, phi, color="0.85", label="±φ(t)")
        for name, a in runs.items():
            m = _window(a, t_max)
            ax.plot(
                a["t"][m],
                a["q"][m, j] - a["q_ref"][m, j],
                lw=1.0,
                color=_COLOURS.get(name),
                label=name,
            )
        ax.set_ylabel(f"e{j + 1} (rad)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=2)
    return _save(fig, path, title)


def surface_figure(runs: Runs, path: Path, title: str, t_max: float = 1.0) -> Path:
    """Each law's own sliding variable s (eq 10, 49, 50) over the first ``t_max`` s (Fig 6)."""
    first = next(iter(runs.values()))
    n = first["s"].shape[1]
    fig, axes = _grid(n)
    drawn = False
    for j, ax in enumerate(axes):
        for name, a in runs.items():
            if not np.any(a["s"][:, j]):
                continue  # PD / computed torque have no surface
            m = _window(a, t_max)
            ax.plot(a["t"][m], a["s"][m, j], lw=1.0, color=_COLOURS.get(name), label=name)
            drawn = True
        ax.set_ylabel(f"s{j + 1}")
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    if drawn:
        axes[0].legend(fontsize=7, ncol=2)
    else:
        axes[0].text(0.5, 0.5, "no law here has a sliding surface", ha="center",
                     transform=axes[0].transAxes)  # fmt: skip
    return _save(fig, path, title)


def torque_figure(runs: Runs, path: Path, title: str, t_max: float | None = None) -> Path:
    """Applied joint torques (Fig 7 / 11)."""
    first = next(iter(runs.values()))
    n = first["tau"].shape[1]
    fig, axes = _grid(n)
    for j, ax in enumerate(axes):
        for name, a in runs.items():
            m = _window(a, t_max)
            ax.plot(a["t"][m], a["tau"][m, j], lw=0.8, color=_COLOURS.get(name), label=name)
        ax.set_ylabel(f"τ{j + 1} (N·m)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=2)
    return _save(fig, path, title)


def handle_path_figure(
    reference: npt.NDArray[np.float64],
    paths: Mapping[str, npt.NDArray[np.float64]],
    path: Path,
    title: str,
) -> Path:
    """The handle's 3D path against the reference (Fig 12); arrays are (N, 3) in m."""
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*reference.T, "k--", lw=1.5, label="reference")
    for name, p in paths.items():
        ax.plot(*p.T, lw=1.0, color=_COLOURS.get(name), label=name)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    return _save(fig, path, title)
