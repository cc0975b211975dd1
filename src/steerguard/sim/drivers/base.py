"""What the library's driver models share: the target path, perception, muscles and the
reactions to a felt corrective torque (docs/drivers.md, "The library").

Target path
    Keep-lane: the centre of his lane. Lane change: from ``start`` over ``duration`` the
    target moves one lane over along a minimum-jerk (quintic) profile,
    ``y(t) = sign w q(tau)``, ``q = 10 tau^3 - 15 tau^4 + 6 tau^5``,
    ``tau = (t - start) / duration`` clipped to [0, 1]: a smooth switch of the target
    path, so ``duration`` sets the lane change's length as it does for the paper's driver.

Reactions to a torque against the lane change (``tau_c`` of the sign opposite to the
lane change, felt above ``threshold`` while the manoeuvre runs)
    *abort*: ``reaction_time`` after he first felt it, his path returns from where it was
    then to the old lane's centre over ``return_time`` (the same quintic).
    *partial*: his lateral target is scaled by ``1 - a / partial_torque`` (at least 0),
    ``a`` the opposing torque above ``threshold`` that he felt ``reaction_time`` ago.
    *none*: no reaction; the torque only meets his arms' impedance.
    *resist*: ``reaction_time`` after he first felt it he pushes toward his lane change
    with ``resist_torque``, ramped over ``blend_time`` up while he feels it during the
    manoeuvre and down once he does not (:meth:`LibraryDriver.push`).

Perception and muscles
    He steers on the state he saw ``perception_delay`` ago, and his steering command
    reaches the intended wheel angle through a first-order lag of ``muscle_lag``; his arms
    are the impedance of (7) around that angle (docs/equations.md, section 9).
"""

from __future__ import annotations

import collections
import math
from abc import abstractmethod
from dataclasses import asdict

import numpy as np

from ...params import ArmImpedance, DriverParams, LibraryDriverParams, RoadParams
from ...road import lane_centre
from ...state import DriverReport, X
from ..driver import DriverModel

__all__ = ["LibraryDriver", "held_angle", "quintic", "record"]


def held_angle(x0: np.ndarray, tau_r0: float, arm: ArmImpedance) -> float:
    """The wheel angle [rad] his arms aim at to hold the car in its initial state ``x0``:
    the state's angle, less the aligning torque ``tau_r0`` [Nm] he does not compensate
    (through the arms' stiffness).

    Parameters
    ----------
    x0 : numpy.ndarray
        Initial state.
    tau_r0 : float
        Aligning torque at t = 0 [Nm].
    arm : ArmImpedance
        His relaxed arms.
    """
    return float(x0[X.THETA]) + (1.0 - arm.comp) * tau_r0 / arm.k


def record(scenario, cls: type) -> LibraryDriverParams:
    """The scenario's record of its driver model's keys, or ``cls()`` if it has none (a
    scenario built in code).

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    cls : type
        The model's record class.
    """
    rec = scenario.driver_model
    if rec is None:
        return cls()
    if not isinstance(rec, cls):
        raise TypeError(f"driver model {scenario.driver.model!r}: expected a "
                        f"{cls.__name__}, got {type(rec).__name__}")
    return rec


def quintic(tau: float) -> float:
    """Minimum-jerk blend from 0 to 1 over ``tau`` in [0, 1] (clipped outside) [-].

    Parameters
    ----------
    tau : float
        Normalised time [-].
    """
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


class LibraryDriver(DriverModel):
    """A library driver: target path, perception delay, muscle lag and reactions; a
    model supplies :meth:`command`, his wheel-angle command from what he perceives.

    Parameters
    ----------
    params : LibraryDriverParams
        His model's record (reaction, delays and the model's own keys).
    manoeuvre : DriverParams
        The shared ``[driver]`` keys: manoeuvre, direction, start, duration.
    road : RoadParams
        The road he sees (lane width, curvature).
    arm : ArmImpedance
        His relaxed arms.
    theta0 : float
        The wheel angle at t = 0 [rad] (steady cornering on a curve).
    """

    def __init__(self, params: LibraryDriverParams, manoeuvre: DriverParams,
                 road: RoadParams, arm: ArmImpedance, theta0: float) -> None:
        self.params, self.manoeuvre, self.road = params, manoeuvre, road
        self.relaxed_arm = arm
        self.theta0 = theta0
        self.sign = manoeuvre.sign if manoeuvre.maneuver == "lane-change" else 0
        self.reset()

    # ------------------------------------------------------------------ run state
    def reset(self) -> None:
        """Back to the start of a run."""
        self.t_felt: float | None = None
        self.t_abort: float | None = None
        self.t_resist: float | None = None
        self._y_abort = 0.0
        self.resist = 0.0
        self._seen: collections.deque | None = None
        self._felt_line: collections.deque | None = None
        self._scale = 1.0
        self._theta_d = self.theta0
        self._last: float | None = None

    # ------------------------------------------------------------------ the path
    @property
    def end(self) -> float:
        """End of the lane change [s]."""
        return self.manoeuvre.start + self.manoeuvre.duration

    def planned(self, t: float) -> float:
        """His original target e_y at time ``t`` [m] (no reaction).

        Parameters
        ----------
        t : float
            Time [s].
        """
        if self.sign == 0:
            return 0.0
        m = self.manoeuvre
        return self.sign * self.road.lane_width * quintic((t - m.start) / m.duration)

    def _offset(self, t: float) -> float:
        """His planned e_y at ``t`` [m] on the constant road (with his reaction)."""
        if self.t_abort is not None:
            return self._y_abort * (1.0 - quintic((t - self.t_abort)
                                                  / self.params.return_time))
        return self.planned(t) * self._scale

    def path(self, t: float, s: float = 0.0) -> float:
        """His target e_y at time ``t`` [m] as he plans it now (with his reaction).

        Parameters
        ----------
        t : float
            A time, usually ahead of now [s].
        s : float, optional
            The arc length [m] where he will be then; on a road profile the path runs
            between the lane centres there (his lane's and the target lane's; lanes that
            narrow or end included). Ignored on a constant road.
        """
        y = self._offset(t)
        if self.road.profile is None:
            return y
        c0 = lane_centre(self.road, 0, s)
        if self.sign == 0:
            return c0
        # The fraction of the lane change done, between the two lane centres at s.
        c1 = lane_centre(self.road, self.sign, s)
        return c0 + (c1 - c0) * y / (self.sign * self.road.lane_width)

    # ------------------------------------------------------------------ perception
    def perceive(self, x: np.ndarray, dt: float) -> np.ndarray:
        """The state as he perceives it now: ``perception_delay`` old.

        Parameters
        ----------
        x : numpy.ndarray
            The true state now.
        dt : float
            The fine step [s].
        """
        if self._seen is None:
            n = int(round(self.params.perception_delay / dt)) if dt > 0 else 0
            self._seen = collections.deque([x.copy()] * (n + 1), maxlen=n + 1)
        self._seen.append(x.copy())
        return self._seen[0]

    def opposing(self, t: float, tau_c: float) -> float:
        """The corrective torque against his lane change that he notices [Nm] (its part
        above ``threshold``; 0 outside the manoeuvre or for a keep-lane driver).

        Parameters
        ----------
        t : float
            Time [s].
        tau_c : float
            Corrective torque on the wheel [Nm].
        """
        m = self.manoeuvre
        if self.sign == 0 or t < m.start or t > self.end:
            return 0.0
        return max(-self.sign * tau_c - self.params.threshold, 0.0)

    def react(self, t: float, tau_c: float, dt: float) -> None:
        """Update his reaction to the torque ``tau_c`` [Nm] felt over the step from ``t``
        [s] of ``dt`` [s] (see the module docstring).

        Parameters
        ----------
        t, tau_c, dt : float
            Time [s], corrective torque [Nm], step [s].
        """
        p = self.params
        a = self.opposing(t, tau_c)
        if p.reaction == "none":
            return
        if p.reaction == "partial":
            if self._felt_line is None:
                n = int(round(p.reaction_time / dt)) if dt > 0 else 0
                self._felt_line = collections.deque([0.0] * (n + 1), maxlen=n + 1)
            self._felt_line.append(a)
            late = self._felt_line[0]
            if late > 0.0 and self.t_felt is None:
                self.t_felt = t
            self._scale = max(0.0, 1.0 - late / p.partial_torque)
            return
        if self.t_felt is None and a > 0.0:
            self.t_felt = t
        if self.t_felt is None or t < self.t_felt + p.reaction_time:
            return
        if p.reaction == "abort":
            if self.t_abort is None and t <= self.end:
                self.t_abort = t
                self._y_abort = self.planned(t)
            return
        # resist: ramp toward his lane change while he feels the torque in the manoeuvre
        if self.t_resist is None:
            self.t_resist = t
        step = p.resist_torque if p.blend_time <= 0 else p.resist_torque * dt / p.blend_time
        level = abs(self.resist) + (step if a > 0.0 else -step)
        self.resist = self.sign * min(max(level, 0.0), p.resist_torque)

    # ------------------------------------------------------------------ the protocol
    @abstractmethod
    def command(self, t: float, xp: np.ndarray, dt: float) -> float:
        """His wheel-angle command [rad] from the perceived state ``xp`` at ``t`` [s].

        Parameters
        ----------
        t : float
            Time [s].
        xp : numpy.ndarray
            The state as he perceives it (:meth:`perceive`).
        dt : float
            The fine step [s].
        """

    def intent(self, t: float, x: np.ndarray, tau_c: float, dt: float) -> tuple[float, float]:
        """Intended wheel angle [rad] and rate [rad/s] for the step from ``t`` (see
        :meth:`DriverModel.intent`).

        Parameters
        ----------
        t : float
            Time [s].
        x : numpy.ndarray
            The true state (he perceives it ``perception_delay`` late).
        tau_c : float
            Corrective torque he feels [Nm].
        dt : float
            The fine step [s].
        """
        xp = self.perceive(x, dt)
        self.react(t, tau_c, dt)
        cmd = self.command(t, xp, dt)
        lag = self.params.muscle_lag
        a = 1.0 if lag <= 0.0 else 1.0 - math.exp(-dt / lag)
        self._theta_d += a * (cmd - self._theta_d)
        rate = 0.0 if self._last is None else (self._theta_d - self._last) / dt
        self._last = self._theta_d
        return self._theta_d, rate

    def push(self) -> float:
        """A resisting driver's push toward his lane change [Nm] (0 until he resists)."""
        return self.resist

    def report(self) -> DriverReport:
        """When he felt, aborted and resisted, the lane he steers to at the end, arms."""
        w = self.road.lane_width
        return DriverReport(felt_s=self.t_felt, yield_s=self.t_abort, resist_s=self.t_resist,
                            target_lane=int(round(self._offset(math.inf) / w)),
                            arm=asdict(self.relaxed_arm))

    @staticmethod
    def lateral(xp: np.ndarray) -> tuple[float, float]:
        """e_y [m] and heading error e_psi [rad] of a (perceived) state."""
        return float(xp[X.EY]), float(xp[X.EPSI])
