"""The ``steerguard`` command line.

::

    steerguard run SCENARIO [--no-assist] [--controller rti|exact|none|angle-mpc] [--out DIR]
                            [--traffic ours|sumo]
    steerguard scenarios
    steerguard plot DIR
    steerguard demo [--out DIR]
    steerguard bench sim [--json FILE]
    steerguard bench solver [...]

Bad input (an unknown scenario, a malformed scenario file, a missing folder) exits with
status 2 and a one-line reason on stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]

_KINDS = ("rti", "exact", "none", "angle-mpc")


class _UsageError(Exception):
    """Bad input: reported in one line, exit status 2."""


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _print_summary(summary: dict) -> None:
    w = max(len(k) for k in summary)
    for k, v in summary.items():
        print(f"  {k:<{w}}  {_fmt(v)}")


def _print_side_by_side(summaries: dict[str, dict]) -> None:
    names = list(summaries)
    keys = list(next(iter(summaries.values())))
    w = max(len(k) for k in keys)
    cw = max(12, *(len(n) for n in names))
    print(f"{'':<{w}}  " + "  ".join(f"{n:>{cw}}" for n in names))
    for k in keys:
        print(f"{k:<{w}}  " + "  ".join(f"{_fmt(summaries[n].get(k)):>{cw}}" for n in names))


def _load(name: str):
    from .scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name)
    except ScenarioError as e:
        raise _UsageError(str(e)) from None


def _run_one(sc, kind: str, out: Path | None, traffic: str = "ours") -> dict:
    from .analysis.metrics import summarize, write_summary
    from .scenario import run_scenario

    try:
        log = run_scenario(sc, kind, traffic=traffic)
    except (RuntimeError, ValueError) as e:
        if traffic == "ours":
            raise
        # SUMO missing, or a scenario it cannot express (a TV that ignores the EV).
        raise _UsageError(f"--traffic {traffic}: {e}") from None
    if out is None:
        return summarize(log)
    log.save(out)
    return write_summary(log, out)


def _plot(folder: Path, required: bool) -> list[Path]:
    try:
        from .analysis.plots import plot_folder
    except ImportError as e:
        if required:
            raise _UsageError(f"plotting is not available: {e}") from None
        print(f"(figures skipped: {e})", file=sys.stderr)
        return []
    return list(plot_folder(folder))


def cmd_run(args) -> int:
    sc = _load(args.scenario)
    kind = "none" if args.no_assist else (args.controller or sc.controller)
    out = Path(args.out) if args.out else None
    traffic = getattr(args, "traffic", "ours")
    summary = _run_one(sc, kind, out, traffic)
    label = kind if traffic == "ours" else f"{kind}, {traffic} traffic"
    print(f"{sc.name} ({label})" + (f" -> {out}" if out else ""))
    _print_summary(summary)
    return 0


def cmd_scenarios(args) -> int:
    from .scenario import library_names, load_scenario

    names = library_names()
    w = max(len(n) for n in names)
    for n in names:
        sc = load_scenario(n)
        print(f"{n:<{w}}  {sc.description}")
    return 0


def cmd_plot(args) -> int:
    folder = Path(args.dir)
    if not folder.is_dir():
        raise _UsageError(f"{folder}: no such folder")
    if not (folder / "log.csv").exists() and not any(
            (p / "log.csv").exists() for p in folder.iterdir() if p.is_dir()):
        raise _UsageError(f"{folder}: no run here (expected log.csv, or run folders such as "
                          "assisted/ and unassisted/ holding one)")
    for p in _plot(folder, required=True):
        print(p)
    return 0


def cmd_demo(args) -> int:
    sc = _load("paper")
    root = Path(args.out) / sc.name
    summaries = {}
    for label, kind in (("assisted", "rti"), ("unassisted", "none")):
        summaries[label] = _run_one(sc, kind, root / label)
    files = _plot(root, required=False)
    print(f"paper case ({sc.description}) -> {root}")
    _print_side_by_side(summaries)
    if files:
        print(f"figures: {', '.join(str(f) for f in files)}")
    return 0


def cmd_bench(args) -> int:
    if args.what == "sim":
        from .bench.sim import main as sim_main

        return sim_main(args.rest)
    try:
        from .bench.solver import main as solver_main
    except ImportError as e:
        raise _UsageError(f"the solver benchmark is not available: {e}") from None
    return solver_main(args.rest)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="steerguard",
        description="Torque-based steering assistance (Ercan et al., AVEC'16): closed-loop "
                    "simulation of scenarios, figures, benchmarks.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("run", help="simulate one scenario and print its summary",
                       description="Simulate SCENARIO (a TOML file or a library name, see "
                                   "`steerguard scenarios`) in closed loop and print its "
                                   "summary; with --out, write log.csv, plans.csv, meta.json "
                                   "and summary.json there.")
    p.add_argument("scenario", metavar="SCENARIO", help="a .toml file or a library name")
    p.add_argument("--no-assist", action="store_true",
                   help="no assistance (the same as --controller none)")
    p.add_argument("--controller", choices=_KINDS, default=None,
                   help="controller kind (default: the scenario's [controller] kind)")
    p.add_argument("--out", metavar="DIR", help="output folder for the run's files")
    p.add_argument("--traffic", choices=("ours", "sumo"), default="ours",
                   help="who drives the TVs: our IDM (default) or Eclipse SUMO's (extra "
                        "sumo: pip install 'steerguard[sumo]')")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("scenarios", help="list the shipped scenarios, one a line",
                       description="List the library's scenarios: name and description.")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("plot", help="draw the figures of a run folder",
                       description="Draw the paper's figures (lateral position, torque, top "
                                   "view, wheel angle) and an animated top view for DIR: a "
                                   "run folder, or a folder holding assisted/ and "
                                   "unassisted/ run folders.")
    p.add_argument("dir", metavar="DIR")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("demo", help="the paper case with and without assistance",
                       description="Run the paper case with the rti controller and without "
                                   "assistance into OUT/paper/assisted and "
                                   "OUT/paper/unassisted, draw the figures and print both "
                                   "summaries side by side.")
    p.add_argument("--out", metavar="DIR", default="out", help="output root (default out)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="benchmarks: `bench sim` or `bench solver`",
                       description="`bench sim [--json FILE]`: simulated seconds per wall "
                                   "second of the paper case, controller included (median of "
                                   "repeated runs, JSON key realtime_factor). `bench solver "
                                   "[...]`: OCP solve times; see `steerguard bench solver "
                                   "--help`.")
    p.add_argument("what", choices=("sim", "solver"))
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options of the benchmark")
    p.set_defaults(func=cmd_bench)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``steerguard``; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except _UsageError as e:
        print(f"steerguard: error: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, NotADirectoryError) as e:
        print(f"steerguard: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
