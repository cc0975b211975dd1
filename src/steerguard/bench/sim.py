"""Benchmark of the whole closed loop: simulated seconds per wall second for the paper case,
controller and safety monitor included (``steerguard bench sim``), on both loops: the
compiled one (:mod:`steerguard.sim.fast`) and today's reference loop, in the same run.

The controller is built once (as in a car) and reset before each run; the driver's
calibration is cached after the first run. The runs of the two loops alternate, so that
both see the same load of the machine; each figure is the median over ``repeats`` runs,
and their ratio is the speed-up of the compiled loop.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from ..docfill import CLI_ENTRY, fill_doc
from ..registry import PRESETS

__all__ = ["run", "main", "time_runs", "time_both", "format_table"]


def run(scenario: str = "paper", kind: str = "rti", repeats: int = 21,
        json_path: str | None = None) -> dict:
    """Time ``repeats`` closed-loop runs of ``scenario`` with controller ``kind`` on each
    loop, alternating.

    Parameters
    ----------
    scenario : str, optional
        Scenario name in the library, or a scenario file.
    kind : str, optional
        Controller kind (``"rti"``, ``"exact"``, ``"none"``).
    repeats : int, optional
        Timed runs per loop after one untimed warm-up run of each [-].
    json_path : str, optional
        If given, also write the result there as JSON.

    Returns
    -------
    dict
        ``realtime_factor`` (the compiled loop's median simulated s per wall s) [-],
        ``wall_s_median`` [s] and ``wall_s`` (every run) [s] of the compiled loop,
        ``reference_realtime_factor`` [-], ``reference_wall_s_median`` [s] and
        ``reference_wall_s`` [s] of today's loop, ``speedup`` (reference median / compiled
        median) [-]; the same in thread CPU time, which the other jobs of a shared machine
        disturb less (``cpu_s_median``, ``cpu_realtime_factor``, ``reference_cpu_s_median``,
        ``reference_cpu_realtime_factor``, ``cpu_speedup``); ``fast_loop`` (None, or why
        the compiled loop did not run), ``sim_s`` [s], ``scenario``, ``controller``,
        ``repeats``, ``load_avg`` (1-minute load average at the start and the end) [-],
        ``cpus``, ``python``, ``machine``.
    """
    from ..experiment import with_preset
    from ..scenario import load_scenario
    from ..sim.fast import unsupported

    sc = load_scenario(scenario)
    name = kind
    if kind in PRESETS:  # a preset: its scenario keys, then its kind
        sc, kind = with_preset(sc, kind)
    load0 = _load()
    walls, refs, cpu, cpu_ref = time_both(sc, kind, repeats)
    med, ref = statistics.median(walls), statistics.median(refs)
    cmed, cref = statistics.median(cpu), statistics.median(cpu_ref)
    out = {
        "realtime_factor": sc.duration / med,
        "wall_s_median": med,
        "wall_s": walls,
        "reference_realtime_factor": sc.duration / ref,
        "reference_wall_s_median": ref,
        "reference_wall_s": refs,
        "speedup": ref / med,
        "cpu_s_median": cmed,
        "cpu_realtime_factor": sc.duration / cmed,
        "reference_cpu_s_median": cref,
        "reference_cpu_realtime_factor": sc.duration / cref,
        "cpu_speedup": cref / cmed,
        "fast_loop": unsupported(sc),
        "sim_s": sc.duration,
        "scenario": sc.name,
        "controller": name,
        "repeats": len(walls),
        "load_avg": [load0, _load()],
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        **_targets(sc),
    }
    if json_path:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        from ..record.log import write_atomic

        write_atomic(p, json.dumps(out, indent=1) + "\n")
    return out


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def time_runs(sc, kind: str, repeats: int, fast: bool | None = None) -> list[float]:
    """Wall times [s] of ``repeats`` closed-loop runs of the scenario ``sc`` with one
    controller of ``kind``, built once and reset per run, after one untimed run.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    kind : str
        Controller kind.
    repeats : int
        Timed runs [-].
    fast : bool, optional
        The loop (:func:`~steerguard.sim.loop.simulate`'s ``fast``): None, the compiled
        one where it runs the scenario; False, today's.
    """
    from ..experiment import build_controller
    from ..sim.loop import simulate

    ctrl = build_controller(sc, kind)
    simulate(sc, ctrl, fast=fast)  # warm-up: calibration cache, first-call costs
    walls = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        simulate(sc, ctrl, fast=fast)
        walls.append(time.perf_counter() - t0)
    return walls


def time_both(sc, kind: str, repeats: int) -> tuple[list[float], ...]:
    """Wall times [s] of ``repeats`` runs on the compiled loop and on today's, alternating
    (one controller of ``kind`` for both, reset per run, after one untimed run of each).

    Parameters
    ----------
    sc : Scenario
        The scenario.
    kind : str
        Controller kind.
    repeats : int
        Timed runs per loop [-].

    Returns
    -------
    (compiled, reference, compiled_cpu, reference_cpu) : tuple of list of float
        Wall times [s] and thread CPU times [s].
    """
    from ..sim.loop import simulate

    walls: dict[bool, list[float]] = {True: [], False: []}
    cpus: dict[bool, list[float]] = {True: [], False: []}
    with _controller(sc, kind) as ctrl:
        simulate(sc, ctrl)  # warm-up: calibration cache, the compiled library, first calls
        simulate(sc, ctrl, fast=False)
        for i in range(max(1, repeats)):
            for compiled in ((True, False) if i % 2 == 0 else (False, True)):
                c0, t0 = time.thread_time(), time.perf_counter()
                simulate(sc, ctrl, fast=None if compiled else False)
                walls[compiled].append(time.perf_counter() - t0)
                cpus[compiled].append(time.thread_time() - c0)
    return walls[True], walls[False], cpus[True], cpus[False]


C_CONTROLLER = "c-rti"
"""The controller kind of this benchmark that is not in the registry: the generated C RTI
step (``steerguard codegen``, DAQP), compiled with the system C compiler into a temporary
folder for the run, behind the same measurement validator as every MPC."""


@contextlib.contextmanager
def _controller(sc, kind: str):
    """The controller of ``kind`` for ``sc`` (:data:`C_CONTROLLER`: the generated C step,
    built for this run and removed after it)."""
    from ..experiment import build_controller

    if kind != C_CONTROLLER:
        yield build_controller(sc, kind)
        return
    from ..control import codegen
    from ..control.guarded import GuardedController
    from ..control.validation import MeasurementValidator

    if codegen.find_compiler() is None:
        raise SystemExit(f"steerguard bench sim: --controller {C_CONTROLLER} needs a C "
                         "compiler (set CC, or install cc, gcc or clang)")
    with tempfile.TemporaryDirectory(prefix="steerguard-bench-") as folder:
        codegen.generate(folder, vehicle=sc.vehicle, steering=sc.steering, mpc=sc.mpc,
                         qp="daqp")
        lib = codegen.build_library(folder)
        c = codegen.CompiledController(lib, vehicle=sc.vehicle, steering=sc.steering,
                                       mpc=sc.mpc, safety=sc.safety, road=sc.road,
                                       idm=sc.idm)
        yield GuardedController(c, MeasurementValidator(sc.validation), monitor=None)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``steerguard bench sim``."""
    ap.add_argument("--json", metavar="FILE", help="also write the result as JSON to FILE")
    ap.add_argument("--scenario", default="paper", help="scenario name or file (default paper)")
    ap.add_argument("--controller", default="rti",
                    choices=("rti", "exact", "none", C_CONTROLLER, *PRESETS),
                    help=f"controller kind or preset (default rti; {C_CONTROLLER}: the "
                         "generated C step of steerguard codegen, built for the run)")
    ap.add_argument("--repeats", type=int, default=21,
                    help="timed runs per loop (default 21)")


@fill_doc(cli_entry=CLI_ENTRY)
def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry: print the real-time factor; 0 on success.

    {cli_entry}
    """
    ap = argparse.ArgumentParser(prog="steerguard bench sim", description=__doc__)
    add_arguments(ap)
    args = ap.parse_args(argv)
    res = run(args.scenario, args.controller, args.repeats, args.json)
    print(format_table(res))
    print(json.dumps(res))
    return 0


def format_table(res: dict) -> str:
    """The result of :func:`run` as a Markdown table.

    Parameters
    ----------
    res : dict
        What :func:`run` returned.
    """
    n, sim = res["repeats"], res["sim_s"]
    fast = "compiled" if res["fast_loop"] is None else f"reference ({res['fast_loop']})"
    return (f"{res['scenario']} ({res['controller']}), {sim:.1f} s simulated, medians of {n} "
            f"runs each, alternating; load average {res['load_avg'][0]} -> "
            f"{res['load_avg'][1]} on {res['cpus']} CPUs\n\n"
            "| loop | wall ms (median) | x real time | CPU ms (median) | x real time in CPU "
            "time | target |\n|---|---|---|---|---|---|\n"
            f"| {fast} | {res['wall_s_median'] * 1e3:.1f} | {res['realtime_factor']:.0f} | "
            f"{res['cpu_s_median'] * 1e3:.1f} | {res['cpu_realtime_factor']:.0f} | "
            f"{_at_least(res['target_realtime_factor'])} |\n"
            f"| today's (reference) | {res['reference_wall_s_median'] * 1e3:.1f} | "
            f"{res['reference_realtime_factor']:.0f} | {res['reference_cpu_s_median'] * 1e3:.1f}"
            f" | {res['reference_cpu_realtime_factor']:.0f} | |\n"
            f"| speed-up | | {res['speedup']:.2f} | | {res['cpu_speedup']:.2f} | "
            f"{_at_least(res['target_speedup'])} |")


def _targets(sc) -> dict:
    """The targets of the benchmark for ``sc``: the paper case at least 500 x real time and
    3 x the reference loop; a scene of recorded traffic at least 100 x real time; none for
    other scenarios (None)."""
    if sc.name == "paper" and sc.replay is None:
        return {"target_realtime_factor": 500.0, "target_speedup": 3.0}
    if sc.replay is not None and sc.replay.vehicles:
        return {"target_realtime_factor": 100.0, "target_speedup": None}
    return {"target_realtime_factor": None, "target_speedup": None}


def _at_least(target: float | None) -> str:
    return "" if target is None else f">= {target:g}"
