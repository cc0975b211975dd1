"""A steering robot as a driver model: a prescribed wheel-angle profile that drifts the car
into the next lane at a set lateral velocity, with no reaction to the corrective torque.

Consumer tests of lane support (Euro NCAP's LSS protocol) drive the vehicle under test
with a steering robot along prescribed curves that give set lateral velocities toward the
line. This module gives that input to the simulator. The profile, from ``start`` on
(``tau = t - start``, ``T_r = ramp_time``, ``T_d`` the drift time)::

    th_ref(tau) = theta_ff + sign A p(tau / T_r)                     0 <= tau < T_r
                = theta_ff                                           T_r <= tau < T_r + T_d
                = theta_ff - sign A p((tau - T_r - T_d) / T_r)       the next T_r
                = theta_ff                                           afterwards

with ``p = 1`` (shape "arc": a constant wheel angle, the constant-radius curve of a
lane-departure test path) or ``p(u) = sin(pi u)`` ("half-sine"): a pulse that turns the
car to the heading of ``lateral_velocity``, a straight drift at that heading, and the
opposite pulse that turns it back, one lane over. From ``release_time`` on (if set) the
robot has ended its closed-loop path: its hands stay passive on the wheel, the reference
frozen at its value then.
:func:`calibrate_robot` sets ``A`` [rad] so that the unassisted car drifts at
``lateral_velocity`` and ``T_d`` so that it ends the profile one lane over, on the plant
itself (with the arms the robot is driven with), as
:func:`~steerguard.sim.driver.calibrate_amplitude` does for the sine lane change.

The robot is :class:`RobotDriver`, a :class:`~steerguard.sim.driver.Driver` whose
lane-change intent is this profile instead of the one-period sine; its ``[driver]``
settings decide the rest. The non-reacting robot is a ``behaviour = "stiff"`` driver with
arms set explicitly (``J``, ``b``, ``k``): it never yields and keeps following its profile
whatever torque it feels (its arms are the compliance of its position servo). The same
profile with a ``compliant`` driver gives a driver who drifts the same way and reacts to
the torque as the library's driver does.

Without ``release_time`` the robot keeps its reference profile whatever the assistance
does; with it, it behaves as a test robot that releases the path shortly before the
intervention and leaves passive hands on the wheel.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from ..params import (
    DriverParams,
    PlantParams,
    RoadParams,
    RobotParams,
    SteeringParams,
    VehicleParams,
)
from ..state import X
from .driver import Driver, arm_impedance, relaxed_hold
from .plant import Plant

__all__ = ["RobotParams", "RobotDriver", "RobotProfile", "calibrate_robot", "robot_driver_params",
           "robot_driver"]


@dataclass(frozen=True)
class RobotProfile:
    """A calibrated profile: what :class:`RobotDriver` steers."""

    amplitude: float
    """Amplitude A of the pulses [rad] of wheel angle."""
    drift_time: float
    """Drift time T_d between the pulses [s]."""
    ramp_time: float
    """Duration T_r of each pulse [s]."""
    shape: str
    """Pulse shape, "arc" or "half-sine"."""
    line_time: float
    """Time from the profile's start until the unassisted car's CoG is on the lane line
    [s] (half its body in the next lane)."""
    contact_time: float = math.nan
    """Time from the profile's start until the unassisted car's body reaches a car of its
    width at the next lane's centre [s] (CoG at lane_width - width)."""

    @property
    def duration(self) -> float:
        """Length of the whole profile [s]."""
        return 2.0 * self.ramp_time + self.drift_time

    def offset(self, tau: float) -> float:
        """Wheel-angle offset [rad] (for a left drift; times the sign for a right one).

        Parameters
        ----------
        tau : time since the profile's start [s]
        """
        T, Td = self.ramp_time, self.drift_time
        if tau < 0.0:
            return 0.0
        if tau < T:
            return self.amplitude * self._pulse(tau / T)
        if tau < T + Td:
            return 0.0
        if tau < 2 * T + Td:
            return -self.amplitude * self._pulse((tau - T - Td) / T)
        return 0.0

    def _pulse(self, u: float) -> float:
        return 1.0 if self.shape == "arc" else math.sin(math.pi * u)


class RobotDriver(Driver):
    """A :class:`~steerguard.sim.driver.Driver` whose lane-change intent is a
    :class:`RobotProfile`; everything else (arms, yielding or not, lane keeping before the
    start and after the end) is the base class's, set by the ``[driver]`` parameters
    (whose ``duration`` must be the profile's, see :func:`robot_driver_params`).

    Parameters
    ----------
    params, vehicle, steering, road, speed, theta_ff, arm : as for ``Driver``
    profile : the calibrated profile
    release_time : time the robot releases its path [s] (None: never)
    """

    def __init__(self, params: DriverParams, vehicle: VehicleParams, steering: SteeringParams,
                 road: RoadParams, speed: float, theta_ff: float, profile: RobotProfile,
                 arm=None, release_time: float | None = None) -> None:
        self.profile = profile
        self.release_time = release_time
        super().__init__(params, vehicle, steering, road, speed, theta_ff, profile.amplitude,
                         arm=arm)

    def intent(self, t: float, x: np.ndarray, tau_c: float, dt: float) -> tuple[float, float]:
        """The base class's intent until the robot's release time, then the reference wheel
        angle frozen at its value then, with no rate (passive hands) [rad, rad/s].

        Parameters
        ----------
        t : time [s]
        x : the car's state
        tau_c : corrective torque felt [Nm]
        dt : step [s]
        """
        rel = self.release_time
        if rel is not None and t >= rel:
            if self._held is None:  # the reference at the release, then held
                self._held = super().intent(t, x, tau_c, dt)[0]
            return self._held, 0.0
        return super().intent(t, x, tau_c, dt)

    def reset(self) -> None:
        """Back to the start of a run."""
        super().reset()
        self._held: float | None = None

    def sine(self, t: float) -> float:
        """The robot's profile offset at time ``t`` [s], added to theta_ff [rad] (the name
        is the base class's hook for the lane-change intent)."""
        p = self.params
        if p.maneuver != "lane-change":
            return 0.0
        return p.sign * self.profile.offset(t - p.start)


def robot_driver_params(dp: DriverParams, profile: RobotProfile) -> DriverParams:
    """``dp`` as a lane change whose duration is the profile's [s].

    Parameters
    ----------
    dp : the ``[driver]`` parameters (direction, start, behaviour, arms)
    profile : the calibrated profile
    """
    return replace(dp, maneuver="lane-change", duration=profile.duration)


def _lateral_rate(x: np.ndarray) -> float:
    return float(x[X.VX] * math.sin(x[X.EPSI]) + x[X.VY] * math.cos(x[X.EPSI]))  # (1e)


@functools.lru_cache(maxsize=256)
def calibrate_robot(robot: RobotParams, dp: DriverParams, vehicle: VehicleParams,
                    steering: SteeringParams, plant: PlantParams, road: RoadParams,
                    speed: float) -> RobotProfile:
    """The profile for ``robot`` on this car at ``speed`` [m/s]: the amplitude [rad] that
    gives the unassisted car the lateral velocity ``robot.lateral_velocity`` [m/s]
    ``settle_time`` after the first pulse, and the drift time [s] that ends the profile one
    lane over. Secant steps on the plant, driven with ``dp``'s arms and no corrective
    torque (straight road: the protocol's tests are on straight lanes).

    Parameters
    ----------
    robot : the robot's path
    dp : the ``[driver]`` parameters (their arms drive the plant)
    vehicle, steering, plant, road : the car, its column and the road
    speed : the car's speed [m/s]

    Raises
    ------
    ValueError
        If the road is curved, or no amplitude below 3 rad gives the lateral velocity.
    """
    if road.curvature != 0.0:
        raise ValueError(f"RobotParams: the steering robot's profile is for a straight road "
                         f"(road.curvature = {road.curvature} 1/m)")
    if road.profile is not None and any(road.profile.kappa):
        raise ValueError("RobotParams: the steering robot's profile is for a straight road "
                         "(road.profile.kappa is not 0)")
    pl = Plant(vehicle, steering, plant)
    x0, _ = pl.steady_state(speed, 0.0)
    arm = arm_impedance(dp, steering, plant)
    pv = pl.arm_vector(arm, 0.0)
    dt = plant.dt
    T = robot.ramp_time

    def run(a: float, drift: float, until: float) -> tuple[np.ndarray, np.ndarray]:
        prof = RobotProfile(a, drift, T, robot.shape, 0.0)
        x = x0.copy()
        n = int(round(until / dt))
        ey, rate = np.empty(n + 1), np.empty(n + 1)
        last = 0.0
        for k in range(n):
            ey[k], rate[k] = x[X.EY], _lateral_rate(x)
            th = prof.offset(k * dt)
            x = pl.step(x, 0.0, th, (th - last) / dt, pv)[0]
            last = th
        ey[n], rate[n] = x[X.EY], _lateral_rate(x)
        return ey, rate

    k_meas = int(round((T + robot.settle_time) / dt))

    def v_lat(a: float) -> float:
        return float(run(a, 1e9, T + robot.settle_time)[1][k_meas])

    # Kinematic first guess: heading psi = v_lat / v from a pulse of mean curvature
    # m A / (L i_s) over v T metres (m = 1 for an arc, 2/pi for a half-sine).
    L = vehicle.lf + vehicle.lr
    mean = 1.0 if robot.shape == "arc" else 2.0 / math.pi
    a0 = robot.lateral_velocity / speed * L * steering.ratio / (mean * speed * T)
    a1 = 1.3 * a0
    f0, f1 = v_lat(a0) - robot.lateral_velocity, v_lat(a1) - robot.lateral_velocity
    for _ in range(6):
        if abs(f1) < 1e-4 or f1 == f0:
            break
        a0, a1, f0 = a1, a1 - f1 * (a1 - a0) / (f1 - f0), f1
        f1 = v_lat(a1) - robot.lateral_velocity
    if not (math.isfinite(a1) and 0.0 < a1 < 3.0):
        raise ValueError(f"RobotParams.lateral_velocity = {robot.lateral_velocity}: no "
                         f"wheel-angle pulse below 3 rad gives it at {speed} m/s")
    # Drift time: e_y at the end is e_y(drift = 0) plus the drift at v_lat (nearly exact).
    ey0 = run(a1, 0.0, 2 * T + 3.0)[0]
    drift = max(0.0, (road.lane_width - float(ey0[-1])) / robot.lateral_velocity)
    ey, _ = run(a1, drift, 2 * T + drift + 1.0)
    def first(level: float) -> float:
        above = np.flatnonzero(ey >= level)
        return float(above[0] * dt) if above.size else math.nan

    return RobotProfile(float(a1), float(drift), T, robot.shape,
                        first(0.5 * road.lane_width),
                        first(road.lane_width - vehicle.width))


def build(scenario, x0: np.ndarray, tau_r0: float, plant) -> RobotDriver:
    """The steering robot of a scenario with a ``[robot]`` table (a
    :data:`~steerguard.sim.driver.DriverFactory`).

    Parameters
    ----------
    scenario : Scenario
        With ``robot`` set.
    x0 : numpy.ndarray
        The EV's initial state.
    tau_r0 : float
        Aligning torque at t = 0 [Nm].
    plant : Plant
        The plant (unused: the profile is calibrated on the scenario's own).
    """
    arm, theta_ff = relaxed_hold(scenario, x0, tau_r0)
    return robot_driver(scenario, theta_ff, arm)


def robot_driver(scenario, theta_ff: float, arm) -> RobotDriver:
    """The :class:`RobotDriver` of a scenario with a ``[robot]`` table: its profile
    calibrated for the scenario's car, road and speed, driven with the ``[driver]``
    settings (as a lane change of the profile's duration).

    Parameters
    ----------
    scenario : steerguard.scenario.Scenario with ``robot`` set
    theta_ff : wheel angle that holds the car on the road [rad]
    arm : the driver's relaxed arms (:func:`~steerguard.sim.driver.arm_impedance`)
    """
    sc = scenario
    profile = calibrate_robot(replace(sc.robot, release_time=None), sc.driver, sc.vehicle,
                              sc.steering, sc.plant, sc.road, sc.ego_speed)
    dp = robot_driver_params(sc.driver, profile)
    return RobotDriver(dp, sc.vehicle, sc.steering, sc.road, sc.ego_speed, theta_ff, profile,
                       arm=arm, release_time=sc.robot.release_time)
