"""The one explicit multi-rate closed loop.

The :class:`~steerguard.sim.world.World` (plant, driver, traffic, sensors, EPS) advances at
the fine step ``plant.dt``; the controller is stepped every ``mpc.T_mpc`` and its moves are
applied in turn, each held for ``Command.dt`` (normally ``mpc.Ts``: u_0 for the first
0.1 s, u_1 for the next). The controller sees an :class:`~steerguard.state.Observation`
built from measurements only, never the world's parts; it gets the EPS's measurements at
every fine step through :meth:`~steerguard.control.base.Controller.observe`. Every command
reaches the column through the EPS's safety monitor, whatever the controller is.

``sim`` knows only the controller protocol (:mod:`steerguard.control.base`); building a
controller from a scenario is the experiment layer's job.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict
from typing import Any

import numpy as np

from ..control.base import Controller, NullController
from ..control.validation import ValidationResult
from ..record.log import RunLog, RunRecord
from ..scenario.schema import Scenario
from ..state import NX, STATE_FIELDS, StepInfo, X
from .world import World, initial_state

__all__ = ["simulate", "initial_state", "SimulationError"]

_STATE_LIMIT = 1.0e6
"""Largest |component| of the state before a run counts as diverged [SI units]: far above
anything physical (s reaches 36 km in the longest run at the highest speed), far below
where floating point gives up."""


class SimulationError(RuntimeError):
    """The closed loop left the numbers: a non-finite or diverged state (a run ends with
    this error, never with a summary of nonsense)."""


@contextmanager
def _gc_paused():
    # Pause the cyclic garbage collector during the loop, as a real-time loop would: the
    # loop makes no reference cycles, and a collection inside a solve (several ms) would
    # show up as a solve time.
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _sizes(traffic, name: str, default: float) -> tuple[float, ...]:
    """Each TV's ``length`` or ``width`` [m]; empty when all are the EV's ``default``."""
    a = getattr(traffic, name, None)
    if a is None or all(float(v) == default for v in a):
        return ()
    return tuple(float(v) for v in a)


class _Trace:
    """The arrays of a run, filled step by step."""

    def __init__(self, K: int, n_tv: int, dt: float) -> None:
        self.t = np.arange(K + 1) * dt
        self.x = np.empty((K + 1, NX))
        self.tau_c, self.tau_cmd, self.tau_d = np.zeros(K + 1), np.zeros(K + 1), np.zeros(K + 1)
        self.override = np.zeros(K + 1, dtype=bool)
        self.tv_s, self.tv_v = np.empty((K + 1, n_tv)), np.empty((K + 1, n_tv))
        self.tv_ey = np.empty((K + 1, n_tv))
        self.plans: list[tuple[float, StepInfo]] = []
        self.validation: list[str] = []

    def plan(self, t: float, info: StepInfo) -> None:
        self.plans.append((float(t), info))
        # A guarded controller's info carries the validator's verdict.
        verdict = getattr(info, "validation", None)
        self.validation.append(verdict.action if isinstance(verdict, ValidationResult)
                               else "")

    def state(self, k: int, world: World) -> None:
        self.x[k] = world.x
        self.tv_s[k] = world.traffic.s
        self.tv_v[k] = world.traffic.v
        self.tv_ey[k] = world.traffic.ey

    def inputs(self, k: int, r) -> None:
        self.tau_c[k], self.tau_cmd[k], self.tau_d[k] = r.tau_c, r.tau_cmd, r.tau_d
        self.override[k] = r.overridden

    def close(self, K: int, world: World) -> None:
        self.state(K, world)
        for a in (self.tau_c, self.tau_cmd, self.tau_d, self.override):
            a[K] = a[K - 1] if K else 0

    def plan_arrays(self) -> dict:
        """Per-solve plans as arrays; solves without a plan are NaN rows, and a run where
        no solve had a plan (the null controller) gets no plans at all."""
        us = [np.asarray(i.plan_u, dtype=float) for _, i in self.plans]
        N = max((u.size for u in us), default=0)
        if N == 0:
            return {}
        S = len(us)
        pu, px = np.full((S, N), np.nan), np.full((S, N + 1, NX), np.nan)
        plo, phi = np.full((S, N + 1), np.nan), np.full((S, N + 1), np.nan)
        for j, (_, info) in enumerate(self.plans):
            xj = np.asarray(info.plan_x, dtype=float)
            lo = np.asarray(info.ey_min, dtype=float)
            hi = np.asarray(info.ey_max, dtype=float)
            if us[j].size == N:
                pu[j] = us[j]
            if xj.shape == (N + 1, NX):
                px[j] = xj
            if lo.size == N + 1:
                plo[j] = lo
            if hi.size == N + 1:
                phi[j] = hi
        return dict(plan_t=np.array([t for t, _ in self.plans]), plan_u=pu, plan_x=px,
                    plan_ey_min=plo, plan_ey_max=phi)


def simulate(scenario: Scenario, controller: Controller | None = None,
             traffic: Callable[[Scenario, float], Any] | None = None) -> RunLog:
    """Run ``scenario`` in closed loop with ``controller`` and return the log.

    Parameters
    ----------
    scenario : steerguard.scenario.Scenario
        Road, EV speed, driver, targets, parameters and duration [s].
    controller : Controller, optional
        A :class:`~steerguard.control.base.Controller`; ``None`` runs without assistance
        (:class:`~steerguard.control.base.NullController`). It is ``reset()`` first.
        Every command passes the EPS's safety monitor here, but the measurements reach
        the controller as the sensors give them: a bare MPC
        (:data:`~steerguard.control.UnguardedController`, from ``make_controller``) may
        raise on a faulty one (``[faults]``), and its exception ends the run; wrap it in a
        :class:`~steerguard.control.guarded.GuardedController` (``monitor=None``), as
        :func:`steerguard.experiment.build_controller` does.
    traffic : callable, optional
        ``traffic(scenario, ev_s0)`` builds the traffic model (see
        :class:`~steerguard.sim.world.World`); ``None``: our IDM traffic. This is how an
        adapter (SUMO) drives the TVs without ``sim`` importing it.

    Returns
    -------
    RunLog
        Rows at every fine step from t = 0 to ``scenario.duration`` (the inputs of a row
        are those applied from its time on), one plan per solve, and the typed
        :class:`~steerguard.record.log.RunRecord` (``log.record``; ``log.meta`` is its
        JSON form). The log's ``tau_cmd`` is the monitor's output (what was sent),
        ``tau_c`` what the EPS applied (``faults.eps_gain`` times it).

    Raises
    ------
    TypeError
        If ``controller`` is not a :class:`~steerguard.control.base.Controller`.
    SimulationError
        If the state becomes non-finite or diverges (beyond 1e6 in any component).
    """
    sc = scenario
    ctrl = NullController(sc.mpc) if controller is None else controller
    if not isinstance(ctrl, Controller):
        raise TypeError(f"simulate: controller {type(ctrl).__name__} is not a "
                        "steerguard.control.base.Controller (subclass it)")
    mp = sc.mpc
    world = World(sc, traffic)
    dt = world.dt
    K = int(round(sc.duration / dt))
    per_solve = int(round(mp.T_mpc / dt))
    if abs(per_solve * dt - mp.T_mpc) > 1e-9 or abs(round(mp.Ts / dt) * dt - mp.Ts) > 1e-9:
        world.close()
        raise ValueError(f"MPCParams.Ts = {mp.Ts} s and T_mpc = {mp.T_mpc} s: expected whole "
                         f"multiples of the plant step {dt} s")
    trace = _Trace(K, world.traffic.n, dt)
    ctrl.reset()
    world.reset()
    moves, per_move, k_solve = np.zeros(1), 1, 0
    wall0 = time.perf_counter()
    try:
        with _gc_paused():
            for k in range(K):
                t = float(trace.t[k])
                ctrl.observe(t, *world.eps_measurement())
                solve = k % per_solve == 0
                world.sense(t, solve)
                if solve:
                    cmd = ctrl.step(world.observation(t))
                    moves = np.asarray(cmd.moves, dtype=float).ravel()
                    if moves.size == 0:
                        moves = np.zeros(1)
                    per_move, k_solve = max(1, int(round(cmd.dt / dt))), k
                    trace.plan(t, cmd.info)
                move = moves[min((k - k_solve) // per_move, moves.size - 1)]  # zero-order hold
                trace.state(k, world)
                trace.inputs(k, world.advance(t, move))
                x = world.x
                if not np.abs(x).max() <= _STATE_LIMIT:  # NaN fails the comparison too
                    bad = int(np.argmax(~np.isfinite(x) | (np.abs(np.nan_to_num(x, nan=np.inf))
                                                            > _STATE_LIMIT)))
                    raise SimulationError(
                        f"{sc.source or sc.name}: the simulation diverged at t = "
                        f"{t + dt:.4g} s ({STATE_FIELDS[bad].name} = {x[bad]:.3g}): the "
                        "plant step or the parameters are outside what the model holds")
    finally:
        world.close()
    wall = time.perf_counter() - wall0
    trace.close(K, world)
    record = RunRecord(
        scenario=sc, controller=ctrl.kind, report=ctrl.report(),
        driver=world.driver.report(), monitor=asdict(world.eps.monitor.counters),
        sensors_dropped=world.sensors.dropped,
        tv_lanes=tuple(int(v) for v in world.traffic.lane), final_lane=world.final_lane(),
        wall_s=wall, tv_length=_sizes(world.traffic, "length", sc.vehicle.length),
        tv_width=_sizes(world.traffic, "width", sc.vehicle.width))
    return RunLog(
        t=trace.t, x=trace.x, tau_c=trace.tau_c, tau_cmd=trace.tau_cmd, tau_d=trace.tau_d,
        override=trace.override, solve_validation=trace.validation,
        delta=trace.x[:, X.THETA] / sc.steering.ratio, tv_s=trace.tv_s,
        tv_ey=trace.tv_ey, tv_v=trace.tv_v,
        solve_ms=np.array([float(i.solve_ms) for _, i in trace.plans]),
        solve_status=[str(i.status) for _, i in trace.plans], record=record,
        **trace.plan_arrays(),
    )
