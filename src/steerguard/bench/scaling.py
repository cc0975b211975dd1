"""Scaling benchmark (``steerguard bench scaling``): how the cost grows with the work.

Three tables, each measured in one run:

1. **Controller step against the horizon N and the number of TVs**: the paper case's
   states (the closed loop of :func:`~steerguard.bench.paper_case.paper_case_observations`
   at each N), with 0, 4 or 24 TVs added to the paper's one, far from the EV (ahead in its
   lane at 80 m and more, behind in the target lane at 150 m and more) so that the
   constraints stay those of the paper case. Timed: the solve alone (``StepInfo.solve_ms``)
   and the whole step (lateral bounds (10) for every TV, the solve, the guard).
2. **Closed-loop real-time factor against the number of vehicles**: the paper scenario
   with 1, 5 or 25 TVs (added as in 1, driven by the IDM), with the rti controller and
   without assistance; simulated seconds per wall second, median of repeated runs.
3. **Sweep throughput against the executor**: the sweep benchmark's paper-neighbourhood
   cases (:func:`~steerguard.bench.sweep.bench_sweep`; each case also runs its unassisted
   twin) on the process pool with 1 and 2 workers and on a Dask ``LocalCluster`` of 2
   worker processes, at growing numbers of cases: wall time and cost per case.

Never run by the tests.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import platform
import statistics
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..docfill import CLI_ENTRY, fill_doc

__all__ = ["run", "main", "step_scaling", "loop_scaling", "sweep_scaling"]


def _extra_tvs(k: int) -> list[tuple[int, float, float]]:
    """``k`` extra TVs as (lane, gap to the EV at t = 0 [m], speed [m/s]): alternately
    ahead in the EV's lane and behind in the target lane, 25 m apart."""
    out = []
    for j in range(k):
        if j % 2 == 0:
            out.append((0, 80.0 + 25.0 * (j // 2), 12.0))
        else:
            out.append((1, -150.0 - 25.0 * (j // 2), 20.0))
    return out


def _with_tvs(obs, n_tvs: int):
    """``obs`` with ``n_tvs - 1`` TVs added (at constant speed from t = 0)."""
    from ..state import TargetObservation, X

    s_ev = float(obs.state[X.S])
    ev0 = s_ev - 10.6 * obs.t  # where the EV was at t = 0 (the paper case's speed)
    extra = tuple(
        TargetObservation(id=100 + j, s=ev0 + gap + v * obs.t, v=v, lane=lane)
        for j, (lane, gap, v) in enumerate(_extra_tvs(n_tvs - 1)))
    return dataclasses.replace(obs, targets=tuple(obs.targets) + extra)


def step_scaling(horizons: Sequence[int] = (10, 20, 50, 100),
                 tvs: Sequence[int] = (1, 5, 25),
                 solvers: Sequence[str] = ("rti", "rti-daqp", "rti-hpipm"),
                 passes: int = 2) -> list[dict]:
    """Table 1 (module docstring): one row per (solver, N, TVs).

    Parameters
    ----------
    horizons : prediction horizons N [steps].
    tvs : numbers of TVs [-].
    solvers : :class:`~steerguard.control.mpc.TorqueMPC` solvers.
    passes : timed passes over the paper case's states (after one untimed) [-].

    Returns
    -------
    list of dict with ``solver``, ``N``, ``tvs``, ``solves``, ``solve_median_ms``,
    ``solve_p99_ms``, ``step_median_ms``, ``step_p99_ms`` (wall time [ms]),
    ``step_cpu_median_ms``, ``step_cpu_p99_ms`` (the thread's CPU time of a step [ms]).
    """
    from ..control.mpc import TorqueMPC
    from ..params import MPCParams
    from .paper_case import paper_case_observations

    rows = []
    for N in horizons:
        mpc = dataclasses.replace(MPCParams(), N=N)
        base, _ = paper_case_observations(TorqueMPC(mpc=mpc, solver="rti"))
        for solver in solvers:
            ctrl = TorqueMPC(mpc=mpc, solver=solver)
            for k in tvs:
                observations = [_with_tvs(o, k) for o in base]
                solve, step, cpu = [], [], []
                for rep in range(passes + 1):
                    ctrl.reset()
                    gc.collect()
                    gc.disable()
                    try:
                        for o in observations:
                            c0, t0 = time.thread_time(), time.perf_counter()
                            cmd = ctrl.step(o)
                            ms = 1e3 * (time.perf_counter() - t0)
                            cpu_ms = 1e3 * (time.thread_time() - c0)
                            if rep > 0:
                                solve.append(cmd.info.solve_ms)
                                step.append(ms)
                                cpu.append(cpu_ms)
                    finally:
                        gc.enable()
                rows.append({"solver": solver, "N": N, "tvs": k, "solves": len(solve),
                             "solve_median_ms": float(np.median(solve)),
                             "solve_p99_ms": float(np.percentile(solve, 99)),
                             "step_median_ms": float(np.median(step)),
                             "step_p99_ms": float(np.percentile(step, 99)),
                             "step_cpu_median_ms": float(np.median(cpu)),
                             "step_cpu_p99_ms": float(np.percentile(cpu, 99))})
    return rows


def _scenario_with(n_tvs: int):
    from ..scenario import load_scenario, scenario_from_dict, scenario_to_dict

    d = scenario_to_dict(load_scenario("paper"))
    tv = d["targets"][0]
    for lane, gap, v in _extra_tvs(n_tvs - 1):
        d["targets"].append({**tv, "lane": lane, "gap": gap, "speed": v, "desired_speed": v})
    return scenario_from_dict(d, f"<paper with {n_tvs} TVs>")


def loop_scaling(vehicles: Sequence[int] = (1, 5, 25), repeats: int = 3,
                 kinds: Sequence[str] = ("rti", "none")) -> list[dict]:
    """Table 2 (module docstring): one row per (controller kind, TVs).

    Parameters
    ----------
    vehicles : numbers of TVs [-].
    repeats : timed runs per row (after one warm-up run) [-].
    kinds : controller kinds ("none": no assistance).

    Returns
    -------
    list of dict with ``controller``, ``tvs``, ``sim_s`` [s], ``wall_s_median`` [s],
    ``realtime_factor`` (simulated s per wall s).
    """
    from .sim import time_runs

    rows = []
    for k in vehicles:
        sc = _scenario_with(k)
        for kind in kinds:
            med = statistics.median(time_runs(sc, kind, repeats))
            rows.append({"controller": kind, "tvs": k, "sim_s": sc.duration,
                         "wall_s_median": med, "realtime_factor": sc.duration / med})
    return rows


def sweep_scaling(sizes: Sequence[int] = (4, 16), with_dask: bool = True) -> list[dict]:
    """Table 3 (module docstring): one row per (executor, cases).

    Parameters
    ----------
    sizes : numbers of cases (each run with rti and unassisted) [-].
    with_dask : include the Dask LocalCluster of 2 workers (extra ``dask``; skipped with a
        note when it is not installed).

    Returns
    -------
    list of dict with ``executor``, ``cases``, ``runs``, ``wall_s`` [s], ``s_per_case`` [s].
    """
    from .sweep import _time as timed
    from .sweep import bench_sweep

    timed(bench_sweep(2, seed=3), workers=1)  # warm-up: imports, caches
    backends: list[tuple[str, dict]] = [("pool, 1 worker", {"workers": 1}),
                                        ("pool, 2 workers", {"workers": 2})]
    cluster = client = None
    if with_dask:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            print("(Dask skipped: pip install 'steerguard[dask]')")
        else:
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
            backends.append(("Dask LocalCluster, 2 workers",
                             {"scheduler": cluster.scheduler_address}))
    rows = []
    try:
        for n in sizes:
            sweep = bench_sweep(n, seed=11)
            for name, kw in backends:
                wall = timed(sweep, **kw)
                rows.append({"executor": name, "cases": n, "runs": 2 * n, "wall_s": wall,
                             "s_per_case": wall / n})
    finally:
        if client is not None:
            client.close()
            cluster.close()
    return rows


def run(json_path: str | None = None, horizons: Sequence[int] = (10, 20, 50, 100),
        tvs: Sequence[int] = (1, 5, 25), sizes: Sequence[int] = (4, 16),
        with_dask: bool = True, solvers: Sequence[str] = ("rti", "rti-daqp", "rti-hpipm"),
        steps_only: bool = False) -> dict:
    """All three tables (module docstring), or the first alone.

    Parameters
    ----------
    json_path : str, optional
        Where to write the result as JSON.
    horizons : sequence of int
        Horizons N of the step table [steps].
    tvs : sequence of int
        Numbers of TVs of the step and loop tables [-].
    sizes : sequence of int
        Sweep sizes of the sweep table [cases].
    with_dask : bool
        Whether the sweep table includes a 2-worker Dask LocalCluster.
    solvers : sequence of str
        Solvers of the step table (:data:`steerguard.control.mpc.SOLVERS`).
    steps_only : bool
        Only the step table (the loop and sweep tables empty).

    Returns
    -------
    dict with ``steps``, ``loop``, ``sweep`` (the rows of each table), ``cpus``,
    ``python``, ``wall_s`` (of the whole benchmark [s]).
    """
    t0 = time.perf_counter()
    out = {"steps": step_scaling(horizons, tvs, solvers),
           "loop": [] if steps_only else loop_scaling(tvs),
           "sweep": [] if steps_only else sweep_scaling(sizes, with_dask),
           "cpus": os.cpu_count(), "python": platform.python_version()}
    out["wall_s"] = time.perf_counter() - t0
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(out, indent=1) + "\n")
    return out


def _print(res: dict) -> None:
    print("Controller step on the paper case's states [ms] (median / p99)\n")
    print("| solver | N | TVs | solve median | solve p99 | step median | step p99 | "
          "step CPU median | step CPU p99 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in res["steps"]:
        print(f"| {r['solver']} | {r['N']} | {r['tvs']} | {r['solve_median_ms']:.3f} | "
              f"{r['solve_p99_ms']:.3f} | {r['step_median_ms']:.3f} | "
              f"{r['step_p99_ms']:.3f} | {r['step_cpu_median_ms']:.3f} | "
              f"{r['step_cpu_p99_ms']:.3f} |")
    print("\nClosed loop, paper scenario (simulated s per wall s)\n")
    print("| controller | TVs | wall s (median) | real-time factor |")
    print("|---|---|---|---|")
    for r in res["loop"]:
        print(f"| {r['controller']} | {r['tvs']} | {r['wall_s_median']:.3f} | "
              f"{r['realtime_factor']:.1f} |")
    print("\nSweep (each case: rti and its unassisted twin)\n")
    print("| executor | cases | wall s | s per case |")
    print("|---|---|---|---|")
    for r in res["sweep"]:
        print(f"| {r['executor']} | {r['cases']} | {r['wall_s']:.2f} | "
              f"{r['s_per_case']:.3f} |")
    print(f"\n(whole benchmark: {res['wall_s']:.0f} s, {res['cpus']} CPUs)")


def _ints(text: str, what: str, ap: argparse.ArgumentParser, least: int) -> tuple[int, ...]:
    try:
        vals = tuple(int(v) for v in text.split(",") if v)
    except ValueError:
        vals = ()
    if not vals or min(vals) < least:
        ap.error(f"{what} {text}: expected comma-separated integers >= {least}")
    return vals


@fill_doc(cli_entry=CLI_ENTRY)
def main(argv: Sequence[str] | None = None) -> int:
    """``steerguard bench scaling [--horizons 10,20,50,100] [--tvs 1,5,25] [--cases 4,16]
    [--no-dask] [--solvers rti,rti-daqp,rti-hpipm] [--steps-only] [--json FILE]``; bad
    input: one line on stderr, exit status 2.

    {cli_entry}
    """
    ap = argparse.ArgumentParser(prog="steerguard bench scaling", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--horizons", default="10,20,50,100", help="horizons N [steps]")
    ap.add_argument("--tvs", default="1,5,25", help="numbers of TVs")
    ap.add_argument("--cases", default="4,16", help="sweep sizes [cases]")
    ap.add_argument("--no-dask", action="store_true", help="leave out the Dask cluster")
    ap.add_argument("--solvers", default="rti,rti-daqp,rti-hpipm",
                    help="solvers of the step table (comma-separated)")
    ap.add_argument("--steps-only", action="store_true", help="only the step table")
    ap.add_argument("--json", metavar="FILE", default=None)
    a = ap.parse_args(argv)
    from ..control.mpc import SOLVERS

    solvers = tuple(v for v in a.solvers.split(",") if v)
    if not solvers or any(v not in SOLVERS for v in solvers):
        ap.error(f"--solvers {a.solvers}: expected names from {', '.join(SOLVERS)}")
    res = run(a.json, _ints(a.horizons, "--horizons", ap, 3), _ints(a.tvs, "--tvs", ap, 1),
              _ints(a.cases, "--cases", ap, 1), not a.no_dask, solvers, a.steps_only)
    _print(res)
    return 0
