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


def _gain_overrides(pairs: Sequence[str] | None) -> dict[str, object]:
    """``NAME=VALUE`` (VALUE a number, or comma-separated numbers per joint)."""
    out: dict[str, object] = {}
    for item in pairs or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"exorehab: --gain expects NAME=VALUE, got {item!r}")
        try:
            parts = [float(v) for v in value.split(",")]
        except ValueError:
            out[name] = value  # a choice such as adaptation=lyapunov
            continue
        out[name] = parts[0] if len(parts) == 1 else tuple(parts)
    return out


def _cmd_simulate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from plant import PatientProfile

    from .studies import simulate

    patient = PatientProfile(height_m=args.height, mass_kg=args.mass, mas_level=args.mas)
    result = simulate(
        args.robot,
        args.controller,
        args.exercise,
        args.duration,
        Path(args.out),
        patient=patient,
        progress=not args.quiet,
        **_gain_overrides(args.gain),
    )
    if args.json:
        print(json.dumps(result))
    else:
        print(f"wrote {args.out}/results.json and PNG figures")
        print(
            f"  mean IAE {sum(result['iae']) / len(result['iae']):.4g} rad·s, "
            f"band violations {result['band_violations']}, finite {result['finite']}"
        )
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .studies import compare

    if args.trials is not None and args.trials < 1:
        raise SystemExit(f"exorehab: --trials must be at least 1, not {args.trials}")
    results = compare(
        args.scenario,
        Path(args.out),
        tune_gains=args.tune,
        progress=not args.quiet,
        trials=args.trials,
        seed=args.seed,
        workers=args.workers,
        controllers=[c for c in args.controllers.split(",") if c] if args.controllers else None,
    )
    if args.json:
        print(json.dumps(results))
    else:
        print(f"wrote {args.out}/results.json, report.md and figures")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exorehab",
        description="Robot-assisted upper-limb rehabilitation (RBF-FTSMC on the ETS-MARSE).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("bench", help="performance figures measured on this machine")
    from .bench import SECTIONS

    b.add_argument(
        "--only", action="append", help=f"section(s), comma-separated: {', '.join(SECTIONS)}"
    )
    b.add_argument("--json", action="store_true", help="print the figures as JSON")
    b.add_argument("--quiet", action="store_true", help="no progress on stderr")
    b.set_defaults(func=_cmd_bench)

    from control.controllers import CONTROLLER_NAMES
    from control.trajectories import EXERCISES
    from plant import ROBOT_NAMES

    from .studies import SCENARIOS

    s = sub.add_parser("simulate", help="one closed-loop run: JSON + PNG plots")
    s.add_argument("--robot", default="ets-marse", choices=ROBOT_NAMES)
    s.add_argument("--controller", default="rbf-ftsmc-pp", choices=CONTROLLER_NAMES)
    s.add_argument("--exercise", default="elbow-flexion", choices=sorted(EXERCISES))
    s.add_argument("--duration", type=float, default=None, help="[s] default: one cycle")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--height", type=float, default=1.75, help="patient height [m]")
    s.add_argument("--mass", type=float, default=75.0, help="patient mass [kg]")
    s.add_argument("--mas", type=int, default=0, help="Modified Ashworth Scale 0-4")
    s.add_argument("--gain", action="append", metavar="NAME=VALUE", help="gain override")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_cmd_simulate)

    c = sub.add_parser("compare", help="re-run a study of the seed paper")
    c.add_argument("--scenario", required=True, choices=sorted(SCENARIOS))
    c.add_argument("--out", required=True, help="output directory")
    c.add_argument(
        "--tune",
        action="store_true",
        help="first tune every controller the same way (seeded Optuna TPE, app/tuning.py)",
    )
    c.add_argument("--trials", type=int, default=None, help="tuning trials per law (default 40)")
    c.add_argument("--seed", type=int, default=0, help="the tuning sampler's seed")
    c.add_argument(
        "--workers", type=int, default=None, help="processes for tuning (default: every CPU)"
    )
    c.add_argument(
        "--controllers",
        help="comma-separated laws instead of the scenario's own (e.g. seed-7dof's Table 3 "
        "laws plus rbf-ftsmc-pp-hardened,computed-torque-dob)",
    )
    c.add_argument("--json", action="store_true")
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_cmd_compare)

    from .server.cli import register as register_server

    register_server(sub)  # serve, admin create
    from .server.backup import register as register_backup

    register_backup(sub)  # backup --out FILE, restore FILE
    from plant.link.cli import register as register_emulator

    register_emulator(sub)  # emulator --port P: the robot side of the hardware link

    st = sub.add_parser("study", help="studies over many runs (robustness, population)")
    study_sub = st.add_subparsers(dest="study", required=True, metavar="STUDY")
    from .robustness import register as register_robustness

    register_robustness(study_sub)  # study robustness --out DIR [--quick] ...
    from .population import register as register_population

    register_population(study_sub)  # study population --patients N --out DIR [--quick] ...

    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
