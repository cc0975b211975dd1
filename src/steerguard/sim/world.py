"""The World of one scenario: plant, driver, traffic, sensors and EPS, stepped at the fine
step ``plant.dt``.

The loop (:mod:`steerguard.sim.loop`) asks it for the EPS's measurements
(:meth:`World.eps_measurement`), for an observation (:meth:`World.observation`) and to
advance one fine step with the controller's held move (:meth:`World.advance`); it never
reaches into the parts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.guard import SafetyMonitor
from ..road import curvature_at, lane_of
from ..scenario.schema import Scenario
from ..state import Observation, X
from .driver import DriverModel, build_driver
from .eps import EPS
from .plant import Plant, shared_plant
from .replay import ReplayTraffic
from .sensors import Sensors
from .traffic import Traffic

__all__ = ["World", "StepResult", "initial_state"]


def initial_state(plant: Plant, speed: float, kappa: float) -> tuple[np.ndarray, float]:
    """The EV on its lane centre at ``speed`` [m/s], in steady cornering on ``kappa``.

    Parameters
    ----------
    plant : Plant
        The simulated car.
    speed : float
        Longitudinal speed [m/s].
    kappa : float
        Road curvature [1/m].

    Returns
    -------
    (x0, tau_r0) : tuple
        The augmented state and the aligning torque there [Nm].
    """
    return plant.steady_state(speed, kappa)


@dataclass(frozen=True)
class StepResult:
    """What one fine step applied."""

    tau_cmd: float
    """The safety monitor's output, the command sent [Nm]."""
    tau_c: float
    """What the EPS applied [Nm]."""
    overridden: bool
    """Whether the driver-override latch was set."""
    tau_d: float
    """The driver torque over the step, as the torque sensor reads it [Nm]."""


class World:
    """Plant, driver, traffic, sensors and EPS of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        Road, EV, driver, targets, parameters and faults.
    traffic : callable, optional
        ``traffic(scenario, ev_s0)`` builds the traffic model given the EV's arc length at
        t = 0 [m]; None: :class:`~steerguard.sim.traffic.Traffic`. The model has the
        interface of ``Traffic`` (``n``, ``lane``, ``ey``, ``s``, ``v``, ``length``,
        ``width``, ``reset()``,
        ``step(dt, ev_s, ev_ey, ev_v)``) and, if it has ``close()``, is closed by
        :meth:`close` (its ``s`` and ``v`` must stay readable).
    """

    def __init__(self, scenario: Scenario,
                 traffic: Callable[[Scenario, float], Any] | None = None) -> None:
        sc = self.scenario = scenario
        self.dt = sc.plant.dt
        self.kappa = curvature_at(sc.road, 0.0)  # kappa(s) at the EV's start, s = 0
        self._profiled = sc.road.profile is not None
        self.plant = shared_plant(sc.vehicle, sc.steering, sc.plant)
        self._x0, tau_r0 = initial_state(self.plant, sc.ego_speed, self.kappa)
        self.driver: DriverModel = build_driver(sc, self._x0, tau_r0, self.plant)
        s0 = float(self._x0[X.S])
        self.traffic = (Traffic(sc.targets, sc.road, sc.vehicle, sc.idm, ev_s0=s0)
                        if traffic is None else traffic(sc, s0))
        if traffic is None and sc.replay is not None:  # recorded vehicles, replayed
            self.traffic = ReplayTraffic(sc.replay, sc.road, sc.vehicle, sc.idm, ev_s0=s0)
        self.sensors = Sensors(sc.faults, self.dt)
        self.eps = EPS(SafetyMonitor(sc.monitor), sc.faults.eps_gain)
        # A delayed sample needs every step's measurement.
        self._record_all = sc.faults.delay > 0
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: the EV on its lane centre, every part reset."""
        self.x = self._x0.copy()
        self.driver.reset()
        self.traffic.reset()
        self.sensors.reset()
        self.eps.reset()
        self.kappa = curvature_at(self.scenario.road, float(self._x0[X.S]))
        self._pvec = self.plant.arm_vector(self.driver.relaxed_arm, self.kappa)
        self.tau_d_meas = 0.0
        """The EPS torque sensor's latest reading [Nm]."""
        self.tau_last = 0.0
        """The command in force over the step that ends now [Nm]."""

    def eps_measurement(self) -> tuple[float, float, float, float, float]:
        """What the EPS measures now, for a controller's ``observe``: wheel angle [rad] and
        rate [rad/s] (with the wheel-angle faults), the torque commanded over the step that
        ends now [Nm], the torque sensor's reading [Nm] and the speed [m/s]."""
        x = self.x
        return (*self.sensors.column(x), self.tau_last, self.tau_d_meas, float(x[X.VX]))

    def sense(self, t: float, solve: bool) -> None:
        """Let the sensors take their sample at ``t`` [s] (every step when they are delayed,
        else only at a solve).

        Parameters
        ----------
        t : float
            Time [s].
        solve : bool
            Whether the controller is stepped at ``t``.
        """
        if self._record_all or solve:
            tr = self.traffic
            self.sensors.record(t, self.x, self.kappa, self.tau_d_meas, tr.s, tr.v, tr.lane,
                                tr.ey, getattr(tr, "length", None), getattr(tr, "width", None))

    def observation(self, t: float) -> Observation:
        """What the controller sees at ``t`` [s] (measurements only).

        Parameters
        ----------
        t : float
            Time [s].
        """
        return self.sensors.observe(t, self.tau_last)

    def advance(self, t: float, move: float) -> StepResult:
        """One fine step from ``t`` [s] with the controller's held ``move`` [Nm].

        The move reaches the column through the EPS's safety monitor, with the torque
        sensor's latest reading and the true speed (never the controller's measurements).

        Parameters
        ----------
        t : float
            Time [s].
        move : float
            The controller's torque request [Nm].
        """
        x, dt, drv = self.x, self.dt, self.driver
        if self._profiled:  # the road's curvature at the EV's s into the plant (1d), (1f)
            self.kappa = self._pvec[4] = curvature_at(self.scenario.road, float(x[X.S]))
        tau_cmd, tau_c, m_out = self.eps.apply(t, move, self.tau_d_meas, float(x[X.VX]))
        th_d, th_d_dot = drv.intent(t, x, tau_c, dt)
        arms = drv.arms(tau_c, dt)
        if arms is not None:  # the arms stiffen with the torque the driver feels
            self._pvec = self.plant.arm_vector(arms, self.kappa)
        push = drv.push()
        if push:
            # A push R enters the arms' impedance exactly as the offset R / k_dr of his
            # intended angle: k_dr (th_d + R / k_dr - th) = ... + R.
            k_dr = self._pvec[0]  # the arms' stiffness [Nm/rad] (Plant.arm_vector)
            th_d += push / k_dr
        x_next, tau_d, _ = self.plant.step(x, tau_c, th_d, th_d_dot, self._pvec)
        self.tau_d_meas = tau_d
        self.tau_last = tau_cmd
        ev_v = x[X.VX] * math.cos(x[X.EPSI]) - x[X.VY] * math.sin(x[X.EPSI])
        self.traffic.step(dt, x[X.S], x[X.EY], ev_v)
        self.x = x_next
        return StepResult(tau_cmd, tau_c, m_out.overridden, tau_d)

    def close(self) -> None:
        """Close an external traffic simulator (SUMO holds a process-wide simulation)."""
        close = getattr(self.traffic, "close", None)
        if close is not None:
            close()

    def final_lane(self) -> int:
        """The lane the EV's CoG is in now [-]."""
        return lane_of(self.scenario.road, float(self.x[X.EY]), float(self.x[X.S]))
