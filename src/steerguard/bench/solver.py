"""Solver benchmark: the RTIs, the converged solvers, the generated C step and do-mpc on
the same OCP (13).

Methods: every solver of :class:`TorqueMPC` (``rti``, ``rti2`` = rti with two Gauss-Newton
steps, ``rti-daqp``, ``rti-qrqp``, ``gn``, ``sqp``, ``exact``, and the stage-structured
``rti-hpipm``, ``gn-hpipm``, ``fatrop``), ``do-mpc``, and the generated C
step called through ``ctypes`` (``c-daqp``, ``c-qrqp``; built with the system C compiler
into a temporary folder). Besides, the C example program times the generated step on the
same states by itself (``clock_gettime``, no Python), reported with its ratio to the
Python ``rti`` solve.

All methods solve, in one run, the same sequence of OCPs taken along a closed loop of the
paper case (so the lateral constraints are active part of the time). Each method's first
move is compared with the converged (``exact``) solution at the same state.

Timing is the wall time of the solve alone (``StepInfo.solve_ms`` for :class:`TorqueMPC`,
``make_step`` for do-mpc); the lateral bounds are computed outside the timed region for
every method. Never run by the tests.

Usage::

    python -m steerguard.bench.solver [--horizon N] [--methods A,B,...] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import shutil
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..control.constraints import lateral_bounds
from ..control.mpc import TorqueMPC
from ..docfill import CLI_ENTRY, fill_doc
from ..models.augmented import euler_step
from ..params import IDMParams, MPCParams, RoadParams, SafetyParams, SteeringParams, VehicleParams
from ..state import NX, Observation, X
from .paper_case import paper_case_observations

__all__ = ["run", "main", "DoMPCSolver"]


class DoMPCSolver:
    """The OCP (13) written for do-mpc 5.x (benchmark only; do-mpc is a dev dependency).

    do-mpc has no u_{-1} in its constraints, so the last input is an extra state ``u_last``
    (x_next = u) and (13d) is a constraint on ``u - u_last``. Its soft constraints carry
    their own slacks; with ``nl_cons_single_slack`` one slack per soft constraint is shared
    over the horizon and its penalty is added once per step, so ``M / N`` per step gives
    M eps, as in (13a). Its nonlinear constraints act on x_0..x_{N-1}; e_y at the next step
    depends on the state only (Euler), so (13e) for indices 1..N is written on x_k.

    Parameters
    ----------
    vehicle : VehicleParams, optional
        Vehicle of the prediction model and the car size of the lateral bounds.
    steering : SteeringParams, optional
        Steering-column parameters of the prediction model.
    mpc : MPCParams, optional
        Horizon N [-], period Ts [s], weights Q, R, M, torque [Nm] and rate [Nm/s] limits.
    safety : SafetyParams, optional
        Safety-box parameters of the lateral bounds (10).
    road : RoadParams, optional
        Lanes (width [m]) of the lateral bounds.
    idm : IDMParams, optional
        IDM of the TVs' prediction in the lateral bounds.
    """

    def __init__(self, vehicle=VehicleParams(), steering=SteeringParams(), mpc=MPCParams(),
                 safety=SafetyParams(), road=RoadParams(), idm=IDMParams()) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        self.vehicle, self.mpc, self.safety, self.road, self.idm = (
            vehicle, mpc, safety, road, idm)
        N, Ts = mpc.N, mpc.Ts
        model = do_mpc.model.Model("discrete", "SX")
        zeta = model.set_variable("_x", "zeta", (NX, 1))
        u_last = model.set_variable("_x", "u_last")
        tau = model.set_variable("_u", "tau")
        lb = model.set_variable("_tvp", "ey_min")
        ub = model.set_variable("_tvp", "ey_max")
        model.set_rhs("zeta", euler_step(zeta, tau, 0.0, Ts, vehicle, steering))  # (13b)
        model.set_rhs("u_last", tau)
        model.setup()

        ctrl = do_mpc.controller.MPC(model)
        ctrl.settings.n_horizon = N
        ctrl.settings.t_step = Ts
        ctrl.settings.n_robust = 0
        ctrl.settings.store_full_solution = False
        ctrl.settings.nl_cons_single_slack = True
        ctrl.settings.supress_ipopt_output()
        ctrl.set_objective(
            mterm=model.x["u_last"] * 0.0,
            lterm=mpc.Q * tau**2 + mpc.R * (tau - u_last) ** 2,  # (13a)
        )
        ctrl.bounds["lower", "_u", "tau"] = mpc.tau_min  # (13c)
        ctrl.bounds["upper", "_u", "tau"] = mpc.tau_max
        ctrl.set_nl_cons("rate_up", tau - u_last, ub=mpc.dtau_max * Ts)  # (13d)
        ctrl.set_nl_cons("rate_down", u_last - tau, ub=-mpc.dtau_min * Ts)
        ey_next = euler_step(zeta, tau, 0.0, Ts, vehicle, steering)[X.EY]  # no u in it
        ctrl.set_nl_cons("ey_low", lb - ey_next, ub=0.0, soft_constraint=True,
                         penalty_term_cons=mpc.M / N)  # (13e)
        ctrl.set_nl_cons("ey_high", ey_next - ub, ub=0.0, soft_constraint=True,
                         penalty_term_cons=mpc.M / N)
        self._tvp = ctrl.get_tvp_template()

        def tvp_fun(_t):
            return self._tvp

        ctrl.set_tvp_fun(tvp_fun)
        ctrl.setup()
        self._ctrl = ctrl
        self.reset()

    def reset(self) -> None:
        """Forget the warm start."""
        self._ctrl.reset_history()
        self._ctrl.opt_x_num.master[:] = 0.0
        self._first = True

    def bounds(self, obs: Observation) -> None:
        """Set the lateral bounds (10) for ``obs`` (not timed).

        Parameters
        ----------
        obs : Observation
            EV state and targets the bounds are computed from.
        """
        z = obs.state
        b = lateral_bounds(z[X.EY], z[X.S], z[X.VX], obs.targets, self.mpc.N, self.mpc.Ts,
                           self.road, self.vehicle, self.safety, self.idm)
        for k in range(self.mpc.N + 1):
            i = min(k + 1, self.mpc.N)  # stage k constrains index k+1
            self._tvp["_tvp", k, "ey_min"] = b.ey_min[i]
            self._tvp["_tvp", k, "ey_max"] = b.ey_max[i]

    def solve(self, obs: Observation) -> float:
        """Solve the OCP at ``obs`` (bounds set before); return the first move [Nm].

        Parameters
        ----------
        obs : Observation
            Initial state zeta and last applied torque ``tau_applied`` [Nm] (u_{-1}).

        Returns
        -------
        float
            First torque move [Nm].
        """
        x0 = np.append(obs.state, obs.tau_applied).reshape(-1, 1)
        if self._first:
            self._ctrl.x0 = x0
            self._ctrl.set_initial_guess()
            self._first = False
        return float(self._ctrl.make_step(x0)[0, 0])


def _stats(times_ms: Sequence[float], diffs: Sequence[float],
           cpu_ms: Sequence[float] = ()) -> dict:
    t = np.asarray(times_ms)
    out = {
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "p99_ms": float(np.percentile(t, 99)),
        "max_abs_torque_diff_nm": float(np.max(diffs)),
    }
    if len(cpu_ms):
        out["cpu_median_ms"] = float(np.median(cpu_ms))
        out["cpu_p99_ms"] = float(np.percentile(cpu_ms, 99))
    return out


def _wall_timed(obj, attr: str, sink: list[float]) -> None:
    """Wrap ``obj.attr`` so that each call appends its wall time [ms] to ``sink``."""
    f = getattr(obj, attr)

    def timed(*args):
        t0 = time.perf_counter()
        try:
            return f(*args)
        finally:
            sink.append(1e3 * (time.perf_counter() - t0))

    setattr(obj, attr, timed)


def _cpu_timed(obj, attr: str, sink: list[float]) -> None:
    """Wrap ``obj.attr`` so that each call appends its thread CPU time [ms] to ``sink``:
    on a machine shared with other jobs the wall-time tail is the scheduler's, the CPU
    time is the solver's."""
    f = getattr(obj, attr)

    def timed(*args):
        t0 = time.thread_time()
        try:
            return f(*args)
        finally:
            sink.append(1e3 * (time.thread_time() - t0))

    setattr(obj, attr, timed)


DEFAULT_METHODS = ("rti", "rti2", "rti-daqp", "rti-hpipm", "gn", "gn-hpipm", "fatrop", "sqp",
                   "exact", "do-mpc", "c-daqp")
"""Methods of the default run (``rti-qrqp`` and ``c-qrqp`` on request: milliseconds)."""
METHODS = (*DEFAULT_METHODS, "rti-qrqp", "c-qrqp", "rti-robust")
"""``rti-robust``: the recommended controller's MPC (:mod:`steerguard.control.robust`, with
the held intent-aware prediction), timed as its solve plus its finish check
(:func:`~steerguard.control.constraints.finish_check`), which the other methods do not
have."""


def _build_c(mpc: MPCParams, qp: str, folder: Path):
    """The generated step for ``mpc`` with QP ``qp``, compiled in ``folder``."""
    from ..control import codegen

    codegen.generate(folder, mpc=mpc, qp=qp)
    lib = codegen.build_library(folder)
    return codegen.CompiledController(lib, mpc=mpc), codegen.build_example(folder)


def run(horizon: int = 10, json_path: str | None = None, min_solves: int = 600,
        with_do_mpc: bool = True, methods: Sequence[str] = DEFAULT_METHODS) -> dict:
    """Time every method on the same sequence of OCPs and compare their first moves.

    Parameters
    ----------
    horizon : prediction horizon N [steps].
    json_path : if given, write the result there as JSON.
    min_solves : at least this many timed solves per method [-].
    with_do_mpc : include do-mpc (needs the dev dependency) if in ``methods``.
    methods : names from :data:`METHODS`; the ``c-*`` ones are skipped (with a note)
        when no C compiler is found.

    Returns
    -------
    dict ``{"N": N, "methods": {name: {"median_ms", "p95_ms", "p99_ms",
    "max_abs_torque_diff_nm"}}, "c_example": {...} or None}``.
    """
    from ..control.codegen import find_compiler, run_example, write_steps

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"methods {', '.join(unknown)}: expected names from "
                         f"{', '.join(METHODS)}")
    mpc = dataclasses.replace(MPCParams(), N=horizon)
    exact = TorqueMPC(mpc=mpc, solver="exact")
    observations, commands = paper_case_observations(exact)
    reference = np.array([c.moves[0] for c in commands])
    reps = max(1, math.ceil(min_solves / len(observations)))

    tmp = Path(tempfile.mkdtemp(prefix="steerguard-bench-c-"))
    built: dict[str, tuple] = {}
    todo: dict[str, object] = {}
    branch_ms: list[float] = []  # rti-robust's choice of the bounds' branch, per call [ms]
    for name in methods:
        if name == "rti2":
            todo[name] = TorqueMPC(mpc=mpc, solver="rti", sqp_steps=2)
        elif name == "do-mpc":
            if with_do_mpc:
                todo[name] = DoMPCSolver(mpc=mpc)
        elif name.startswith("c-"):
            if find_compiler() is None:
                print(f"({name} skipped: no C compiler found)")
                continue
            built[name] = _build_c(mpc, name[2:], tmp / name)
            todo[name] = built[name][0]
        elif name == "rti-robust":
            from ..control import robust

            todo[name] = robust.rti_branch(
                mpc=mpc, prediction="intent",
                safety=dataclasses.replace(SafetyParams(), margin=0.35))
            # its extra work: the finish check (the bounds (10) are outside the timed
            # region for every method, as for rti)
            _wall_timed(robust, "finish_check", branch_ms)
        else:
            todo[name] = TorqueMPC(mpc=mpc, solver=name)
    methods = todo

    result: dict = {"N": horizon, "methods": {}}
    for name, method in methods.items():
        times: list[float] = []
        diffs: list[float] = []
        cpu: list[float] = []
        if isinstance(method, TorqueMPC):
            _cpu_timed(method._solver, "solve", cpu)
        elif isinstance(method, DoMPCSolver):
            _cpu_timed(method, "solve", cpu)
        else:  # the compiled step
            _cpu_timed(method._lib, "sg_ctrl_step", cpu)
        n_first = len(observations)  # the untimed pass
        for rep in range(reps + 1):  # the first pass warms up and is not counted
            method.reset()
            gc.collect()
            gc.disable()
            try:
                for obs, ref in zip(observations, reference, strict=True):
                    if isinstance(method, DoMPCSolver):
                        method.bounds(obs)
                        t0 = time.perf_counter()
                        u0 = method.solve(obs)
                        ms = 1e3 * (time.perf_counter() - t0)
                    else:
                        n_b = len(branch_ms) if name == "rti-robust" else 0
                        cmd = method.step(obs)
                        u0, ms = float(cmd.moves[0]), cmd.info.solve_ms
                        if name == "rti-robust":  # plus the branch choice of this step
                            ms += sum(branch_ms[n_b:])
                    if rep > 0:
                        times.append(ms)
                        diffs.append(abs(u0 - ref))
            finally:
                gc.enable()
        result["methods"][name] = _stats(times, diffs, cpu[n_first:])

    # The generated step timed by its own example program, on the same states.
    result["c_example"] = None
    c_name = next((n for n in ("c-daqp", "c-qrqp") if n in built), None)
    if c_name is not None:
        ctrl, exe = built[c_name]
        steps = write_steps(tmp / "steps.bin", ctrl, observations)
        ex = run_example(exe, steps, repeats=max(reps, 20))
        ex_diff = float(np.max(np.abs(ex["u0"] - reference)))
        ratio = (result["methods"]["rti"]["median_ms"] * 1e3 / ex["median_us"]
                 if "rti" in result["methods"] else math.nan)
        result["c_example"] = {"method": c_name, "median_us": ex["median_us"],
                               "p99_us": ex["p99_us"], "steps": ex["steps"],
                               "cpu_median_us": ex["cpu_median_us"],
                               "cpu_p99_us": ex["cpu_p99_us"],
                               "max_abs_torque_diff_nm": ex_diff,
                               "python_rti_over_c": ratio}
    shutil.rmtree(tmp, ignore_errors=True)

    print(f"OCP (13), N = {horizon}, {len(observations)} states of the paper case x {reps} "
          f"= {len(observations) * reps} timed solves per method")
    print(f"{'method':9s} {'median ms':>10s} {'p95 ms':>8s} {'p99 ms':>8s} "
          f"{'|du0| vs exact [Nm]':>20s} {'CPU median ms':>14s} {'CPU p99 ms':>11s}")
    for name, s in result["methods"].items():
        print(f"{name:9s} {s['median_ms']:10.3f} {s['p95_ms']:8.3f} {s['p99_ms']:8.3f} "
              f"{s['max_abs_torque_diff_nm']:20.2e} {s.get('cpu_median_ms', math.nan):14.3f} "
              f"{s.get('cpu_p99_ms', math.nan):11.3f}")
    ce = result["c_example"]
    if ce is not None:
        print(f"generated C step ({ce['method']}) timed by its example main over "
              f"{ce['steps']} steps: median {ce['median_us']:.1f} us, p99 "
              f"{ce['p99_us']:.1f} us (CPU time: median {ce['cpu_median_us']:.1f} us, p99 "
              f"{ce['cpu_p99_us']:.1f} us), |du0| vs exact "
              f"{ce['max_abs_torque_diff_nm']:.2e} Nm; "
              f"Python rti median / C median = {ce['python_rti_over_c']:.1f}")
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(result, fh, indent=2)
    return result


@fill_doc(cli_entry=CLI_ENTRY)
def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry: ``--horizon N`` (default 10), ``--methods A,B``, ``--json FILE``;
    bad input: one line on stderr, exit status 2.

    {cli_entry}
    """
    ap = argparse.ArgumentParser(prog="steerguard-bench-solver", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--horizon", type=int, default=10, help="prediction horizon N [steps]")
    ap.add_argument("--json", metavar="FILE", default=None, help="write the result as JSON")
    ap.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                    help=f"comma-separated, from {', '.join(METHODS)} (default "
                         f"{','.join(DEFAULT_METHODS)})")
    args = ap.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        ap.error(f"--methods {args.methods}: expected names from {', '.join(METHODS)}")
    if args.horizon < 2:
        ap.error(f"--horizon {args.horizon}: expected an integer >= 2")
    run(horizon=args.horizon, json_path=args.json, methods=methods)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
