"""Benchmark of sweeps (``steerguard bench sweep``): wall time of a 1000-case sweep with the
rti controller (each case also runs its unassisted twin, so 2000 runs) on the local process
pool, the speed-up of 2 workers against 1 on a subset, and on the same subset today's path
(the reference loop, a controller built per run) against the compiled loop.

The cases are the paper neighbourhood with a compliant driver (EV 8-14 m/s, TV gap -70 to
-30 m, TV 15-25 m/s, lane change over 4-6 s), 12 s each. Targets: the 1000 cases
in at most 30 s on a 2-core machine, speed-up >= 1.7.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from ..docfill import CLI_ENTRY, fill_doc

__all__ = ["run", "main", "bench_sweep"]


def bench_sweep(samples: int, seed: int = 7):
    """The benchmark's sweep: ``samples`` paper-neighbourhood cases, rti controller.

    Parameters
    ----------
    samples : int
        Random cases drawn [-].
    seed : int, optional
        Seed of the case draw.

    Returns
    -------
    Sweep
    """
    from ..scenario.sweepfile import sweep_from_dict

    return sweep_from_dict({
        "name": "bench", "base": "paper", "controllers": ["rti"], "samples": samples,
        "seed": seed,
        "random": {"ego.speed": [8.0, 14.0], "targets.0.gap": [-70.0, -30.0],
                   "targets.0.speed": [15.0, 25.0], "driver.duration": [4.0, 6.0]},
    }, "<bench>")


def _time(sweep, workers: int | None = None, reference: bool = False, **run_kw) -> float:
    """Wall time [s] of running ``sweep`` into a temporary folder (``run_kw``: further
    arguments of :func:`~steerguard.experiment.sweep.run_sweep`, e.g. ``scheduler``);
    ``reference``: today's path (``STEERGUARD_FAST_LOOP=0`` in the workers, a controller
    built per run)."""
    from ..experiment.sweep import run_sweep

    out = Path(tempfile.mkdtemp(prefix="steerguard-bench-"))
    was = os.environ.get("STEERGUARD_FAST_LOOP")
    if reference:
        os.environ["STEERGUARD_FAST_LOOP"] = "0"  # the workers inherit it
        run_kw.setdefault("reuse_controllers", False)
    try:
        t0 = time.perf_counter()
        res = run_sweep(sweep, out, workers=workers, progress=False, **run_kw)
        wall = time.perf_counter() - t0
        if res.errors:
            raise RuntimeError(f"{res.errors} runs raised during the benchmark")
        return wall
    finally:
        if reference:
            if was is None:
                os.environ.pop("STEERGUARD_FAST_LOOP", None)
            else:
                os.environ["STEERGUARD_FAST_LOOP"] = was
        shutil.rmtree(out, ignore_errors=True)


def run(cases: int = 1000, speedup_cases: int = 200, workers: int = 2,
        json_path: str | None = None) -> dict:
    """Time ``cases`` cases on ``workers`` processes, and ``speedup_cases`` cases on 1 and on
    ``workers`` processes and on today's path with ``workers`` processes.

    Parameters
    ----------
    cases : int, optional
        Cases of the full timed sweep [-] (each run assisted and unassisted).
    speedup_cases : int, optional
        Cases of the subset timed on 1 and on ``workers`` processes [-].
    workers : int, optional
        Worker processes [-].
    json_path : str, optional
        If given, also write the result there as JSON.

    Returns
    -------
    dict
        ``cases``, ``runs`` (cases x 2: rti and its twin), ``wall_s`` [s],
        ``runs_per_s`` [1/s], ``speedup`` (1-worker wall / ``workers``-worker wall on the
        subset) [-], ``wall_1_s``, ``wall_n_s`` [s], ``reference_wall_n_s`` (today's path
        on the subset) [s], ``reference_ratio`` (today's wall / the compiled wall, subset,
        ``workers`` processes) [-], ``fast_loop`` (None, or why the compiled loop does not
        run these cases), ``load_avg`` (1-minute load average at the start and the end)
        [-], ``workers``, ``cpus``, ``python``.
    """
    from ..scenario.sweepfile import sweep_from_dict  # noqa: F401 - imports before timing
    from ..sim.fast import unsupported

    load0 = _load()
    sub = bench_sweep(speedup_cases, seed=11)
    _time(bench_sweep(4, seed=3), 1)  # warm-up: imports, caches, the compiled library
    w1 = _time(sub, 1)
    wn = _time(sub, workers)
    ref = _time(sub, workers, reference=True)
    full = _time(bench_sweep(cases), workers)
    runs = 2 * cases
    first = bench_sweep(1).case(0)
    from ..scenario.schema import scenario_from_dict

    out = {"cases": cases, "runs": runs, "wall_s": full, "runs_per_s": runs / full,
           "speedup_cases": speedup_cases, "wall_1_s": w1, "wall_n_s": wn, "speedup": w1 / wn,
           "reference_wall_n_s": ref, "reference_ratio": ref / wn,
           "fast_loop": unsupported(scenario_from_dict(first.scenario, "<bench>")),
           "load_avg": [load0, _load()],
           "workers": workers, "cpus": os.cpu_count(), "python": platform.python_version(),
           "target_wall_s": 30.0, "target_speedup": 1.7}
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(out, indent=1) + "\n")
    return out


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


@fill_doc(cli_entry=CLI_ENTRY)
def main(argv: Sequence[str] | None = None) -> int:
    """``steerguard bench sweep [--cases N] [--speedup-cases N] [--workers N] [--json F]``.

    {cli_entry}
    """
    ap = argparse.ArgumentParser(prog="steerguard bench sweep", description=__doc__)
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--speedup-cases", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", metavar="FILE", default=None)
    a = ap.parse_args(argv)
    r = run(a.cases, a.speedup_cases, a.workers, a.json)
    print(f"load average {r['load_avg'][0]} -> {r['load_avg'][1]} on {r['cpus']} CPUs; "
          f"loop: {'compiled' if r['fast_loop'] is None else r['fast_loop']}\n")
    print(f"| measure | value | target |\n|---|---|---|\n"
          f"| {r['cases']} cases ({r['runs']} runs), {r['workers']} workers | "
          f"{r['wall_s']:.1f} s ({r['runs_per_s']:.1f} runs/s) | <= 30 s |\n"
          f"| speed-up {r['workers']} workers vs 1 ({r['speedup_cases']} cases: "
          f"{r['wall_1_s']:.1f} s vs {r['wall_n_s']:.1f} s) | {r['speedup']:.2f} | >= 1.7 |\n"
          f"| today's path vs compiled ({r['speedup_cases']} cases, {r['workers']} workers: "
          f"{r['reference_wall_n_s']:.1f} s vs {r['wall_n_s']:.1f} s) | "
          f"{r['reference_ratio']:.2f} | |")
    print(json.dumps(r))
    return 0
