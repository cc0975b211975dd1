"""The ``steerguard`` command line.

::

    steerguard run SCENARIO [--no-assist] [--controller KIND|PRESET] [--out DIR]
                            [--traffic ours|sumo] [--bus virtual|socketcan [--channel NAME]]
    steerguard scenarios
    steerguard plot DIR
    steerguard demo [--out DIR]
    steerguard bench sim [--json FILE]
    steerguard bench solver [...]
    steerguard bench sweep [--json FILE]
    steerguard bench scaling [--json FILE]
    steerguard codegen --out DIR [--horizon N] [--qp daqp|qrqp] [--build]
    steerguard sweep SWEEP --out DIR [--workers N] [--scheduler ADDRESS] [--keep-logs]
    steerguard commonroad import FILE.xml --out FILE.toml [driver options]
    steerguard commonroad export RUNDIR --out FILE.xml [--dt 0.1]
    steerguard can-node [--interface virtual|socketcan] [--channel NAME] [...]
    steerguard protocol euroncap-elk-overtaking --out DIR [--controller NAME[,NAME]]
                        [--driver-model NAME[,NAME]] [--only TEXT] [--no-converse]

Bad input (an unknown scenario, a malformed scenario file, a missing folder) exits with
status 2 and a one-line reason on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Sequence
from pathlib import Path

from .docfill import CLI_ENTRY, fill_doc

__all__ = ["main"]

def _register_adapters() -> None:
    """The optional integrations the command line offers, registered explicitly (their
    packages are imported only when a run uses them)."""
    from .adapters import traffic_sim

    traffic_sim.register()


class _UsageError(Exception):
    """Bad input: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors in the CLI's one-line form (exit status 2)."""

    def error(self, message: str):
        # argparse prints the usage and then the message; one line names the command.
        sub = self.prog.removeprefix("steerguard").strip()
        raise _UsageError(f"{sub + ': ' if sub else ''}{message} (see --help)")


def _one_line(e: BaseException) -> str:
    msg = " ".join(str(e).split()) or type(e).__name__
    return msg if len(msg) <= 400 else msg[:397] + "..."


@contextlib.contextmanager
def _quiet_libraries(verbose: bool):
    """Keep the libraries' own output (commonroad-io's and distributed's logging, Python
    warnings, CasADi's dump of a failed solve) off stderr unless ``--verbose``; restored
    when the command ends."""
    import logging
    import warnings

    from .control.fallback import solver_output

    names = ("commonroad", "commonroad_io", "distributed", "casadi", "matplotlib", "PIL",
             "can", "cantools")
    levels = {n: logging.getLogger(n).level for n in names}
    with warnings.catch_warnings():
        solver_output(verbose)
        if not verbose:
            warnings.simplefilter("ignore")
            for n in names:
                logging.getLogger(n).setLevel(logging.CRITICAL)
        try:
            yield
        finally:
            solver_output(False)
            for n, lv in levels.items():
                logging.getLogger(n).setLevel(lv)


def _out_dir(text: str | None) -> Path | None:
    if text is None:
        return None
    if not text.strip():
        raise _UsageError(f"--out {text!r}: expected a folder name")
    return Path(text)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):  # e.g. the CAN counters: {rejected: {crc: 3}, timeouts: {}}
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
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


def _run_on_bus(sc, kind: str, traffic: str, bus: str, channel: str | None,
                dbc: str = "steerguard"):
    """Software in the loop: the controller as a CAN node behind a python-can bus."""
    try:
        from .adapters.can.sil import CanBusError, can_in_the_loop
    except ImportError as e:
        raise _UsageError(f"--bus {bus}: needs the 'can' extra: pip install "
                          f"'steerguard[can]' ({e})") from None
    try:
        return can_in_the_loop(sc, bus, channel, kind=kind, traffic=traffic, dbc=dbc)
    except CanBusError as e:
        raise _UsageError(f"--bus {bus}: {e}") from None
    except ImportError as e:  # opendbc missing for --dbc vw-mqb
        raise _UsageError(f"--dbc {dbc}: {e}") from None


def _run_one(sc, kind: str, out: Path | None, traffic: str = "ours", bus: str | None = None,
             channel: str | None = None, name: str | None = None,
             dbc: str = "steerguard", force: bool = False) -> dict:
    from .analysis.metrics import summarize, write_summary
    from .experiment import run_scenario
    from .record.files import check_target, staged_folder

    if out is not None:  # refused before the run, not after it
        check_target(out, force)

    try:
        if bus is None:
            log = run_scenario(sc, kind, traffic=traffic, name=name)
        else:
            log = _run_on_bus(sc, kind, traffic, bus, channel, dbc)
            if name is not None:  # a preset: the log says which
                log = log.relabel(controller=name)
    except (RuntimeError, ValueError) as e:
        if traffic == "ours":
            raise
        # SUMO missing, or a scenario it cannot express (a TV that ignores the EV).
        raise _UsageError(f"--traffic {traffic}: {e}") from None
    if out is None:
        return summarize(log)
    # Built in a fresh folder beside OUT and renamed into place when complete: OUT is
    # never a mix of two runs, and a killed run leaves only a .OUT.*.tmp folder.
    with staged_folder(out, force) as tmp:
        log.save(tmp)
        summary = write_summary(log, tmp)
    return summary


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
    from .registry import RECOMMENDED

    kind = "none" if args.no_assist else (args.controller or RECOMMENDED)
    name = kind
    from .experiment import with_preset

    sc, kind = with_preset(sc, kind)  # a preset: its scenario keys, then its kind
    out = _out_dir(args.out)
    traffic = getattr(args, "traffic", "ours")
    bus = getattr(args, "bus", None)
    if bus is None and getattr(args, "channel", None) is not None:
        raise _UsageError("--channel needs --bus")
    dbc = getattr(args, "dbc", "steerguard")
    if bus is None and dbc != "steerguard":
        raise _UsageError("--dbc needs --bus")
    summary = _run_one(sc, kind, out, traffic, bus, getattr(args, "channel", None),
                       name if name != kind else None, dbc,
                       force=getattr(args, "force", False))
    label = name if traffic == "ours" else f"{name}, {traffic} traffic"
    if bus is not None:
        label += f", through CAN ({bus}{', ' + dbc if dbc != 'steerguard' else ''})"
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
    try:
        files = _plot(folder, required=True)
    except ValueError as e:  # a malformed log.csv or meta.json names its file
        raise _UsageError(_one_line(e)) from None
    for p in files:
        print(p)
    return 0


def cmd_demo(args) -> int:
    sc = _load("paper")
    root = _out_dir(args.out) / sc.name
    from .registry import RECOMMENDED

    summaries = {}
    # The paper's controller, the recommended one and no assistance, side by side.
    for label, kind in (("assisted", "rti"), ("recommended", RECOMMENDED),
                        ("unassisted", "none")):
        # The demo's own folders: a rerun replaces them whole.
        summaries[label] = _run_one(sc, kind, root / label, force=True)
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
    if args.what == "sweep":
        from .bench.sweep import main as sweep_main

        return sweep_main(args.rest)
    if args.what == "scaling":
        from .bench.scaling import main as scaling_main

        return scaling_main(args.rest)
    try:
        from .bench.solver import main as solver_main
    except ImportError as e:
        raise _UsageError(f"the solver benchmark is not available: {e}") from None
    return solver_main(args.rest)


def cmd_codegen(args) -> int:
    import dataclasses

    from .params import MPCParams

    if args.horizon is not None and args.horizon < 2:
        raise _UsageError(f"--horizon {args.horizon}: expected an integer >= 2")
    mpc = MPCParams() if args.horizon is None else dataclasses.replace(MPCParams(),
                                                                       N=args.horizon)
    if mpc.N <= mpc.moves_per_solve:
        raise _UsageError(f"--horizon {mpc.N}: expected more steps than the "
                          f"{mpc.moves_per_solve} moves per solve")
    from .control.codegen import CodegenError, build_example, build_library, generate

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _UsageError(f"--out {out}: not a folder")
    try:
        files = generate(out, mpc=mpc, qp=args.qp)
        if args.build:
            files += [build_library(out), build_example(out)]
    except CodegenError as e:
        raise _UsageError(str(e)) from None
    print(f"RTI step (N = {mpc.N}, QP solver {args.qp}) and safety monitor as C -> {out}:")
    for f in files:
        print(f"  {f.name}")
    return 0


def cmd_commonroad(args) -> int:
    from .scenario import ScenarioError

    try:
        from .adapters import commonroad as cr
        from .params import DriverParams

        if args.action == "export":
            out = cr.export_run(args.source, args.out, dt=args.dt)
            print(f"{args.source} -> {out}")
            return 0
        drv = dict(maneuver=args.maneuver, behaviour=args.behaviour)
        if args.maneuver == "lane-change":
            drv.update(direction=args.direction or "left", start=args.start,
                       duration=args.change_duration)
        opts = cr.ImportOptions(driver=DriverParams(**drv), duration=args.duration,
                                auto_direction=args.direction is None,
                                reactive=args.reactive, ego_obstacle=args.ego_obstacle,
                                planning_problem=args.planning_problem,
                                controller=args.controller or "rti")
        sc = cr.import_commonroad(args.source, args.out, opts)
    except ImportError as e:
        raise _UsageError(str(e)) from None
    except (ScenarioError, ValueError) as e:  # CommonRoadError is a ValueError
        raise _UsageError(str(e)) from None
    n_rec = len(sc.replay.vehicles) if sc.replay is not None else 0
    side = f" {sc.driver.direction}" if sc.driver.maneuver == "lane-change" else ""
    print(f"{args.source} -> {args.out}: {sc.name}, {n_rec} recorded vehicles, "
          f"{sc.road.lanes_left} lanes left, {sc.road.lanes_right} right, "
          f"{len(sc.road.profile.s) if sc.road.profile else 0} road samples along s; "
          f"driver {sc.driver.maneuver}{side} (from the options)")
    return 0


def _add_commonroad(sub) -> None:
    p = sub.add_parser("commonroad", help="CommonRoad scenarios: import FILE.xml or export "
                                          "RUNDIR (extra commonroad)",
                       description="`import FILE.xml --out FILE.toml`: a CommonRoad scenario "
                                   "(the road along the ego's lanes, its recorded traffic "
                                   "replayed) as a steerguard scenario; the driver manoeuvre is "
                                   "not in CommonRoad and comes from the options below. "
                                   "`export RUNDIR --out FILE.xml`: a run as a CommonRoad "
                                   "scenario with the EV's and the TVs' trajectories. Needs "
                                   "pip install 'steerguard[commonroad]'.")
    p.add_argument("action", choices=("import", "export"))
    p.add_argument("source", metavar="FILE_OR_RUNDIR",
                   help="import: a CommonRoad .xml file; export: a run folder")
    p.add_argument("--out", metavar="FILE", required=True,
                   help="import: the .toml to write; export: the .xml to write")
    g = p.add_argument_group("import: the driver (default: compliant lane change at 2 s "
                             "over 5 s, to a side with a lane)")
    g.add_argument("--maneuver", choices=("lane-change", "keep-lane"), default="lane-change")
    g.add_argument("--direction", choices=("left", "right"), default=None,
                   help="lane-change side (default: left, or right where the ego has no "
                        "same-direction lane on its left)")
    g.add_argument("--start", type=float, default=2.0, help="lane-change start [s]")
    g.add_argument("--change-duration", type=float, default=5.0,
                   help="lane-change duration [s]")
    g.add_argument("--behaviour", choices=("compliant", "stiff"), default="compliant")
    g = p.add_argument_group("import: the rest")
    g.add_argument("--duration", type=float, default=None,
                   help="simulated time [s] (default: the goal's time interval end, else the "
                        "longest obstacle prediction; at least the lane change and 2 s, at "
                        "most what the mapped road allows)")
    g.add_argument("--reactive", action="store_true",
                   help="replay each vehicle until the EV's body enters its lane ahead of "
                        "it, then drive it by the IDM (default: replay as recorded)")
    g.add_argument("--ego-obstacle", type=int, default=None, metavar="ID",
                   help="use this dynamic obstacle as the ego (for files without a planning "
                        "problem)")
    g.add_argument("--planning-problem", type=int, default=None, metavar="ID",
                   help="the planning problem whose initial state is the ego (default: the "
                        "only one)")
    g.add_argument("--controller", default=None, help="controller kind written to the "
                                                      "scenario (default rti)")
    p.add_argument("--dt", type=float, default=0.1,
                   help="export: CommonRoad time step [s], a multiple of the log's (default "
                        "0.1)")
    p.set_defaults(func=cmd_commonroad)


def cmd_sweep(args) -> int:
    from .analysis.report import write_report
    from .experiment.sweep import run_sweep
    from .scenario.sweepfile import SweepError, read_sweep

    if args.workers is not None and args.workers < 1:
        raise _UsageError(f"--workers {args.workers}: expected an integer >= 1")
    out = _out_dir(args.out)
    try:
        sw = read_sweep(args.sweep)
        res = run_sweep(sw, out, workers=args.workers, scheduler=args.scheduler,
                        keep_logs=args.keep_logs, progress=not args.quiet,
                        restart=args.restart)
    except (SweepError, RuntimeError) as e:
        raise _UsageError(str(e)) from None
    print(f"{sw.name}: {sw.n_cases} cases x {len(sw.run_controllers)} controllers -> "
          f"{args.out}: {res.ran} runs now, {res.skipped} already done, {res.errors} raised")
    if res.retry:
        raise _UsageError(f"{res.retry} runs failed on the machine, not recorded (first: "
                          f"{res.retry_error}); run the same command again to retry them")
    report = write_report(args.out)
    print(f"report: {report}")
    return 0


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="run a sweep file and write results.csv and report.md",
                       description="Run every case of SWEEP (a TOML sweep file: base "
                                   "scenario, controllers, [grid] and [random] keys) with "
                                   "each controller and its unassisted twin; append one row "
                                   "per run to OUT/results.csv (a rerun completes only what "
                                   "is missing), then write OUT/report.md, OUT/classes.csv "
                                   "and figures.")
    p.add_argument("sweep", metavar="SWEEP", help="a sweep .toml file")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the CPU count)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on this Dask scheduler instead (needs the dask extra)")
    p.add_argument("--keep-logs", action="store_true", help="save every run's log in "
                                                            "OUT/logs")
    p.add_argument("--restart", action="store_true",
                   help="discard OUT's results when they belong to a different sweep "
                        "or were run by other steerguard code")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)


def cmd_protocol(args) -> int:
    from .protocols import euroncap_elk as elk

    ctrls = elk.parse_names(args.controller, (elk.RECOMMENDED_CONTROLLER,))
    models = elk.parse_names(args.driver_model, ("robot",))
    try:
        elk.check_names(ctrls, models)
    except elk.ProtocolError as e:
        raise _UsageError(str(e)) from None
    points = elk.test_matrix(converse=not args.no_converse)
    if args.only:
        points = [p for p in points if all(o in p.id for o in args.only)]
        if not points:
            raise _UsageError(f"--only {' '.join(args.only)}: no test point matches (ids "
                              "such as unintentional-left-v20-vy0.3, nogvt-...)")
    out = Path(args.out)
    verdicts = elk.run_protocol(out, ctrls, models, points, keep_logs=args.keep_logs,
                                progress=None if args.quiet else print)
    print(f"{args.name}: {sum(v.passed for v in verdicts)} of {len(verdicts)} runs passed "
          f"-> {out / 'report.md'}")
    for ctrl, dm, case, side, ok, n, inv, nc in elk.summary_rows(verdicts):
        print(f"  {ctrl:<11} {dm:<10} {case:<25} {side:<5} {ok:>3} / {n:<3} passed, "
              f"{nc} without contact" + (f" ({inv} invalid)" if inv else ""))
    return 0


def _add_protocol(sub) -> None:
    from .protocols.euroncap_elk import DRIVER_MODELS, PROTOCOL, RECOMMENDED_CONTROLLER

    p = sub.add_parser("protocol", help="a consumer-test protocol's matrix with a verdict "
                                        "per test point",
                       description=f"`{PROTOCOL}`: Euro NCAP's Emergency Lane Keeping "
                                   "test against an overtaking vehicle (docs/protocols.md: "
                                   "sources and assumptions). Writes the scenario files, "
                                   "runs them, and writes results.csv, report.md and a "
                                   "figure per failed point into OUT.")
    p.add_argument("name", choices=(PROTOCOL,))
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--controller", action="append", metavar="NAME",
                   help=f"controller kind or preset, repeatable or comma-separated "
                        f"(default {RECOMMENDED_CONTROLLER}, the recommended one)")
    p.add_argument("--driver-model", action="append", metavar="NAME",
                   help=f"who steers the drift: {', '.join(DRIVER_MODELS)}; repeatable or "
                        "comma-separated (default robot)")
    p.add_argument("--only", action="append", metavar="TEXT",
                   help="run only the points whose id contains TEXT (repeatable: all must "
                        "match)")
    p.add_argument("--no-converse", action="store_true",
                   help="skip the points without a GVT")
    p.add_argument("--keep-logs", action="store_true",
                   help="save every run's log (default: the failed and invalid ones)")
    p.add_argument("--quiet", action="store_true", help="no line per run")
    p.set_defaults(func=cmd_protocol)


def _parser() -> argparse.ArgumentParser:
    from .experiment import traffic_models
    from .registry import RECOMMENDED, controller_names

    _register_adapters()
    ap = _Parser(
        prog="steerguard",
        description="Torque-based steering assistance (Ercan et al., AVEC'16): closed-loop "
                    "simulation of scenarios, figures, benchmarks.")
    ap.add_argument("--verbose", action="store_true",
                    help="show the libraries' logging, and a traceback on an internal error")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("run", help="simulate one scenario and print its summary",
                       description="Simulate SCENARIO (a TOML file or a library name, see "
                                   "`steerguard scenarios`) in closed loop and print its "
                                   "summary; with --out, write log.csv, plans.csv, meta.json "
                                   "and summary.json there.")
    p.add_argument("scenario", metavar="SCENARIO", help="a .toml file or a library name")
    p.add_argument("--no-assist", action="store_true",
                   help="no assistance (the same as --controller none)")
    p.add_argument("--controller", choices=controller_names(), default=None,
                   help=f"controller kind or preset (default: the recommended {RECOMMENDED}; "
                        "rti is the paper's controller)")
    p.add_argument("--out", metavar="DIR", help="output folder for the run's files (a new "
                                                "folder: an existing one is refused)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out folder whole (never file by file)")
    p.add_argument("--traffic", choices=traffic_models(), default="ours",
                   help="who drives the TVs: our IDM (default) or Eclipse SUMO's (extra "
                        "sumo: pip install 'steerguard[sumo]')")
    p.add_argument("--bus", choices=("virtual", "socketcan"), default=None,
                   help="software in the loop: run the controller as a CAN node and pass "
                        "sensor frames and torque commands through this python-can "
                        "interface, node and simulator in this process (extra can)")
    p.add_argument("--channel", metavar="NAME", default=None,
                   help="the bus channel (default: a private name for virtual, can0 for "
                        "socketcan)")
    p.add_argument("--dbc", choices=("steerguard", "vw-mqb"), default="steerguard",
                   help="with --bus: vw-mqb sends the torque command as VW MQB's HCA_01 and "
                        "reads the driver torque from LH_EPS_03 (opendbc's vw_mqb.dbc; extra "
                        "panda), with the torque limits capped at MQB's 3.0 Nm; default: "
                        "steerguard (our DBC for everything)")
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
                       description="Run the paper case with the paper's rti controller, the "
                                   "recommended controller and without assistance into "
                                   "OUT/paper/assisted, OUT/paper/recommended and "
                                   "OUT/paper/unassisted, draw the figures and print the "
                                   "summaries side by side.")
    p.add_argument("--out", metavar="DIR", default="out", help="output root (default out)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="benchmarks: `bench sim` or `bench solver`",
                       description="`bench sim [--json FILE]`: simulated seconds per wall "
                                   "second of the paper case, controller included (median of "
                                   "repeated runs, JSON key realtime_factor). `bench solver "
                                   "[...]`: OCP solve times; see `steerguard bench solver "
                                   "--help`.")
    p.add_argument("what", choices=("sim", "solver", "sweep", "scaling"),
                   help="sweep: throughput of a 1000-case rti sweep and the 2-worker "
                        "speed-up; scaling: solve time against N and the number of TVs, "
                        "real-time factor against vehicles, sweep throughput against "
                        "workers")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options of the benchmark")
    p.set_defaults(func=cmd_bench)
    _add_sweep(sub)
    p = sub.add_parser("codegen", help="write the RTI step and the safety monitor as C",
                       description="Write the torque MPC's real-time iteration step "
                                   "(CasADi-generated; QP solver DAQP, its headers and "
                                   "static library copied from the CasADi wheel, or qrqp, "
                                   "plain C), its fallback and "
                                   "final clip, and the safety monitor's checks as "
                                   "self-contained C with a header, an example main and a "
                                   "Makefile into DIR. The lateral bounds (10) are inputs "
                                   "of each step.")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--horizon", type=int, default=None, metavar="N",
                   help="prediction horizon N [steps] (default the paper's)")
    p.add_argument("--qp", choices=("daqp", "qrqp"), default="daqp",
                   help="QP solver of the generated step (default daqp)")
    p.add_argument("--build", action="store_true",
                   help="also compile libsteerguard.so and sg_example with the system cc")
    p.set_defaults(func=cmd_codegen)
    _add_commonroad(sub)
    _add_protocol(sub)
    from .adapters.can.cli import add_can_node_parser  # standard library only at import

    add_can_node_parser(sub)
    return ap


@fill_doc(cli_entry=CLI_ENTRY)
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``steerguard``; returns the exit status.

    Every error ends in one line on stderr and exit status 2: bad input, a usage error,
    an output folder that cannot be written (read-only, full, a file), a run whose
    simulation diverged, and (unless ``--verbose``) any internal error.

    {cli_entry}
    """
    from .scenario import ScenarioError
    from .sim.loop import SimulationError

    argv = list(sys.argv[1:] if argv is None else argv)
    verbose = "--verbose" in argv[:1]

    def fail(msg: str) -> int:
        print(f"steerguard: error: {msg}", file=sys.stderr)
        return 2

    try:
        with _quiet_libraries(verbose):
            args = _parser().parse_args(argv)
            return int(args.func(args) or 0)
    except _UsageError as e:
        return fail(str(e))
    except (ScenarioError, SimulationError) as e:
        return fail(_one_line(e))
    except BrokenPipeError:
        return 0
    except OSError as e:  # a file or folder: missing, read-only, full, a link, locked
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return fail(f"{where}{e.strerror or _one_line(e)}")
    except (KeyboardInterrupt, SystemExit):
        raise
    except RecursionError:
        return fail("input nested too deeply")
    except MemoryError:
        return fail("out of memory")
    except Exception as e:  # noqa: BLE001 - never a traceback for the user
        if verbose:
            raise
        return fail(f"internal error, {type(e).__name__}: {_one_line(e)} (rerun with "
                    "--verbose for the traceback)")


if __name__ == "__main__":
    raise SystemExit(main())
