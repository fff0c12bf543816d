"""The ``exorehab`` command line: one console script, a subcommand per job.

Every long job prints progress on stderr and can write its result as JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

__all__ = ["main"]


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run

    only = [s for part in (args.only or []) for s in part.split(",") if s]
    results = run(only or None, progress=not args.quiet)
    if args.json:
        print(json.dumps(results))
    else:
        for section, figures in results.items():
            print(f"{section}:")
            for key, value in figures.items():
                print(f"  {key:24s} {value}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exorehab",
        description="Robot-assisted upper-limb rehabilitation (RBF-FTSMC on the ETS-MARSE).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("bench", help="performance figures measured on this machine")
    b.add_argument("--only", action="append", help="section(s), comma-separated: plant")
    b.add_argument("--json", action="store_true", help="print the figures as JSON")
    b.add_argument("--quiet", action="store_true", help="no progress on stderr")
    b.set_defaults(func=_cmd_bench)

    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
