"""``exorehab emulator``: the subcommand, for ``app/cli.py`` to register.

::

    from plant.link.cli import register
    register(subparsers)        # adds "emulator" with func=run_emulator
"""

from __future__ import annotations

import argparse
from typing import Any

from .emulator import add_arguments, run_from_args

__all__ = ["register", "run_emulator"]


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``emulator`` to an ``argparse`` subparsers object (sets ``func``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "emulator",
        help="run the emulated robot target (simulated ETS-MARSE + patient) on UDP",
        description="The robot side of the hardware link: the simulated ETS-MARSE with "
        "the patient's arm in real time at 1 kHz, its watchdog and fault injection.",
    )
    add_arguments(p)
    p.set_defaults(func=run_emulator)
    return p


def run_emulator(args: argparse.Namespace) -> int:
    return run_from_args(args)
