"""Simulated drivers (docs/equations.md section 9): an intended wheel angle th_d(t) and the arms
that follow it as an impedance.

Intent
    *keep-lane*: a lane-keeping feedback on e_y and e_psi toward the centre of the target
    lane, plus the steady steering of the road's curvature (the driver knows his car).
    *lane-change*: from ``start`` for ``duration`` an open-loop one-period sine of the wheel
    angle (the inattentive driver of the paper), whose amplitude moves an unassisted car
    exactly one lane over (:func:`calibrate_amplitude`); then the lane keeping toward the
    new lane's centre, blended in over ``blend_time``.

Behaviour
    *compliant*: once the corrective torque he feels exceeds ``threshold``, after
    ``reaction_time`` he gives up the manoeuvre and blends (over ``blend_time``) into
    keeping the lane his car is in then. *stiff*: follows his intent to the end, with arms
    ``stiff_gain`` times stiffer and ``stiff_damping`` times more damped.
    *resisting* (``resist_torque`` > 0, either behaviour): once he has felt the corrective
    torque for ``reaction_time`` he pushes against it with ``resist_torque`` on top of his
    arms' impedance (ramped in and out over ``blend_time``, for as long as he feels more
    than ``threshold`` while his lane change runs; :attr:`Driver.resist`) and does not
    yield: he means to override the assistance.

The arms (docs/equations.md section 9) default to the complement of the plant's column in the
controller's model: J_dr = J_eq - J_s, b_dr = b_eq - b_s, k_dr = k_eq, so the plant is the
model (7) when th_d = 0. ``J``, ``b``, ``k`` set them directly (a driver population: the
plant's equivalent values are then J_s + J, b_s + b, k, away from the controller's model).

Lane keeping
    A second-order loop on e_y (:meth:`Driver.lane_keeping`) acting on what the driver
    *perceived*: e_y and its rate delayed by ``lk_delay`` and passed through a first-order
    neuromuscular lag ``lk_lag``. Human steering has an effective time delay of about
    0.1-0.3 s and a neuromuscular lag of about 0.1 s (McRuer and Jex 1967, "A review of
    quasi-linear pilot models", IEEE Trans. HFE-8; McRuer et al. 1977, "New results in
    driver steering control models", Human Factors 19): a driver does not answer a
    lateral motion of the car within the same 10 ms step, nor at several Hz. Without
    them (``lk_delay = lk_lag = 0``) the simulated driver reacts at once to the car's
    lateral velocity, which made him answer a 0.2 Nm identification probe coherently.
    Perception thresholds (``lk_threshold_ey``, ``lk_threshold_rate``, dead bands on the
    perceived e_y and e_y'): drivers leave small lateral errors alone and correct
    intermittently (Boer 1999, satisficing; Markkula et al. 2018, intermittent control);
    the values we use (2 cm, 2 cm/s) are ours, far below a lane's width and above the
    sub-centimetre motion a 0.2 Nm probe causes. All four default to 0 (the driver the
    paper case was reproduced with): with 0.2 s, 0.1 s, 2 cm, 2 cm/s the yielding driver
    recovers later and the paper case's EV enters the TV's box for 0.26 s (measured), so
    they are opt-in, used by the identification runs (docs/drivers.md).

Co-contraction
    Drivers stiffen their arms by co-contracting their muscles when they feel a torque on
    the wheel (Pick and Cole 2007, 2008; Abbink et al. 2011). With ``cocontraction`` c
    [1/Nm] > 0 the arms' stiffness is ``k (1 + c a)`` and their damping ``b sqrt(1 + c a)``
    (the damping ratio of the arms kept), where ``a`` [Nm] is the felt corrective torque
    ``|tau_c|`` through a first-order lag of ``cocontraction_time``; the inertia stays.
"""

from __future__ import annotations

import collections
import functools
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from ..params import (
    PERCEIVING,
    ArmImpedance,
    DriverParams,
    PlantParams,
    RoadParams,
    SteeringParams,
    VehicleParams,
)
from ..registry import load_entry, register_driver_name, register_driver_record
from ..road import curvature_at, lane_centre, lane_of
from ..scenario.schema import Scenario, ScenarioError
from ..state import DriverReport, X
from .plant import Plant

__all__ = ["DriverParams", "Driver", "PERCEIVING", "arm_impedance", "arms_for",
           "calibrate_amplitude"]


FACTORY_PARAMS = """scenario : Scenario
    The scenario; its ``[driver] model`` names the model built.
x0 : numpy.ndarray
    The EV's initial state.
tau_r0 : float
    Aligning torque at t = 0 [Nm] (his arms compensate it).
plant : Plant
    The plant he drives."""
"""The parameters every driver factory takes after the scenario (numpydoc entries)."""

def arms_for(J_eq: float, b_eq: float, k_eq: float,
             plant: PlantParams | None = None) -> dict[str, float]:
    """The ``[driver] J, b, k`` that give the plant these equivalent values of (7): the
    inverse of :func:`~steerguard.control.identification.equivalent_from_plant`
    (``J = J_eq - J_s``, ``b = b_eq - b_s``, ``k = k_eq``).

    Parameters
    ----------
    J_eq, b_eq, k_eq : float
        Equivalent inertia [kg m^2], damping [Nm s/rad], stiffness [Nm/rad].
    plant : PlantParams, optional
        The column they include (J_s [kg m^2], b_s [Nm s/rad]); None: the defaults.

    Returns
    -------
    dict
        ``{"J": [kg m^2], "b": [Nm s/rad], "k": [Nm/rad]}``.

    Raises
    ------
    ValueError
        If the column alone has more inertia or damping than asked for.
    """
    plant = PlantParams() if plant is None else plant
    J, b = J_eq - plant.J_s, b_eq - plant.b_s
    if not (J > 0.0 and b >= 0.0 and k_eq > 0.0):
        raise ValueError(f"arms_for: J_eq = {J_eq}, b_eq = {b_eq}, k_eq = {k_eq}: expected "
                         f"J_eq > J_s = {plant.J_s}, b_eq >= b_s = {plant.b_s}, k_eq > 0")
    return {"J": J, "b": b, "k": k_eq}


def arm_impedance(dp: DriverParams, steering: SteeringParams, pp: PlantParams) -> ArmImpedance:
    """The driver's (relaxed) arms: ``dp.J``, ``dp.b``, ``dp.k`` where set, else the complement
    of the plant's column in (7), stiffened for a stiff driver. Raises ``ValueError`` if the
    plant's column alone exceeds the model's J_eq/b_eq where the complement is needed.

    Parameters
    ----------
    dp : DriverParams
        The driver: explicit arms J [kg m^2], b [Nm s/rad], k [Nm/rad] where set, his
        behaviour (a stiff driver's gains) and aligning-torque compensation [-].
    steering : SteeringParams
        The model's equivalent column (7): J_eq [kg m^2], b_eq [Nm s/rad], k_eq [Nm/rad].
    pp : PlantParams
        The plant's own column: J_s [kg m^2], b_s [Nm s/rad].

    Returns
    -------
    ArmImpedance
    """
    if dp.J is not None and dp.b is not None and dp.k is not None:
        return ArmImpedance(k=dp.k, b=dp.b, J=dp.J, comp=dp.align_comp)
    if pp.J_s >= steering.J_eq and dp.J is None:
        raise ValueError(f"PlantParams.J_s = {pp.J_s}: expected less than "
                         f"SteeringParams.J_eq = {steering.J_eq} (the arms add the rest)")
    if pp.b_s > steering.b_eq and dp.b is None:
        raise ValueError(f"PlantParams.b_s = {pp.b_s}: expected at most "
                         f"SteeringParams.b_eq = {steering.b_eq}")
    k, b = steering.k_eq, steering.b_eq - pp.b_s
    if dp.behaviour == "stiff":
        k, b = k * dp.stiff_gain, b * dp.stiff_damping
    k = k if dp.k is None else dp.k
    b = b if dp.b is None else dp.b
    J = steering.J_eq - pp.J_s if dp.J is None else dp.J
    return ArmImpedance(k=k, b=b, J=J, comp=dp.align_comp)


def cocontract(relaxed: ArmImpedance, felt: float, tau_c: float, dt: float, gain: float,
               time_constant: float) -> tuple[float, ArmImpedance]:
    """Arms stiffened by co-contraction: the felt torque through a first-order lag (exact
    for a held input), stiffness times ``1 + gain felt``, damping times its square root.

    Parameters
    ----------
    relaxed : ArmImpedance
        The relaxed arms.
    felt : float
        The felt torque so far [Nm].
    tau_c : float
        Corrective torque felt over the last ``dt`` [Nm].
    dt : float
        The step [s].
    gain : float
        Co-contraction gain [1/Nm].
    time_constant : float
        Time constant of the felt torque's lag [s].

    Returns
    -------
    (felt, arms) : tuple
        The new felt torque [Nm] and the arms for the step from now.
    """
    felt += (1.0 - math.exp(-dt / time_constant)) * (abs(tau_c) - felt)
    f = 1.0 + gain * felt
    return felt, ArmImpedance(k=relaxed.k * f, b=relaxed.b * math.sqrt(f), J=relaxed.J,
                              comp=relaxed.comp)


def _dead_band(v: float, width: float) -> float:
    """``v`` less ``width`` toward zero, 0 within +-``width`` (continuous)."""
    return math.copysign(max(abs(v) - width, 0.0), v) if width > 0.0 else v


class DriverModel(ABC):
    """The declared driver protocol: what the world asks of a simulated driver at every
    fine step. A new driver model subclasses it and is registered with
    :func:`register_driver_model` under the name a scenario's ``[driver] model`` gives.

    Attributes
    ----------
    relaxed_arm : ArmImpedance
        His relaxed arms on the wheel (k_dr, b_dr, J_dr, comp); the world's column model
        starts with them.
    """

    relaxed_arm: ArmImpedance

    @abstractmethod
    def reset(self) -> None:
        """Back to the start of a run."""

    @abstractmethod
    def intent(self, t: float, x: np.ndarray, tau_c: float, dt: float) -> tuple[float, float]:
        """The wheel angle he steers toward and its rate, for the step from ``t``.

        Parameters
        ----------
        t : float
            Time [s].
        x : numpy.ndarray
            The true augmented state (what he perceives of it is his business).
        tau_c : float
            Corrective torque he feels on the wheel over this step [Nm].
        dt : float
            The fine step [s].

        Returns
        -------
        (theta_d, theta_d_dot) : tuple of float
            Intended wheel angle [rad] and rate [rad/s]; the arms act around them.
        """

    def arms(self, tau_c: float, dt: float) -> ArmImpedance | None:
        """His arms for the step from now if they changed (co-contraction), else None.

        Parameters
        ----------
        tau_c : float
            Corrective torque felt over the last ``dt`` [Nm].
        dt : float
            The fine step [s].
        """
        return None

    def push(self) -> float:
        """Torque he adds against the assistance, on top of his arms' impedance [Nm]."""
        return 0.0

    def report(self) -> DriverReport:
        """What he did in the run (read once, after it)."""
        return DriverReport(arm=asdict(self.relaxed_arm))


class Driver(DriverModel):
    """One simulated driver, stepped at the plant's fine step.

    Parameters
    ----------
    params : DriverParams
        What he intends (manoeuvre, timing [s]) and how he reacts.
    vehicle : VehicleParams
        The car he drives (mass, axle distances, cornering stiffnesses: his lane-keeping
        gains).
    steering : SteeringParams
        Its steering ratio i_s [-] (his lane-keeping gains).
    road : RoadParams
        Lane width [m].
    speed : float
        The speed he holds [m/s].
    theta_ff : float
        Wheel angle [rad] that holds the car on the road's curvature.
    amplitude : float
        Amplitude of the lane-change sine [rad] (already calibrated).
    arm : ArmImpedance, optional
        His relaxed arms, for co-contraction (:meth:`arm`); None: no co-contraction.
    """

    def __init__(self, params: DriverParams, vehicle: VehicleParams, steering: SteeringParams,
                 road: RoadParams, speed: float, theta_ff: float, amplitude: float,
                 arm: ArmImpedance | None = None) -> None:
        self.params, self.road = params, road
        self.relaxed_arm = arm
        self.amplitude = amplitude
        self.theta_ff = self._ff0 = theta_ff
        L = vehicle.lf + vehicle.lr
        # Understeer gradient [rad s^2/m] for two tyres per axle; the lateral acceleration
        # per wheel angle is vx^2 / ((L + K vx^2) i_s).
        K = vehicle.m / L * (vehicle.lr / (2 * vehicle.Cf) - vehicle.lf / (2 * vehicle.Cr))
        self._g = steering.ratio * (L + K * speed**2) / max(speed, 0.1) ** 2
        # On a road profile he adds the steady wheel angle of the curvature where he is,
        # i_s (L + K vx^2) d kappa, to the hold of the start (the driver knows his car).
        self._ff_slope = steering.ratio * (L + K * speed**2)
        self._kappa0 = curvature_at(road, 0.0)
        self._s = 0.0
        self._w2 = params.lk_bandwidth**2
        self._2zw = 2.0 * params.lk_damping * params.lk_bandwidth
        self.reset()

    def reset(self) -> None:
        """Back to the start of a run."""
        p = self.params
        self.target_lane = 0
        self.t_felt: float | None = None
        self.t_yield: float | None = None
        self.t_resist: float | None = None
        self.resist = 0.0
        """Torque he adds to his arms' impedance, against the assistance [Nm]."""
        self._resist_sign = 0.0
        self.blend_from: float | None = None if p.maneuver == "lane-change" else -math.inf
        self._last = None
        self._felt = 0.0
        self.max_stiffness = None if self.relaxed_arm is None else self.relaxed_arm.k
        self._seen: collections.deque | None = None  # (e_y, e_y') he saw, oldest first
        self._perceived: np.ndarray | None = None  # the same through the lag

    def arms(self, tau_c: float, dt: float) -> ArmImpedance | None:
        """His co-contracted arms (:meth:`arm`) when co-contraction is on, else None (see
        :meth:`DriverModel.arms`)."""
        return self.arm(tau_c, dt) if self.cocontracts else None

    def push(self) -> float:
        """A resisting driver's push against the assistance [Nm] (0 until he resists)."""
        return self.resist

    def report(self) -> DriverReport:
        """Amplitude, when he felt, yielded and resisted, target lane, arms."""
        return DriverReport(
            amplitude_rad=self.amplitude, felt_s=self.t_felt, yield_s=self.t_yield,
            resist_s=self.t_resist, target_lane=self.target_lane,
            arm=None if self.relaxed_arm is None else asdict(self.relaxed_arm),
            max_arm_stiffness=self.max_stiffness)

    @property
    def cocontracts(self) -> bool:
        """Whether the arms change with the felt torque (co-contraction on, arms known)."""
        return self.relaxed_arm is not None and self.params.cocontraction > 0.0

    def arm(self, tau_c: float, dt: float) -> ArmImpedance:
        """The arms for the step from now, having felt ``tau_c`` [Nm] over the last ``dt``
        [s] (see "Co-contraction" in the module docstring).

        Parameters
        ----------
        tau_c : float
            Corrective torque on the wheel [Nm].
        dt : float
            Step [s].

        Returns
        -------
        ArmImpedance
            The co-contracted arms (stiffness and damping raised with the felt torque).
        """
        base = self.relaxed_arm
        if base is None:
            raise ValueError("Driver.arm: the driver was built without arm=")
        p = self.params
        self._felt, arm = cocontract(base, self._felt, tau_c, dt, p.cocontraction,
                                     p.cocontraction_time)
        self.max_stiffness = max(self.max_stiffness or arm.k, arm.k)
        return arm

    def lane_keeping(self, x: np.ndarray, lane: int) -> float:
        """Wheel angle [rad] that steers toward the centre of ``lane``: a second-order loop
        on e_y (natural frequency lk_bandwidth, damping lk_damping).

        Parameters
        ----------
        x : ndarray
            Augmented state zeta (layout :class:`~steerguard.state.X`, SI units); uses
            e_y [m], v_x, v_y [m/s], e_psi [rad].
        lane : int
            Target lane, relative to the starting lane (+1 left, -1 right) [-].

        Returns
        -------
        float
            Wheel angle [rad].
        """
        e = x[X.EY] - lane_centre(self.road, lane, float(x[X.S]))
        e_dot = x[X.VX] * math.sin(x[X.EPSI]) + x[X.VY] * math.cos(x[X.EPSI])  # (1e)
        return self.theta_ff - self._g * (self._w2 * e + self._2zw * e_dot)

    def _perceive(self, x: np.ndarray, dt: float) -> np.ndarray:
        """``[e_y, e_y']`` [m, m/s] as the driver perceives them now: ``lk_delay`` old,
        through the ``lk_lag`` lag (see "Lane keeping" in the module docstring)."""
        p = self.params
        now = np.array([x[X.EY], x[X.VX] * math.sin(x[X.EPSI])
                        + x[X.VY] * math.cos(x[X.EPSI])])  # (1e)
        if self._seen is None:
            n = int(round(p.lk_delay / dt)) if dt > 0 else 0
            self._seen = collections.deque([now] * (n + 1), maxlen=n + 1)
            self._perceived = now
        self._seen.append(now)
        seen = self._seen[0]
        a = 1.0 if p.lk_lag <= 0.0 else 1.0 - math.exp(-dt / p.lk_lag)
        self._perceived = self._perceived + a * (seen - self._perceived)
        return self._perceived

    def _lane_keeping_perceived(self, lane: int) -> float:
        """:meth:`lane_keeping` on the perceived e_y and e_y' [rad]."""
        p = self.params
        e = _dead_band(self._perceived[0] - lane_centre(self.road, lane, self._s),
                       p.lk_threshold_ey)
        e_dot = _dead_band(self._perceived[1], p.lk_threshold_rate)
        return self.theta_ff - self._g * (self._w2 * e + self._2zw * e_dot)

    def sine(self, t: float) -> float:
        """The open-loop lane-change intent at time ``t`` [s], added to theta_ff [rad].

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
            Wheel angle [rad]; 0 outside the manoeuvre or without a lane change.
        """
        p = self.params
        tau = t - p.start
        if p.maneuver != "lane-change" or tau < 0.0 or tau > p.duration:
            return 0.0
        return p.sign * self.amplitude * math.sin(2.0 * math.pi * tau / p.duration)

    def intent(self, t: float, x: np.ndarray, tau_c: float, dt: float) -> tuple[float, float]:
        """Intended wheel angle th_d [rad] and its rate [rad/s] for the step from ``t`` [s].

        Parameters
        ----------
        t : float
            Time [s].
        x : ndarray
            The car's true augmented state; he perceives it late and lagged.
        tau_c : float
            Corrective torque he feels on the wheel [Nm].
        dt : float
            Step [s] (for the rate, a backward difference).

        Returns
        -------
        (theta_d, theta_d_dot) : tuple of float
            Intended wheel angle [rad] and rate [rad/s].
        """
        p = self.params
        self._perceive(x, dt)  # every step: what he sees now, he acts on after the delay
        if self.road.profile is not None:  # the lane and the curvature where he is
            self._s = float(x[X.S])
            self.theta_ff = self._ff0 + self._ff_slope * (
                curvature_at(self.road, self._s) - self._kappa0)
        if p.resist_torque > 0.0:
            self._resist(t, tau_c, dt)
        if p.maneuver == "lane-change" and self.blend_from is None:
            end = p.start + p.duration
            if p.behaviour == "compliant" and p.resist_torque == 0.0 and t >= p.start:
                if self.t_felt is None and abs(tau_c) > p.threshold:
                    self.t_felt = t
                if self.t_felt is not None and t >= self.t_felt + p.reaction_time:
                    # Gives up: keeps the lane his car is in now.
                    self.t_yield = t
                    self.target_lane = lane_of(self.road, x[X.EY], float(x[X.S]))
                    self.blend_from = t
            if self.blend_from is None and t >= end:
                self.target_lane = p.sign
                self.blend_from = end
        if self.blend_from is None:  # manoeuvre not started or running
            th_d = self.theta_ff + self.sine(t)
            if t < p.start:
                th_d = self._lane_keeping_perceived(0)
        else:
            w = 1.0 if p.blend_time <= 0 else min(1.0, (t - self.blend_from) / p.blend_time)
            th_lk = self._lane_keeping_perceived(self.target_lane)
            th_d = th_lk if w >= 1.0 else w * th_lk + (1 - w) * (self.theta_ff + self.sine(t))
        rate = 0.0 if self._last is None else (th_d - self._last) / dt
        self._last = th_d
        return th_d, rate

    def _resist(self, t: float, tau_c: float, dt: float) -> None:
        """Update :attr:`resist`: against the assistance he first felt, after the reaction
        time, ramped by resist_torque / blend_time per second up while he feels more than
        ``threshold`` during his manoeuvre, and down once he does not."""
        p = self.params
        # He fights the assistance for his manoeuvre; once it is over he is an ordinary
        # lane-keeping driver again (else he would push against a torque that now helps
        # him keep his new lane).
        felt = abs(tau_c) > p.threshold and (p.maneuver != "lane-change"
                                             or t <= p.start + p.duration)
        if self.t_felt is None and felt:
            self.t_felt = t
            self._resist_sign = -math.copysign(1.0, tau_c)
        if self.t_felt is None or t < self.t_felt + p.reaction_time:
            return
        if self.t_resist is None:
            self.t_resist = t
        step = p.resist_torque if p.blend_time <= 0 else p.resist_torque * dt / p.blend_time
        level = abs(self.resist) + (step if felt else -step)
        self.resist = self._resist_sign * min(max(level, 0.0), p.resist_torque)


@functools.lru_cache(maxsize=128)
def calibrate_amplitude(params: DriverParams, vehicle: VehicleParams, steering: SteeringParams,
                        plant: PlantParams, road: RoadParams, speed: float) -> float:
    """Amplitude [rad] of the lane-change sine that moves an unassisted car (no corrective
    torque, the driver's own arms) exactly one lane over by the end of the manoeuvre.

    A few secant steps on the plant itself (e_y at the end is nearly linear in the
    amplitude); cached per set of parameters. On a curved road the car starts in steady
    cornering.
    """
    pl = Plant(vehicle, steering, plant)
    kappa0 = curvature_at(road, 0.0)
    x0, tau_r = pl.steady_state(speed, kappa0)
    arm = arm_impedance(params, steering, plant)
    theta_ff = x0[X.THETA] + (1.0 - arm.comp) * tau_r / arm.k
    pv = pl.arm_vector(arm, kappa0)
    n = int(round(params.duration / plant.dt))
    target = params.sign * road.lane_width
    profiled = road.profile is not None
    if profiled:  # where the manoeuvre happens on the road: from s at its start
        x0 = x0.copy()
        x0[X.S] = params.start * speed

    def ey_end(a: float) -> float:
        d = Driver(params, vehicle, steering, road, speed, theta_ff, a)
        x = x0.copy()
        for k in range(n):
            if profiled:
                pv[4] = curvature_at(road, float(x[X.S]))
            th_d, rate = d.intent(params.start + k * plant.dt, x, 0.0, plant.dt)
            x = pl.step(x, 0.0, th_d, rate, pv)[0]
        if profiled:  # one lane over: the centre of the neighbouring lane there
            return float(x[X.EY]) - float(lane_centre(road, params.sign, float(x[X.S]))) + target
        return float(x[X.EY])

    # Kinematic first guess: e_y(T) = vx^2 A T^2 / (2 pi L i_s).
    L = vehicle.lf + vehicle.lr
    a0 = abs(target) * 2 * math.pi * L * steering.ratio / (speed**2 * params.duration**2)
    a1 = 1.2 * a0
    f0, f1 = ey_end(a0) - target, ey_end(a1) - target
    for _ in range(6):
        if abs(f1) < 1e-4 or f1 == f0:
            break
        a0, a1, f0 = a1, a1 - f1 * (a1 - a0) / (f1 - f0), f1
        f1 = ey_end(a1) - target
    if not (math.isfinite(a1) and 0 < a1 < 3):
        # A ScenarioError (a ValueError): the scenario asks for what no wheel can do.
        raise ScenarioError(f"driver.duration = {params.duration!r}: cannot calibrate a "
                            f"lane change at {speed} m/s over {params.duration} s (amplitude "
                            f"{a1:.4g} rad, expected below 3 rad); expected a longer "
                            "driver.duration, or set driver.amplitude")
    return float(a1)


DriverFactory = Callable[["Scenario", np.ndarray, float, Plant], DriverModel]
"""``factory(scenario, x0, tau_r0, plant) -> DriverModel``: a driver for ``scenario``, whose
car starts in state ``x0`` with the aligning torque ``tau_r0`` [Nm] on the column, driven
on ``plant``."""


def relaxed_hold(scenario: Scenario, x0: np.ndarray, tau_r0: float):
    """The driver's relaxed arms, and the wheel angle they hold [rad]: where the car
    follows the road, less the aligning torque he does not compensate.

    Parameters
    ----------
    scenario : Scenario
        Its driver, column and plant give the arms.
    x0 : numpy.ndarray
        The EV's initial state (its wheel angle).
    tau_r0 : float
        The aligning torque at t = 0 [Nm].
    """
    arm = arm_impedance(scenario.driver, scenario.steering, scenario.plant)
    return arm, x0[X.THETA] + (1.0 - arm.comp) * tau_r0 / arm.k


def _paper_driver(scenario: Scenario, x0: np.ndarray, tau_r0: float,
                  plant: Plant) -> Driver:
    """The reproduction's driver (:class:`Driver`) from ``scenario.driver``."""
    sc = scenario
    arm, theta_ff = relaxed_hold(sc, x0, tau_r0)
    amp = sc.driver.amplitude
    if amp is None:
        try:
            amp = (calibrate_amplitude(sc.driver, sc.vehicle, sc.steering, sc.plant, sc.road,
                                       sc.ego_speed)
                   if sc.driver.maneuver == "lane-change" else 0.0)
        except ScenarioError as e:
            raise ScenarioError(f"{sc.source or sc.name}: {e}") from None
    return Driver(sc.driver, sc.vehicle, sc.steering, sc.road, sc.ego_speed, theta_ff, amp,
                  arm=arm)


_DRIVER_MODELS: dict[str, DriverFactory | str] = {
    "paper": _paper_driver,
    # The library (sim/drivers/, docs/drivers.md): imported when first built.
    "two-point": "steerguard.sim.drivers.two_point:build",
    "preview": "steerguard.sim.drivers.preview:build",
    "neuromuscular": "steerguard.sim.drivers.neuromuscular:build",
    # The steering robot of protocol tests, chosen by a scenario's [robot] table.
    "robot": "steerguard.sim.robot:build",
}


def register_driver_model(name: str, factory: DriverFactory, params: type | None = None) -> None:
    """Make ``name`` a driver model for ``[driver] model = name``.

    Parameters
    ----------
    name : str
        The model's name; must not be taken.
    factory : callable
        ``factory(scenario, x0, tau_r0, plant) -> DriverModel`` (see
        :data:`DriverFactory`).
    params : type, optional
        The frozen record of the model's own ``[driver]`` keys (the factory finds it as
        ``scenario.driver_model``); None: the model takes only the shared keys.
    """
    if not isinstance(name, str) or not name or name in _DRIVER_MODELS:
        raise ValueError(f"register_driver_model: name = {name!r}: expected a new name")
    if params is not None:
        register_driver_record(name, params)
    register_driver_name(name)
    _DRIVER_MODELS[name] = factory


def driver_models() -> tuple[str, ...]:
    """The registered driver models' names."""
    return tuple(_DRIVER_MODELS)


def build_driver(scenario: Scenario, x0: np.ndarray, tau_r0: float,
                 plant: Plant) -> DriverModel:
    """The driver of ``scenario``: its ``[driver] model`` built by its factory.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    x0 : numpy.ndarray
        The EV's initial augmented state.
    tau_r0 : float
        The aligning torque on the column at t = 0 [Nm].
    plant : Plant
        The plant he drives.

    Raises
    ------
    ScenarioError
        If the model is not registered.
    """
    # A [robot] table makes the steering robot the driver (a protocol test's input).
    name = "robot" if scenario.robot is not None else scenario.driver.model
    if name not in _DRIVER_MODELS:
        raise ScenarioError(f"{scenario.source or '<scenario>'}: driver.model = {name!r}: "
                            f"expected one of {', '.join(_DRIVER_MODELS)}")
    factory = _DRIVER_MODELS[name] = load_entry(_DRIVER_MODELS[name])
    return factory(scenario, x0, tau_r0, plant)
