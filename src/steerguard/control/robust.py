"""The torque MPC that chooses between abort and finish (the ``rti-branch`` kind; the
recommended preset ``rti-robust`` runs it with the intent-aware prediction).

The paper's bounds (10) admit one way out of a conflict: back into the home lane. When the
driver is already well into his lane change and could finish it ahead of the TV's safety
box (9), pushing him back turns him into the box instead (a sweep's ``induced`` class).
:class:`BranchingMPC` therefore has two branches of bounds at every solve:

- *abort*: the bounds (10) of :func:`~.constraints.lateral_bounds`;
- *finish*: the target lane's bounds ahead of its TVs, available once the EV's CoG is at
  least ``finish_offset`` from its home lane's centre toward a neighbouring lane and
  :func:`~.constraints.finish_clear` holds: with the TVs of that lane following the EV
  (IDM (8a) with the EV as leader), the EV stays ahead of every box (9) over
  ``finish_horizon`` and no TV brakes harder than ``finish_brake``. Its bounds are (10)
  without that lane's TVs (the EV may use both lanes).

The finish branch's feasible set contains the abort branch's, so its optimal cost (13a)
is never higher: the rule "the feasible branch with the lower cost" takes the finish
branch whenever it is safe, and solves one OCP per step (no second QP).

Once the abort branch acts, it is *held* (``hold``): the bound on the conflict's side is the
home lane's centre at every step of the horizon, instead of the lane line where a box
covers the EV, until the conflict is over. The least-torque plan of (10) stops the EV at
the line; a driver who yields in proportion to the torque he feels then keeps part of his
lane change, and as the torque fades his target returns. The hold ends when finishing into
the conflict's lane would be clear (:func:`~.constraints.finish_check`: no box covers the
EV, its TVs following by the IDM (8a) as hard as it brakes), when the EV's home lane
changes, when the assistance is switched off or a fallback acts, and, for the rest of the
conflict, when the driver steers with the push by more than ``hold_abort`` (he gave up:
the least torque suffices). The monitor's override rule is unchanged.

The prediction is the controller's own (``prediction = "intent"``: the driver's estimated
torque carried over the horizon with no reaction to the torque, the worst case of the
reactions abort, partial and none).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..params import IdentificationParams, IntentParams, SteeringParams
from ..road import has_lane, lane_centre, lane_of
from ..state import Command, Observation, X
from .adaptation import W_MAX, Adaptation, make_adaptation
from .constraints import Bounds, finish_check, lateral_bounds
from .mpc import TorqueMPC

__all__ = ["BranchingMPC", "HoldingAdaptation", "rti_branch", "FINISH_OFFSET",
           "FINISH_HORIZON", "FINISH_BRAKE", "HOLD_ABORT", "HOLD_TIME", "W_MARGIN",
           "ACTING_NM"]

FINISH_OFFSET = 1.0
"""CoG offset from the home lane's centre from which the finish branch is considered [m]
(the body of a 1.86 m car crosses the line of a 3.4 m lane at 0.77 m)."""
FINISH_HORIZON = 3.0
"""Horizon of the finish branch's check against the TVs' boxes [s]."""
FINISH_BRAKE = 2.0
"""Largest deceleration a TV may need to follow the finishing EV [m/s^2] (our assumption:
firm but ordinary braking, above the IDM's comfortable 1.15 m/s^2)."""


HOLD_ABORT = 0.5
"""Driver torque with the held push (away from the conflict) that ends the hold [Nm]: he
steers back himself."""

HOLD_TIME = 1.5
"""How long the robust prediction holds the driver's largest recent torque [s]."""
W_MARGIN = 0.0
"""Robust margin on the held driver torque while the assistance acts [Nm]. Off: 1.5 and
3.0 Nm changed no case of the tuning set (docs/results/driver-models.md)."""
ACTING_NM = 0.05
"""The assistance acts when its last torque exceeds this [Nm] (the classes' threshold)."""


class HoldingAdaptation(Adaptation):
    """The intent-aware prediction made independent of the driver's reaction: every solve's
    driver torques ``w_i`` of (7') are at least (in the direction of his manoeuvre) the
    largest ``w_0`` estimated over the last ``hold_time``.

    The intent estimator sees what the driver does *with* the assistance: a driver who
    yields in proportion to the felt torque (or whose target returns as it fades) looks
    like one who gave up, so a controller that believes it lets go and he steers back into
    the conflict. Holding his largest recent torque predicts him as if he had not reacted,
    whichever reaction he has (abort, partial, none); once he really aborted the hold
    expires after ``hold_time``.

    Parameters
    ----------
    identifier, intent
        As for :class:`~.adaptation.Adaptation`.
    hold_time : float, optional
        Length of the window of the held torque [s].
    w_margin : float, optional
        While the assistance acts (its last torque above ``ACTING_NM``), the held torque is
        raised by this much in the direction of his manoeuvre [Nm]: a driver who does not
        give up closes his own steering loop against the torque and pushes harder than
        his estimate so far (partial, none, resist), so the plan keeps the torque up
        until the conflict is over instead of letting it fade as he seems to yield.
    """

    def __init__(self, identifier=None, intent=None, hold_time: float = HOLD_TIME,
                 w_margin: float = W_MARGIN) -> None:
        for name, v in (("hold_time", hold_time), ("w_margin", w_margin)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"HoldingAdaptation.{name} = {v!r}: expected a number >= 0")
        self.hold_time = float(hold_time)
        self.w_margin = float(w_margin)
        super().__init__(identifier, intent)

    def reset(self, steering: SteeringParams) -> None:
        """Forget everything learned and the held torques (a new run).

        Parameters
        ----------
        steering : SteeringParams
            The controller's model (7): J_eq [kg m^2], b_eq [Nm s/rad], k_eq [Nm/rad].
        """
        super().reset(steering)
        self._held: list[tuple[float, float]] = []  # (t [s], w_0 [Nm]) of the window

    def model(self, obs: Observation, u_prev: float, N: int, Ts: float):
        """:meth:`Adaptation.model`, with ``w`` raised to the held torque (class docstring).

        Parameters
        ----------
        obs : Observation
            The solve's observation.
        u_prev : float
            The torque applied over the last interval [Nm].
        N : int
            Prediction horizon [-].
        Ts : float
            Prediction step [s].
        """
        model, w = super().model(obs, u_prev, N, Ts)
        if w is None or not len(w):
            return model, w
        t = float(obs.t)
        self._held = [(ti, wi) for ti, wi in self._held if ti >= t - self.hold_time]
        self._held.append((t, float(w[0])))
        peak = max(self._held, key=lambda e: abs(e[1]))[1]
        if abs(u_prev) > ACTING_NM and peak != 0.0:
            peak += math.copysign(self.w_margin, peak)
        if peak > 0.0:
            w = np.maximum(w, peak)
        elif peak < 0.0:
            w = np.minimum(w, peak)
        return model, np.clip(w, -W_MAX, W_MAX)


class BranchingMPC(TorqueMPC):
    """:class:`TorqueMPC` with the abort and finish branches of the bounds (module
    docstring).

    Parameters
    ----------
    finish_offset : float, optional
        CoG offset from the home lane's centre [m] from which finishing is considered.
    finish_horizon : float, optional
        Horizon of the finish check [s].
    finish_brake : float, optional
        Largest TV deceleration the finish branch may ask for [m/s^2].
    hold : bool, optional
        Hold the abort branch until the conflict is over (module docstring).
    hold_abort : float, optional
        Driver torque with the push that ends the hold for the rest of the conflict [Nm].
    **params
        Keyword arguments of :class:`TorqueMPC`.
    """

    def __init__(self, finish_offset: float = FINISH_OFFSET,
                 finish_horizon: float = FINISH_HORIZON, finish_brake: float = FINISH_BRAKE,
                 hold: bool = True, hold_abort: float = HOLD_ABORT, **params) -> None:
        for name, v in (("finish_offset", finish_offset), ("finish_horizon", finish_horizon),
                        ("finish_brake", finish_brake), ("hold_abort", hold_abort)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"BranchingMPC.{name} = {v!r}: expected a positive number")
        self.finish_offset = float(finish_offset)
        self.finish_horizon = float(finish_horizon)
        self.finish_brake = float(finish_brake)
        self.hold = bool(hold)
        self.hold_abort = float(hold_abort)
        super().__init__(**params)
        self.kind = "rti-branch"

    def reset(self) -> None:
        """Forget the plan, the branch counts and the hold (a new run)."""
        super().reset()
        self.finish_solves = 0
        """Solves that took the finish branch since the last reset [-]."""
        self.held_solves = 0
        """Solves whose abort branch was held since the last reset [-]."""
        self._finishing = False  # the last solve took the finish branch
        # The last solve's home lane, s [m], v_x [m/s] and finish check (lane, covered,
        # braking [m/s^2]) or None, which step() reuses for the same observation.
        self._solved: tuple[int, float, float, tuple[int, bool, float] | None] | None = None
        # (push sign: -1 answers a conflict at +e_y; home lane; still pushing: False once
        # the driver steered back himself) while the abort branch is held, else None
        self._held: tuple[float, int, bool] | None = None

    def step(self, obs: Observation) -> Command:
        """:meth:`TorqueMPC.step`, then whether the abort branch is held at the next solve
        (module docstring)."""
        cmd = super().step(obs)
        if not (self.hold and obs.active) or cmd.info.status != "ok":
            self._held = None  # switched off, or a fallback acts: its moves stand
            return cmd
        home, s0, vx0, check = self._solved  # _bounds ran on this observation
        if self._held is None:
            u0 = float(cmd.moves[0])
            if not self._finishing and abs(u0) > ACTING_NM:  # the abort branch acts
                self._held = (math.copysign(1.0, u0), home, True)
            return cmd
        sign, held_home, pushing = self._held
        if home != held_home or self._finishing:
            self._held = None  # he changed lanes, or finishes
            return cmd
        lane = home - int(sign)  # the conflict's lane
        if check is not None and check[0] == lane:
            covered = check[1]
        else:
            covered, _ = finish_check(s0, vx0, obs.targets, lane, self._finish_steps(),
                                      self.mpc.Ts, self.vehicle, self.safety, self.idm)
        if not covered:
            self._held = None  # finishing would be clear, its TVs braking as they must
        elif pushing and sign * float(obs.tau_d) > self.hold_abort:
            self._held = (sign, home, False)  # he steers back himself: not again this conflict
        return cmd

    def _finish_steps(self) -> int:
        """Steps of ``mpc.Ts`` in the finish check's horizon [-]."""
        return max(1, round(self.finish_horizon / self.mpc.Ts))

    def _bounds(self, zeta0: np.ndarray, obs: Observation) -> Bounds:
        """The finish branch's bounds when it is available and clear, else (10), held at the
        home lane's centre on the conflict's side while the abort branch is held."""
        ey0, s0, vx0 = float(zeta0[X.EY]), float(zeta0[X.S]), float(zeta0[X.VX])
        home = lane_of(self.road, ey0, s0)
        off = ey0 - lane_centre(self.road, home, s0)  # [m] from the home lane's centre
        check = None
        self._finishing = False
        if abs(off) >= self.finish_offset and obs.targets:
            lane = home + (1 if off > 0 else -1)
            if has_lane(self.road, lane):
                covered, brake = finish_check(s0, vx0, obs.targets, lane,
                                              self._finish_steps(), self.mpc.Ts,
                                              self.vehicle, self.safety, self.idm)
                check = (lane, covered, brake)
                self._finishing = not covered and not brake > self.finish_brake
        self._solved = (home, s0, vx0, check)
        if self._finishing:
            self.finish_solves += 1
            others = tuple(t for t in obs.targets if t.lane != lane)
            return lateral_bounds(ey0, s0, vx0, others, self.mpc.N, self.mpc.Ts, self.road,
                                  self.vehicle, self.safety, self.idm)
        b = super()._bounds(zeta0, obs)
        if self._held is not None and self._held[2]:
            self.held_solves += 1
            c = lane_centre(self.road, home, s0)  # held: back to the home lane's centre
            if self._held[0] < 0:
                b = dataclasses.replace(b, ey_max=np.minimum(b.ey_max, c))
            else:
                b = dataclasses.replace(b, ey_min=np.maximum(b.ey_min, c))
        return b

def rti_branch(steering: SteeringParams = SteeringParams(), identify: bool = False,
               prediction: str = "paper", identification: IdentificationParams | None = None,
               intent: IntentParams = IntentParams(), probe: float = 0.0,
               hold_time: float = HOLD_TIME, w_margin: float = W_MARGIN,
               **params) -> BranchingMPC:
    """:class:`BranchingMPC` with the real-time iteration (qpOASES), its adaptation built
    from the options.

    Parameters
    ----------
    steering : SteeringParams
        The model (7) of the prediction, and the identification's prior.
    identify, prediction, identification, intent, probe
        The options of :func:`~steerguard.control.adaptation.make_adaptation`.
    hold_time : float, optional
        With ``prediction = "intent"``: the window of :class:`HoldingAdaptation` [s]; 0:
        the intent estimate as it is.
    w_margin : float, optional
        The robust margin of :class:`HoldingAdaptation` [Nm].
    **params
        The other keyword arguments of :class:`BranchingMPC` and :class:`TorqueMPC`.
    """
    adaptation = make_adaptation(steering, identify, prediction, identification, intent,
                                 probe)
    if adaptation.intent is not None and hold_time > 0:
        adaptation = HoldingAdaptation(adaptation.identifier, adaptation.intent, hold_time,
                                       w_margin)
    return BranchingMPC(steering=steering, solver="rti", adaptation=adaptation, **params)
