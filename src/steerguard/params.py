"""Every parameter record of steerguard, in one module: frozen dataclasses with the unit in
each field's docstring, the paper's values as defaults, validated on construction (a
``ValueError`` naming the field), varied with :func:`dataclasses.replace`.

The leaf layer: it imports nothing else of the package, and everything may import it. The
equations the fields belong to are numbered as in docs/equations.md; section 7 there has
the paper's tables.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

__all__ = [
    "AngleMPCParams", "ArmImpedance", "ClassifyParams", "DriverParams", "FaultParams",
    "IDMParams", "IdentificationParams", "RLSIdentificationParams",
    "ProbeIdentificationParams", "IntentParams", "MPCParams", "MonitorParams",
    "LibraryDriverParams", "NeuromuscularDriverParams", "PreviewDriverParams",
    "TwoPointDriverParams", "DRIVER_SHARED_KEYS", "REACTIONS",
    "PlantParams", "RoadParams", "RoadProfile", "SafetyParams", "SteeringParams", "TargetSpec",
    "ValidationParams", "VehicleParams", "RobotParams", "RecordedVehicle", "ReplayParams",
    "BEHAVIOURS", "DIRECTIONS", "MANEUVERS", "PERCEIVING", "MAX_PROBE_AMPLITUDE",
    "R171_OVERRIDE_TORQUE", "OVERRIDE_RULES", "C_MONITOR_UNSUPPORTED", "c_monitor_defines",
    "TYRES", "MONITOR_PROFILES", "monitor_profile",
    "EGO_SPEED_RANGE", "MAX_DURATION", "MAX_GAP", "MAX_SPEED", "PLANT_RATE_STEP",
]


# ----------------------------------------------------------------------------------- range checks

def _check(obj, name: str, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(
            f"{type(obj).__name__}.{name} = {getattr(obj, name)!r}: expected {expected}"
        )


def _check_finite(obj) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, bool):
            continue
        if isinstance(v, (int, float)):
            _check(obj, f.name, math.isfinite(v), "a finite number")


def _positive(obj, *names: str) -> None:
    for n in names:
        _check(obj, n, getattr(obj, n) > 0, "a positive value")


def _nonnegative(obj, *names: str) -> None:
    for n in names:
        _check(obj, n, getattr(obj, n) >= 0, "a value >= 0")


def _within(obj, name: str, lo: float, hi: float, unit: str, why: str) -> None:
    """``lo <= obj.name <= hi`` (``why``: the reason of the range, for the message)."""
    _check(obj, name, lo <= getattr(obj, name) <= hi, f"{lo:g} to {hi:g} {unit} ({why})")


# ------------------------------------------------------------------- physical ranges of a run

EGO_SPEED_RANGE = (5.0, 60.0)
"""Speeds of the EV a scenario may have [m/s]. Below 5 m/s the EPS-side monitor gives no
torque at all (``MonitorParams.v_min``, the model (3) is singular at vx = 0, and ISO 11270
asks for operation above a minimum speed), and the linear tyres (2) of the dynamic bicycle
model stop holding: at 0.6 m/s on a curve the 0.01 s plant step diverged to e_y = 2e63 m,
at 3 m/s the driver's lane change could not be calibrated. Above 60 m/s (216 km/h) the
measurement validator's range (``ValidationParams.vx_max``, 70 m/s) and the paper's
small-angle model are left."""

MAX_DURATION = 600.0
"""Longest simulated time of one run [s]: ten minutes, 60,000 fine steps of 0.01 s (a few
minutes of computation and about 60 MB of log); a run is one manoeuvre, not a drive."""

MAX_GAP = 1000.0
"""Largest |gap| of a target vehicle at t = 0 [m]: four times the sensors' range
(``ValidationParams.tv_range``, 250 m); a TV farther away takes no part in the run."""

MAX_SPEED = 70.0
"""Highest speed of a target vehicle, initial or desired [m/s] (252 km/h, the measurement
validator's ``tv_v_max``)."""

PLANT_RATE_STEP = 1.0
"""Largest product of the fastest rate of the lateral dynamics and the plant step [-]:
``2 (C_f + C_r) / (m v_x) + 2 (C_f l_f^2 + C_r l_r^2) / (I v_x)`` (the magnitude of the
trace of (1b)-(1c) linearised, which bounds its eigenvalues) times ``plant.dt``. RK4 is
stable up to 2.79; 1 keeps it accurate too (the paper's car at 0.01 s needs v_x >= 2.5 m/s)."""


# ----------------------- the paper's tables: vehicle, steering column, IDM, safety box, MPC, road

@dataclass(frozen=True)
class VehicleParams:
    """Ego-vehicle bicycle-model parameters (docs/equations.md Table 2, section 9)."""

    m: float = 1830.0
    """Mass [kg], 100 to 50,000 (a car to a truck; a lighter one's rates leave the plant
    step, see PLANT_RATE_STEP)."""
    I: float = 3477.0  # noqa: E741 - the paper's symbol
    """Yaw moment of inertia [kg m^2], 10 to 1e6 (a car to a truck)."""
    lf: float = 1.152
    """Distance CoG to front axle [m]."""
    lr: float = 1.693
    """Distance CoG to rear axle [m]."""
    Cf: float = 40703.0
    """Cornering stiffness of one front tyre [N/rad]."""
    Cr: float = 64495.0
    """Cornering stiffness of one rear tyre [N/rad]."""
    width: float = 1.86
    """Car width w_c [m]."""
    length: float = 4.8
    """Car length [m] (docs/equations.md section 9; the same for every vehicle)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "m", "I", "lf", "lr", "Cf", "Cr", "width", "length")
        # Ranges: from a light quadricycle to a loaded truck; outside them the bicycle
        # model's rates leave what the 0.01 s plant step can hold (PLANT_RATE_STEP).
        _within(self, "m", 100.0, 50000.0, "kg", "a car to a truck")
        _within(self, "I", 10.0, 1.0e6, "kg m^2", "a car to a truck")
        for n in ("lf", "lr"):
            _within(self, n, 0.2, 10.0, "m", "an axle within a vehicle's length")
        for n in ("Cf", "Cr"):
            _within(self, n, 1.0e3, 1.0e6, "N/rad", "real tyres, 0.5-5 times the paper's")
        _within(self, "width", 0.5, 4.0, "m", "a vehicle that fits a lane")
        _within(self, "length", 1.0, 30.0, "m", "a car to an articulated truck")


@dataclass(frozen=True)
class SteeringParams:
    """Driver-in-the-loop steering model (7) and column coupling (docs/equations.md section 3)."""

    J_eq: float = 0.5
    """Equivalent inertia of column plus driver arms [kg m^2]."""
    b_eq: float = 2.5
    """Equivalent damping [Nm s/rad]."""
    k_eq: float = 6.25
    """Equivalent stiffness [Nm/rad]."""
    ratio: float = 16.0
    """Steering ratio i_s: road-wheel angle delta = theta / i_s [-] (docs/equations.md,
    section 9)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "J_eq", "ratio")
        _nonnegative(self, "b_eq", "k_eq")
        # Ranges: ten times around the paper's column; beyond them (7) is not a column
        # with arms on it and its rates leave the 0.01 s plant step.
        _within(self, "J_eq", 0.01, 10.0, "kg m^2", "a column with arms")
        _within(self, "b_eq", 0.0, 100.0, "Nm s/rad", "a column with arms")
        _within(self, "k_eq", 0.0, 1000.0, "Nm/rad", "a column with arms")
        _within(self, "ratio", 5.0, 40.0, "", "a car's steering ratio")


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model for the target vehicles (docs/equations.md Table 1, section 4)."""

    delta: float = 4.0
    """Acceleration exponent mu [-]."""
    a: float = 1.5
    """Maximum acceleration [m/s^2]."""
    v_des: float = 20.0
    """Default desired speed [m/s] (a TV may carry its own)."""
    b: float = 1.15
    """Comfortable deceleration [m/s^2]."""
    d0: float = 5.0
    """Minimum bumper gap to the preceding vehicle [m]."""
    T: float = 1.5
    """Time gap to the preceding vehicle [s]."""
    b_max: float = 9.0
    """Braking cap [m/s^2]: the IDM deceleration is clipped to this (a physical limit)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "delta", "a", "v_des", "b", "b_max")
        _nonnegative(self, "d0", "T")
        _within(self, "v_des", 0.0, MAX_SPEED, "m/s", "MAX_SPEED")
        for n in ("a", "b", "b_max"):
            _within(self, n, 0.0, 20.0, "m/s^2", "twice what tyres can give")
        _within(self, "delta", 0.0, 20.0, "", "the IDM's exponent, usually 4")
        _within(self, "d0", 0.0, 100.0, "m", "a gap a driver keeps")
        _within(self, "T", 0.0, 10.0, "s", "a time gap a driver keeps")


@dataclass(frozen=True)
class SafetyParams:
    """Safety box (9) and lateral bounds (10) (docs/equations.md sections 5 and 9)."""

    d0: float = 6.0
    """Constant safety distance between CoGs [m] (not IDM's d0); must exceed the car length."""
    t_gap: float = 1.0
    """Time headway scaling the box with relative speed [s]."""
    margin: float = 0.1
    """Margin kept inside the bounds of eq. (10) [m]; 0.1 gives Table 3's -0.67 / 4.07 m."""
    tv_yields_to_ev: bool = False
    """Predict a TV with the EV as its preceding vehicle (the paper's variant). The default
    (False) does not count on a TV braking for the EV (docs/equations.md section 9)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _nonnegative(self, "d0", "t_gap", "margin")


@dataclass(frozen=True)
class MPCParams:
    """Optimal control problem (13) settings (docs/equations.md Table 3, section 9)."""

    Ts: float = 0.1
    """Model discretisation step [s], 0.001 to 0.5 and a whole multiple of the plant step
    (a move is held at least one plant step; a longer one is coarser than the driver's
    steering)."""
    T_mpc: float = 0.2
    """Period between solves [s]; must be a whole multiple of Ts."""
    N: int = 10
    """Prediction horizon [steps], 2 to 100 (the condensed QP grows as N^2)."""
    Q: float = 10.0
    """Weight on the torque [1/Nm^2]."""
    R: float = 10.0
    """Weight on the torque change per step [1/Nm^2]."""
    M: float = 10000.0
    """Linear penalty on the slack [1/m], at most 1e8 (the QP's conditioning: 1e300 made
    every solve fail)."""
    tau_min: float = -5.0
    """Lower torque limit [Nm]."""
    tau_max: float = 5.0
    """Upper torque limit [Nm]."""
    dtau_min: float = -5.0
    """Lower torque-rate limit [Nm/s]."""
    dtau_max: float = 5.0
    """Upper torque-rate limit [Nm/s]."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check(self, "N", isinstance(self.N, int) and not isinstance(self.N, bool)
               and 2 <= self.N <= 100, "an integer from 2 to 100 (the condensed QP grows "
               "as N^2; 100 steps of 0.1 s are 10 s, beyond any prediction of the driver)")
        _positive(self, "Ts", "T_mpc")
        _nonnegative(self, "Q", "R", "M")
        # Ts: at least the plant's finest useful step, at most half a second (a move held
        # longer is coarser than the driver's own steering, a 5 s sine); T_mpc likewise.
        _within(self, "Ts", 0.001, 0.5, "s", "a move held at least one plant step")
        _within(self, "T_mpc", 0.001, 1.0, "s", "at most a second between solves")
        for n in ("Q", "R"):
            _within(self, n, 0.0, 1.0e6, "1/Nm^2", "the QP's conditioning")
        _within(self, "M", 0.0, 1.0e8, "1/m", "the QP's conditioning")
        for n in ("tau_min", "tau_max"):
            _within(self, n, -50.0, 50.0, "Nm", "an EPS's torque")
        for n in ("dtau_min", "dtau_max"):
            _within(self, n, -1000.0, 1000.0, "Nm/s", "an EPS's torque rate")
        ratio = self.T_mpc / self.Ts
        _check(self, "T_mpc", abs(ratio - round(ratio)) < 1e-9 and 1 <= round(ratio) <= self.N,
               f"a whole multiple of Ts = {self.Ts} s, at most N steps")
        _check(self, "tau_max", self.tau_min <= 0.0 <= self.tau_max and self.tau_max > self.tau_min,
               "tau_min <= 0 <= tau_max with tau_min < tau_max")
        _check(self, "dtau_max", self.dtau_min < 0.0 < self.dtau_max,
               "dtau_min < 0 < dtau_max")

    @property
    def moves_per_solve(self) -> int:
        """Number of planned moves applied per solve (T_mpc / Ts) [-]."""
        return round(self.T_mpc / self.Ts)


@dataclass(frozen=True)
class RoadProfile:
    """The road along the reference line (the EV's starting-lane centre line), sampled at
    arc lengths ``s``; read by linear interpolation in s, clamped at the ends
    (:mod:`steerguard.road`; docs/equations.md, section 9, the road along s)."""

    s: tuple[float, ...]
    """Arc lengths of the samples along the reference line [m], strictly increasing, at
    least two, the first <= 0 (the EV starts at s = 0)."""
    kappa: tuple[float, ...]
    """Curvature of the reference line at each ``s`` [1/m], positive turning left."""
    boundaries: tuple[tuple[float, ...], ...]
    """Lateral offsets of the lane boundaries [m] at each ``s``, positive to the left: one
    row per boundary, ordered right to left (``lanes_right + lanes_left + 2`` rows of
    ``len(s)`` values); lane j spans rows ``j + lanes_right`` and ``j + lanes_right + 1``.
    A lane that ends or merges has width 0 there; the outermost rows are road edges."""

    def __post_init__(self) -> None:
        try:
            s = tuple(float(v) for v in self.s)
            k = tuple(float(v) for v in self.kappa)
            b = tuple(tuple(float(v) for v in row) for row in self.boundaries)
        except (TypeError, ValueError):
            raise ValueError("RoadProfile: s, kappa and boundaries must be numbers "
                             "(boundaries a list of rows)") from None
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "kappa", k)
        object.__setattr__(self, "boundaries", b)
        n = len(s)

        def _check(obj, name: str, ok: bool, expected: str) -> None:  # without the value
            if not ok:
                raise ValueError(f"RoadProfile.{name}: expected {expected}")

        _check(self, "s", n >= 2, "at least two samples")
        for name, arr in (("s", s), ("kappa", k), *(("boundaries", r) for r in b)):
            _check(self, name, all(math.isfinite(v) for v in arr), "finite numbers")
        _check(self, "s", all(b_ > a for a, b_ in zip(s, s[1:], strict=False)),
               "strictly increasing arc lengths [m]")
        _check(self, "s", s[0] <= 0.0, "a first sample <= 0 m (the EV starts at s = 0)")
        _check(self, "kappa", len(k) == n, f"one curvature per sample ({n})")
        _check(self, "boundaries", len(b) >= 2 and all(len(r) == n for r in b),
               f"at least two rows of len(s) = {n} lateral offsets [m] each")
        _check(self, "boundaries",
               all(hi >= lo for r_lo, r_hi in zip(b, b[1:], strict=False)
                   for lo, hi in zip(r_lo, r_hi, strict=True)),
               "rows ordered right to left (every lane width >= 0 m)")
        # (1f) is singular at e_y = 1/kappa: every boundary well inside the local radius.
        worst = max(abs(k[i]) * max(abs(r[i]) for r in b) for i in range(n))
        _check(self, "kappa", worst < 0.5,
               f"|kappa| * |boundary offset| < 0.5 at every s, (1f) (it reaches {worst:.3g})")
        # Arrays for the lookups (not fields: equality and hashing use the tuples).
        object.__setattr__(self, "_arrays", (np.array(s), np.array(k), np.array(b)))

    def at(self, s: float) -> tuple[int, float]:
        """Interval and weight of a scalar ``s`` [m] (clamped to the samples): the value at
        ``s`` is ``(1 - w) y[i] + w y[i + 1]`` [-]. Plain floats: fast at every step.

        Parameters
        ----------
        s : float
            Arc length [m].
        """
        ss = self.s
        x = min(max(float(s), ss[0]), ss[-1])
        i = min(bisect.bisect_right(ss, x) - 1, len(ss) - 2)
        return i, (x - ss[i]) / (ss[i + 1] - ss[i])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``s`` [m], ``kappa`` [1/m] and ``boundaries`` [m] (rows x samples) as arrays."""
        return self._arrays


@dataclass(frozen=True)
class RoadParams:
    """Road geometry: lanes numbered relative to the EV's starting lane (docs/equations.md,
    section 9)."""

    lane_width: float = 3.4
    """Lane width w_lane [m], 2 to 6 (narrower, a car with the margins of (10) no longer
    fits; wider than any motorway lane by half); the nominal width where ``profile`` is
    given."""
    lanes_left: int = 1
    """Number of lanes left of the EV's starting lane [-]."""
    lanes_right: int = 0
    """Number of lanes right of the EV's starting lane [-]."""
    curvature: float = 0.0
    """Road curvature kappa [1/m], positive turning left; constant along the road (0 where
    ``profile`` is given)."""
    profile: RoadProfile | None = None
    """Curvature and lane boundaries along the arc length; None: the constant road above."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "lane_width")
        # 2 m: a car (1.86 m) with the bounds' margins no longer fits (10); 6 m: wider
        # than any motorway lane (3.75 m) by half.
        _within(self, "lane_width", 2.0, 6.0, "m", "a lane a car fits in")
        for n in ("lanes_left", "lanes_right"):
            v = getattr(self, n)
            _check(self, n, isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 10,
                   "an integer from 0 to 10")
        # (1f) is singular at e_y = 1/kappa; keep the whole road well inside the radius.
        half = (max(self.lanes_left, self.lanes_right) + 0.5) * self.lane_width
        _check(self, "curvature", abs(self.curvature) * half < 0.5,
               f"|curvature| < {0.5 / half:.4g} 1/m for this road width")
        pr = self.profile
        if pr is None:
            return

        def bad(expected: str) -> None:
            raise ValueError(f"RoadParams.profile: expected {expected}")

        if not isinstance(pr, RoadProfile):
            bad("a RoadProfile")
        _check(self, "curvature", self.curvature == 0.0, "0 when a profile is given")
        rows = self.lanes_right + self.lanes_left + 2
        if len(pr.boundaries) != rows:
            bad(f"{rows} boundary rows (lanes_right + lanes_left + 2), got "
                f"{len(pr.boundaries)}")


# ------------------------------------------------------ the simulated plant and the driver's arms

TYRES = ("linear", "pacejka")


@dataclass(frozen=True)
class PlantParams:
    """Settings of the simulated plant (what the controller's model may get wrong)."""

    dt: float = 0.01
    """Fine integration step of plant, driver and traffic [s], 0.001 to 0.05 (finer only
    costs time; coarser leaves the bicycle model's rates, see PLANT_RATE_STEP); the MPC's
    Ts and T_mpc must be whole multiples of it."""
    J_s: float = 0.05
    """Inertia of column, rack and EPS motor without the driver [kg m^2]; the driver's
    arms add J_eq - J_s."""
    b_s: float = 0.5
    """Damping of the column without the driver [Nm s/rad]; the arms add b_eq - b_s."""
    trail: float = 0.03
    """Total (pneumatic plus caster) trail of the front tyres [m]; the aligning torque at
    the wheel is 2 F_c,f trail / i_s [Nm]."""
    tyre: str = "linear"
    """Tyre model: "linear" (eq. (2), the controller's) or "pacejka" (magic formula)."""
    mu: float = 1.0
    """Road friction coefficient [-] (Pacejka tyre only)."""
    pacejka_C: float = 1.3
    """Magic-formula shape factor C [-]."""
    pacejka_E: float = 0.0
    """Magic-formula curvature factor E [-] (<= 1)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "dt", "J_s", "mu", "pacejka_C")
        _nonnegative(self, "b_s", "trail")
        # 1 ms: finer steps only cost time (1e-5 s: 100,000 steps per second); 0.05 s:
        # the bicycle model's rates (PLANT_RATE_STEP) at highway speed.
        _within(self, "dt", 0.001, 0.05, "s", "a step the plant resolves in a useful time")
        _within(self, "J_s", 0.001, 1.0, "kg m^2", "a steering column")
        _within(self, "b_s", 0.0, 50.0, "Nm s/rad", "a steering column")
        _within(self, "trail", 0.0, 0.5, "m", "a tyre's trail")
        _check(self, "tyre", self.tyre in TYRES, f"one of {TYRES}")
        _check(self, "pacejka_E", self.pacejka_E <= 1.0, "a value <= 1")


@dataclass(frozen=True)
class ArmImpedance:
    """The driver's arms on the wheel: tau_d = k (th_d - th) + b (th_d' - th') - J th''
    + comp tau_r (docs/equations.md section 9)."""

    k: float
    """Stiffness k_dr [Nm/rad]."""
    b: float
    """Damping b_dr [Nm s/rad]."""
    J: float
    """Inertia J_dr [kg m^2]."""
    comp: float = 1.0
    """Share of the aligning torque the driver compensates [-]."""


# --------------------------------------------------------------------------- the simulated driver

PERCEIVING = {"lk_delay": 0.2, "lk_lag": 0.1, "lk_threshold_ey": 0.02,
              "lk_threshold_rate": 0.02, "lk_bandwidth": 0.5}
"""The perceiving driver (``DriverParams(**PERCEIVING)``, or these ``[driver]`` keys): a
0.2 s delay, a 0.1 s neuromuscular lag, dead bands of 2 cm and 2 cm/s, and a lane-keeping
loop of 0.5 rad/s, slower than the default 0.8 rad/s as a driver with a delay closes a
slower loop (McRuer's crossover model): with 0.8 rad/s and the delay, lightly damped arms
(b_eq -50 %) weaved the wheel by +-1.3 rad for 16 s after the paper case's intervention
(measured). The driver the identification is measured with (docs/drivers.md)."""


MANEUVERS = ("keep-lane", "lane-change")


DIRECTIONS = ("left", "right")


BEHAVIOURS = ("compliant", "stiff")


@dataclass(frozen=True)
class DriverParams:
    """What the simulated driver intends and how he reacts."""

    model: str = "paper"
    """The driver model (a name registered with
    :func:`steerguard.sim.driver.register_driver_model`); "paper": the reproduction's
    driver, whose keys are the other fields of this record."""
    maneuver: str = "keep-lane"
    """"keep-lane" or "lane-change"."""
    direction: str = "left"
    """Lane change "left" (to lane +1) or "right" (to lane -1)."""
    start: float = 2.0
    """Start of the lane change [s]."""
    duration: float = 5.0
    """Duration of the one-period sine of the lane change [s], 0.5 to 60 (a lane change,
    not a drive)."""
    behaviour: str = "compliant"
    """"compliant" (yields to the corrective torque) or "stiff" (keeps his intent)."""
    amplitude: float | None = None
    """Amplitude of the sine [rad] of wheel angle; None: calibrated so that an unassisted
    car ends the manoeuvre one lane over."""
    threshold: float = 0.3
    """Corrective torque a compliant driver notices [Nm]."""
    reaction_time: float = 0.3
    """Time from noticing the torque to giving up the manoeuvre [s]."""
    blend_time: float = 0.5
    """Time over which the intent blends into lane keeping [s]."""
    stiff_gain: float = 3.0
    """Arm stiffness of a stiff driver, as a multiple of k_eq [-]."""
    stiff_damping: float = 2.0
    """Arm damping of a stiff driver, as a multiple of b_eq - b_s [-]."""
    lk_bandwidth: float = 0.8
    """Natural frequency of the lane-keeping loop on e_y [rad/s]."""
    lk_damping: float = 0.9
    """Damping ratio of the lane-keeping loop [-]."""
    lk_delay: float = 0.0
    """Perception-reaction delay of the lane-keeping loop [s]: he steers on the e_y and
    lateral velocity he saw this long ago (McRuer's effective time delay, 0.1-0.3 s in
    compensatory tracking, e.g. 0.2; see "Lane keeping" in the module docstring). 0 (default):
    none, the paper-case reproduction's driver."""
    lk_lag: float = 0.0
    """Time constant of the neuromuscular lag of the lane-keeping loop [s] (first order on
    what he perceives; McRuer's T_N, about 0.1 s). 0 (default): none."""
    lk_threshold_ey: float = 0.0
    """Smallest lateral offset change he perceives [m]: a dead band on the perceived e_y
    around the lane centre he steers to (see "Lane keeping"). 0: none."""
    lk_threshold_rate: float = 0.0
    """Smallest lateral velocity he perceives [m/s]: a dead band on the perceived e_y'.
    0: none."""
    align_comp: float = 1.0
    """Share of the aligning torque the driver compensates [-] (1: the model's assumption
    tau_d,str = tau_r)."""
    J: float | None = None
    """Arm inertia J_dr at the wheel [kg m^2]; None: J_eq - J_s of the controller's model."""
    b: float | None = None
    """Arm damping b_dr [Nm s/rad]; None: b_eq - b_s (times stiff_damping if stiff)."""
    k: float | None = None
    """Arm stiffness k_dr [Nm/rad]; None: k_eq (times stiff_gain if stiff). Set explicitly,
    J, b, k are the arms as given, whatever the behaviour (which then only decides
    whether the driver yields)."""
    cocontraction: float = 0.0
    """Co-contraction gain c [1/Nm]: the arms' stiffness rises by the factor 1 + c a with
    the felt torque a [Nm]; 0: no co-contraction."""
    cocontraction_time: float = 0.2
    """Time constant of the co-contraction's rise and decay [s]."""
    resist_torque: float = 0.0
    """Torque with which he pushes against a corrective torque he feels [Nm]; 0: he does
    not resist. A resisting driver never yields."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check(self, "model", isinstance(self.model, str) and self.model != "",
               "a driver model's name")
        _check(self, "maneuver", self.maneuver in MANEUVERS, f"one of {MANEUVERS}")
        _check(self, "direction", self.direction in DIRECTIONS, f"one of {DIRECTIONS}")
        _check(self, "behaviour", self.behaviour in BEHAVIOURS, f"one of {BEHAVIOURS}")
        _nonnegative(self, "start", "threshold", "reaction_time", "blend_time", "align_comp",
                     "lk_delay", "lk_lag", "lk_threshold_ey", "lk_threshold_rate")
        _check(self, "lk_delay", self.lk_delay <= 1.0, "a delay of at most 1 s")
        _positive(self, "duration", "stiff_gain", "stiff_damping", "lk_bandwidth",
                  "lk_damping")
        _within(self, "start", 0.0, MAX_DURATION, "s", "within a run, MAX_DURATION")
        _within(self, "duration", 0.5, 60.0, "s", "a lane change, not a drive")
        for n in ("reaction_time", "blend_time", "lk_lag", "cocontraction_time"):
            _within(self, n, 0.0, 10.0, "s", "a driver's reaction")
        for n in ("stiff_gain", "stiff_damping"):
            _within(self, n, 0.0, 100.0, "", "a multiple of the column's own")
        _within(self, "lk_bandwidth", 0.0, 20.0, "rad/s", "a driver's loop")
        _within(self, "lk_damping", 0.0, 10.0, "", "a driver's loop")
        _nonnegative(self, "cocontraction", "resist_torque")
        _check(self, "resist_torque", self.resist_torque < 20.0, "a torque below 20 Nm")
        _positive(self, "cocontraction_time")
        for n in ("J", "k"):  # None: the complement of the controller's model
            if getattr(self, n) is not None:
                _positive(self, n)
        if self.b is not None:
            _nonnegative(self, "b")
        if self.amplitude is not None:
            _check(self, "amplitude", isinstance(self.amplitude, (int, float))
                   and math.isfinite(self.amplitude) and 0 <= self.amplitude < 3,
                   "a wheel angle from 0 to 3 rad")

    @property
    def sign(self) -> int:
        """+1 for a lane change to the left, -1 to the right."""
        return 1 if self.direction == "left" else -1


# ------------------------------------------------- the library of published driver models

REACTIONS = ("abort", "partial", "none", "resist")
"""How a library driver answers a corrective torque that opposes his lane change."""


DRIVER_SHARED_KEYS = ("model", "maneuver", "direction", "start", "duration", "align_comp",
                      "J", "b", "k")
"""The ``[driver]`` keys every driver model takes from :class:`DriverParams` (the manoeuvre
and the relaxed arms); the other ``DriverParams`` fields are the paper's driver's, and a
library model's own keys are the fields of its record (docs/drivers.md)."""


@dataclass(frozen=True)
class LibraryDriverParams:
    """What every driver model of the library shares: his reaction to a felt corrective
    torque, his perception delay and his muscles' lag (the fields of each model's record,
    ``[driver]`` keys next to ``model``)."""

    reaction: str = "abort"
    """What he does when he feels a torque against his lane change: "abort" (after
    ``reaction_time`` his target path returns to the old lane), "partial" (his lateral
    target shrinks in proportion to the torque he felt ``reaction_time`` ago), "none" (no
    reaction: his arms' impedance only) or "resist" (after ``reaction_time`` he pushes
    against it with ``resist_torque``)."""
    threshold: float = 0.3
    """Smallest opposing torque he notices [Nm] (a dead band on the felt torque)."""
    reaction_time: float = 0.5
    """Time from noticing the torque to reacting [s]."""
    return_time: float = 3.0
    """Duration of the path back to the old lane after an abort [s]."""
    partial_torque: float = 5.0
    """Felt torque above ``threshold`` at which a "partial" driver's target is the old
    lane [Nm] (the target shrinks linearly up to it)."""
    resist_torque: float = 3.0
    """Torque of a resisting driver's push [Nm], ramped over ``blend_time``."""
    blend_time: float = 0.5
    """Ramp time of a resisting driver's push [s]."""
    perception_delay: float = 0.1
    """Delay of what he sees (e_y, e_psi, the car's motion) [s]."""
    muscle_lag: float = 0.1
    """Time constant of the first-order lag from his steering command to the intended
    wheel angle [s]."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check(self, "reaction", self.reaction in REACTIONS, f"one of {REACTIONS}")
        _nonnegative(self, "threshold", "reaction_time", "blend_time", "perception_delay",
                     "muscle_lag")
        _positive(self, "return_time", "partial_torque")
        _check(self, "resist_torque", 0.0 <= self.resist_torque < 20.0,
               "a torque from 0 to 20 Nm")
        _check(self, "perception_delay", self.perception_delay <= 1.0, "a delay <= 1 s")
        _check(self, "reaction_time", self.reaction_time <= 5.0, "a time <= 5 s")
        if self.reaction == "resist":
            _check(self, "resist_torque", self.resist_torque > 0.0,
                   "a positive torque with reaction = 'resist'")


@dataclass(frozen=True)
class TwoPointDriverParams(LibraryDriverParams):
    """The two-point visual steering model (Salvucci and Gray 2004): the wheel's rate from
    the visual angles of a near point and a far point on his target path
    (docs/drivers.md, "The library")."""

    near_point: float = 10.0
    """Distance of the near point ahead [m]."""
    far_time: float = 2.0
    """Time headway of the far point ahead [s] (its distance: the speed times this)."""
    k_far: float = 5.0
    """Gain on the far point's angular rate [rad of wheel per rad]."""
    k_near: float = 3.0
    """Gain on the near point's angular rate [rad of wheel per rad]."""
    k_integral: float = 1.5
    """Gain on the near point's angle [rad of wheel per rad s]."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self, "near_point", "far_time")
        _nonnegative(self, "k_far", "k_near", "k_integral")


@dataclass(frozen=True)
class PreviewDriverParams(LibraryDriverParams):
    """The optimal preview steering model (MacAdam 1980, 1981): the wheel angle that, held
    over the preview window, minimises the squared lateral error of his internal model of
    the car against his target path (docs/drivers.md, "The library")."""

    preview_time: float = 1.5
    """Preview window T [s]."""
    preview_points: int = 15
    """Points the window is sampled at [-]."""
    gain: float = 1.0
    """Share of the optimal wheel angle he applies [-] (1: MacAdam's optimum)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self, "preview_time", "gain")
        _check(self, "preview_points", isinstance(self.preview_points, int)
               and not isinstance(self.preview_points, bool)
               and 2 <= self.preview_points <= 100, "an integer from 2 to 100")
        _check(self, "preview_time", self.preview_time <= 10.0, "a window <= 10 s")


@dataclass(frozen=True)
class NeuromuscularDriverParams(PreviewDriverParams):
    """A path-following (preview) controller driving a neuromuscular system with a stretch
    reflex and co-contraction (after Pick and Cole 2008; docs/drivers.md, "The library")."""

    reflex_gain: float = 4.0
    """Stretch-reflex stiffness [Nm/rad]: torque per rad of the wheel away from the angle
    his path controller demands, after ``reflex_delay``."""
    reflex_delay: float = 0.04
    """Delay of the stretch reflex [s]."""
    cocontraction: float = 0.3
    """Co-contraction gain c [1/Nm]: the arms' stiffness rises by 1 + c a with the felt
    torque a [Nm] (damping by its square root)."""
    cocontraction_time: float = 0.2
    """Time constant of the co-contraction's rise and decay [s]."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _nonnegative(self, "reflex_gain", "reflex_delay", "cocontraction")
        _positive(self, "cocontraction_time")
        _check(self, "reflex_delay", self.reflex_delay <= 0.5, "a delay <= 0.5 s")


# -------------------------------------------------------------------------------- target vehicles

@dataclass(frozen=True)
class TargetSpec:
    """One target vehicle at t = 0."""

    lane: int
    """Lane relative to the EV's starting lane (+1 left, -1 right) [-]."""
    gap: float
    """Arc-length offset of its CoG from the EV's CoG at t = 0 [m]; negative: behind; at
    most MAX_GAP (1000 m, four times the sensors' range) either way."""
    speed: float
    """Initial speed [m/s], 0 to MAX_SPEED (70 m/s)."""
    desired_speed: float | None = None
    """IDM desired speed v_des [m/s]; None: its initial speed."""
    reacts: bool = True
    """Whether it brakes for the EV once the EV is ahead of it in its lane."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check(self, "lane", isinstance(self.lane, int) and not isinstance(self.lane, bool),
               "an integer")
        _check(self, "speed", self.speed >= 0, "a speed >= 0")
        _within(self, "speed", 0.0, MAX_SPEED, "m/s", "MAX_SPEED")
        _within(self, "gap", -MAX_GAP, MAX_GAP, "m", "four times the sensors' range")
        if self.desired_speed is not None:
            _check(self, "desired_speed", math.isfinite(self.desired_speed)
                   and 0 < self.desired_speed <= MAX_SPEED,
                   f"a positive speed up to {MAX_SPEED:g} m/s (MAX_SPEED)")

    @property
    def v_des(self) -> float:
        """Desired speed [m/s] (at least 0.1, so the IDM is defined at standstill)."""
        return max(self.speed if self.desired_speed is None else self.desired_speed, 0.1)


# ------------------------------------------------------------------ recorded (replayed) traffic

@dataclass(frozen=True)
class RecordedVehicle:
    """One recorded vehicle of a scene ([[replay.vehicles]]): its trajectory along the
    reference line (the EV's starting-lane centre line), sampled at the times ``t``.

    Between samples the position is interpolated linearly in time; before the first and
    after the last sample the vehicle is not on the road (it has not entered the scene or
    has left it), except a ``static`` one, which stands at its one sample for the whole run.
    """

    id: int
    """The vehicle's id in its source (the CommonRoad obstacle id) [-]."""
    length: float
    """Body length [m], 0.5 to 30."""
    width: float
    """Body width [m], 0.3 to 4."""
    t: tuple[float, ...]
    """Sample times [s] of the scenario's clock (t = 0: the EV's start), strictly
    increasing."""
    s: tuple[float, ...]
    """Arc length of its centre along the reference line at each sample [m]."""
    ey: tuple[float, ...]
    """Lateral offset of its centre from the reference line at each sample [m], positive
    to the left."""
    v: tuple[float, ...]
    """Speed along the road at each sample [m/s], >= 0."""
    heading: tuple[float, ...] = ()
    """Heading relative to the reference line at each sample [rad]; () when not given."""
    static: bool = False
    """A static obstacle: one sample, a box that never moves [-]."""

    def __post_init__(self) -> None:
        where = f"RecordedVehicle {self.id!r}"
        if not (isinstance(self.id, int) and not isinstance(self.id, bool)):
            raise ValueError(f"{where}: id: expected an integer")
        for n, lo, hi in (("length", 0.5, 30.0), ("width", 0.3, 4.0)):
            x = getattr(self, n)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and lo <= x <= hi):
                raise ValueError(f"{where}: {n} = {x!r}: expected {lo:g} to {hi:g} m")
        n = len(self.t)
        if n < 1:
            raise ValueError(f"{where}: t: expected at least one sample")
        if self.static and n != 1:
            raise ValueError(f"{where}: t: {n} samples: a static obstacle has exactly one")
        for name in ("t", "s", "ey", "v") + (("heading",) if self.heading else ()):
            arr = getattr(self, name)
            if len(arr) != n:
                raise ValueError(f"{where}: {name}: {len(arr)} samples, expected {n} (as t)")
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                       and math.isfinite(x) for x in arr):
                raise ValueError(f"{where}: {name}: expected finite numbers")
        if any(b <= a for a, b in zip(self.t, self.t[1:], strict=False)):
            raise ValueError(f"{where}: t: expected strictly increasing times")
        if any(x < 0 or x > MAX_SPEED for x in self.v):
            raise ValueError(f"{where}: v: expected speeds from 0 to {MAX_SPEED:g} m/s "
                             "(MAX_SPEED)")


@dataclass(frozen=True)
class ReplayParams:
    """Recorded traffic replayed along the road ([replay] table of a scenario)."""

    vehicles: tuple[RecordedVehicle, ...] = ()
    """The recorded vehicles [-]."""
    reactive: bool = False
    """Opt-in: replay each vehicle until the EV's body enters its lane ahead of it, then
    drive it by the IDM (8) from its recorded state [-]."""

    def __post_init__(self) -> None:
        ids = [v.id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise ValueError(f"ReplayParams.vehicles: id {dup} listed twice: expected "
                             "unique ids")


# ------------------------------------------------------------ the steering robot of protocol tests

SHAPES = ("arc", "half-sine")


@dataclass(frozen=True)
class RobotParams:
    """The steering robot's path ([robot] table of a scenario). Direction and start time
    are the ``[driver]``'s (``direction``, ``start``)."""

    lateral_velocity: float = 0.5
    """Lateral velocity toward the line during the drift [m/s]."""
    ramp_time: float = 1.0
    """Duration of each pulse of the profile [s]."""
    settle_time: float = 1.0
    """Time after the first pulse at which the drift's lateral velocity is calibrated [s]."""
    shape: str = "arc"
    """Pulse shape: "arc" (a constant wheel angle over the pulse: the constant-radius
    curve of a lane-departure test path) or "half-sine" (a smooth pulse)."""
    release_time: float | None = None
    """Time at which the robot ends its closed-loop path [s]: from then on its hands stay
    passive on the wheel (the reference wheel angle frozen at its value then, no
    deliberate input; its arms' impedance holds the wheel). None: it never releases."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "lateral_velocity", "ramp_time", "settle_time")
        if self.shape not in SHAPES:
            raise ValueError(f"RobotParams.shape = {self.shape!r}: expected one of {SHAPES}")
        if self.release_time is not None and not (math.isfinite(self.release_time)
                                                  and self.release_time >= 0.0):
            raise ValueError(f"RobotParams.release_time = {self.release_time!r}: expected a "
                             "time >= 0 s")


# -------------------------------------------------------------------------------- injected faults

@dataclass(frozen=True)
class FaultParams:
    """Faults injected into a run (a scenario's ``[faults]`` table); defaults: none."""

    seed: int = 0
    """Seed of the fault generators [-]."""
    ey_noise: float = 0.0
    """Standard deviation of the noise on the measured lateral offset e_y [m]."""
    epsi_noise: float = 0.0
    """Standard deviation of the noise on the measured heading error e_psi [rad]."""
    theta_noise: float = 0.0
    """Standard deviation of the noise on the measured wheel angle theta [rad]."""
    tv_range_noise: float = 0.0
    """Standard deviation of the noise on each TV's measured position s [m]."""
    delay: float = 0.0
    """Measurement delay (uncompensated latency) [s]."""
    dropout: float = 0.0
    """Probability that a measurement update is lost [-]."""
    nan_rate: float = 0.0
    """Probability that one measured value is NaN [-]."""
    solver_fail_rate: float = 0.0
    """Probability that a solve is made to fail [-]."""
    eps_gain: float = 1.0
    """Fraction of the command the EPS applies [-] (1: the command exactly)."""
    tv_late: float = 0.0
    """TVs are invisible to the sensors for the first ``tv_late`` seconds [s]."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check(self, "seed", isinstance(self.seed, int) and not isinstance(self.seed, bool)
               and self.seed >= 0, "an integer >= 0")
        _nonnegative(self, "ey_noise", "epsi_noise", "theta_noise", "tv_range_noise",
                     "delay", "tv_late")
        for n in ("dropout", "nan_rate", "solver_fail_rate"):
            _check(self, n, 0.0 <= getattr(self, n) <= 1.0, "a probability from 0 to 1")
        _check(self, "dropout", self.dropout < 1.0, "a probability below 1 (some update "
               "must arrive)")
        _check(self, "eps_gain", 0.0 <= self.eps_gain <= 1.5, "a gain from 0 to 1.5")

    @property
    def sensor_faults(self) -> bool:
        """Whether any fault of the measurement path is set."""
        return bool(self.ey_noise or self.epsi_noise or self.theta_noise
                    or self.tv_range_noise or self.delay or self.dropout or self.nan_rate
                    or self.tv_late)


# -------------------------------------------------------------------- the EPS-side safety monitor

OVERRIDE_RULES = ("level", "torque-time")
"""Override rules of :class:`MonitorParams` (``override_rule``)."""

C_MONITOR_UNSUPPORTED = ("fade_inactive", "frame_period", "quantum", "rt_latch",
                         "driver_factor", "driver_allowance", "motor_max_error")
"""Options of :class:`MonitorParams` the C monitor (the generated controller's and the
compiled loop's) does not implement: it has the paper profile's rules and both override
rules; its limits may be changed (:func:`c_monitor_defines`)."""


def c_monitor_defines(monitor: MonitorParams) -> dict[str, tuple[float, str]]:
    """The C monitor's compile-time parameters for ``monitor``: ``{name: (value, unit)}``
    (``SG_MON_OVERRIDE_RULE``: 0 for the level rule, 1 for torque-time).

    Parameters
    ----------
    monitor : MonitorParams
        The monitor's limits and override rule.
    """
    m = monitor
    return {
        "SG_MON_TAU_MAX": (m.tau_max, "Nm"), "SG_MON_RATE_UP": (m.rate_up, "Nm/s"),
        "SG_MON_RATE_DOWN": (m.rate_down, "Nm/s"), "SG_MON_WINDOW": (m.window, "s"),
        "SG_MON_WINDOW_DELTA": (m.window_delta, "Nm"), "SG_MON_V_MIN": (m.v_min, "m/s"),
        "SG_MON_OVERRIDE_TORQUE": (m.override_torque, "Nm"),
        "SG_MON_OVERRIDE_RULE": (float(OVERRIDE_RULES.index(m.override_rule)), "-"),
        "SG_MON_OVERRIDE_IMPULSE": (m.override_impulse, "Nm s"),
        "SG_MON_OVERRIDE_PEAK": (m.override_peak, "Nm"),
        "SG_MON_RELEASE_TORQUE": (m.release_torque, "Nm"),
        "SG_MON_RELEASE_TIME": (m.release_time, "s"), "SG_MON_DT_MAX": (m.dt_max, "s"),
    }

R171_OVERRIDE_TORQUE = 9.25
"""Largest torque a driver may need to override a corrective steering function [Nm]:
UN R79 / R171 allow at most 50 N at the rim, 9.25 Nm at a 185 mm rim radius."""


@dataclass(frozen=True)
class MonitorParams:
    """Limits enforced by :class:`SafetyMonitor` (defaults: docs/equations.md Table 3 and
    docs/safety.md).

    The defaults are the MPC's own limits (13c)-(13d), so a command that obeys the OCP
    passes unchanged; the monitor only acts when something upstream misbehaves.
    """

    tau_max: float = 5.0
    """Absolute torque limit [Nm] (13c). Kept below R171_OVERRIDE_TORQUE so that a driver
    can overpower the assistance even if the override logic itself failed."""
    rate_up: float = 5.0
    """Largest rate at which the torque magnitude may grow [Nm/s] (13d). openpilot keeps
    separate up and down rates (VW MQB: 2.0 up, 5.0 down)."""
    rate_down: float = 5.0
    """Largest rate at which the torque magnitude may shrink, also the fade-out rate
    [Nm/s] (13d). ISO 11270 asks for a smooth fade-out to stand-by."""
    window: float = 0.25
    """Length of the real-time window [s] (the panda's 250 ms RT interval)."""
    window_delta: float = 1.25
    """Largest change of the output within any ``window`` [Nm]. The default is exactly
    ``max(rate_up, rate_down) * window`` = 5 Nm/s * 0.25 s: because our rate limit is
    computed from time stamps (not per frame as on the panda, which pads its RT limit by
    1.5x for frame jitter) no pad is needed, and the window never binds on a command that
    obeys the rate limit. It is a second, independent check of the same promise; set it
    lower to limit sustained slew. Tests compare with a 1e-9 Nm float tolerance."""
    v_min: float = 5.0
    """Speed below which no torque is given [m/s] (the model (3) is singular at vx = 0;
    ISO 11270 requires operation only above a minimum speed)."""
    override_torque: float = 3.5
    """Driver-override allowance [Nm]: a measured driver torque opposing the assistance by
    more than this latches an override (openpilot's driver_torque_allowance; R79/R171 cap
    the override effort at R171_OVERRIDE_TORQUE).

    Why 3.5 and not the issue's first guess of 2.5: a hands-on driver's torque sensor reads
    his own steering effort plus his arms' reaction to the overlay (the paper's model has
    k_eq = 6.25 Nm/rad of arm stiffness). Measured in the paper case (compliant driver,
    rti, monitor at every 0.01 s step): he steers his lane change with about 1.9 Nm before
    any overlay, and his torque opposes the corrective torque by up to 3.14 Nm at 3.35 s,
    just before he yields; 2.5 Nm latched an override at 3.13 s and the torque only reached
    -0.7 Nm (the car entered the TV's box for 1.1 s). The stiff driver of
    ``stiff-driver.toml``, who insists, passes 3.5 Nm at 3.46 s and a resisting driver
    (``[driver] resist_torque``) at once; 3.5 Nm is still far below R171's 9.25 Nm."""
    override_rule: str = "level"
    """How an override is told from a reflex (:data:`OVERRIDE_RULES`). ``"level"``: any
    reading opposing the assistance by more than ``override_torque`` latches it (panda's
    rule). ``"torque-time"``: a deliberate override is an effort, not a spike: the excess
    of the opposing torque over ``override_torque`` is accumulated, a one-sided CUSUM
    ``S_k = max(0, S_{k-1} + (|tau_d|_opp,k - override_torque) dt_k)`` (``|tau_d|_opp`` is
    |tau_d| while it opposes the assistance, else 0, so S drains at ``override_torque``
    Nm when he does not push), and the override latches once ``S >= override_impulse``, or
    at once when the opposing torque reaches ``override_peak`` (at most
    R171_OVERRIDE_TORQUE: overriding never needs more than 50 N at the rim). A driver who
    holds ``override_torque + d`` against the assistance gets his way within
    ``override_impulse / d``."""
    override_impulse: float = 0.6
    """Torque-time integral of the opposing excess that latches the override under
    ``override_rule = "torque-time"`` [Nm s] (unused by ``"level"``)."""
    override_peak: float = R171_OVERRIDE_TORQUE
    """Opposing torque that latches the override at once under ``"torque-time"`` [Nm]
    (unused by ``"level"``); at most R171_OVERRIDE_TORQUE, above ``override_torque``."""
    release_torque: float = 1.0
    """The override ends once |tau_d| stays below this [Nm] ... """
    release_time: float = 0.5
    """... for this long without interruption [s] (the driver has let go)."""
    dt_max: float = 0.1
    """Longest elapsed time credited to one step by the rate limit [s]. A gap in the calls
    (missed frames, a jump of the clock) then cannot authorise a torque step larger than
    ``rate * dt_max``; the default is the controller's Ts, the slowest actuator step."""
    profile: str = "paper"
    """Name of the :data:`MONITOR_PROFILES` entry these limits started from (a scenario's
    ``[monitor] profile``); the fields below it are what is enforced."""
    fade_inactive: bool = True
    """Fade to zero at ``rate_down`` while inactive (ISO 11270's smooth fade-out); False:
    zero at once (panda refuses any torque without ``controls_allowed``)."""
    frame_period: float = 0.0
    """Frame period of the command bus [s]; 0: none. When set, the output changes only
    on calls at least one frame after the last frame (held in between, as the EPS holds
    the last frame), and every frame is credited ``frame_period`` of rate, like the panda's
    per-frame limits (VW MQB: HCA_01 at 50 Hz, 0.02 s)."""
    quantum: float = 0.0
    """Resolution of the bus [Nm]; 0: none. When set, the driver (and motor) torque is
    rounded to it as the EPS reports it, and the output to it, never past a limit
    (VW MQB: 0.01 Nm)."""
    rt_latch: bool = False
    """Also enforce the panda's real-time check: a reference latched at the first frame
    more than ``window`` after the last latch, ``min(ref, 0) - window_delta <= out <=
    max(ref, 0) + window_delta`` (the reference may be older than ``window``)."""
    driver_factor: float = 0.0
    """Panda's driver-torque factor [-]; 0: off. When set, the output may not exceed
    ``tau_max + (driver_allowance + tau_d_max) * driver_factor`` (and the mirror bound
    below), with the extremes of the last ``driver_samples`` driver torques; above it, it
    falls at ``rate_down`` (VW MQB: 3)."""
    driver_allowance: float = 0.0
    """Panda's driver-torque allowance [Nm] (VW MQB: 0.8)."""
    driver_samples: int = 6
    """Driver (and motor) torque readings the extremes are taken over [-] (panda: 6)."""
    motor_max_error: float = 0.0
    """Largest excess of the command over the measured EPS motor torque [Nm]; 0: off.
    When set, the output stays within ``[min(tau_m, 0) - motor_max_error, max(tau_m, 0) +
    motor_max_error]`` over the last ``driver_samples`` motor readings (``tau_motor`` of
    :meth:`SafetyMonitor.filter`), falling at ``rate_down`` when outside (panda's
    ``dist_to_meas_check`` of motor-limited cars); a missing reading counts as 0 Nm."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "tau_max", "rate_up", "rate_down", "window", "window_delta",
                  "override_torque", "release_torque", "dt_max", "driver_samples")
        _nonnegative(self, "v_min", "release_time", "frame_period", "quantum",
                     "driver_factor", "driver_allowance", "motor_max_error")
        _check(self, "driver_samples", isinstance(self.driver_samples, int),
               "a whole number")
        _check(self, "tau_max", self.tau_max < R171_OVERRIDE_TORQUE,
               f"< {R171_OVERRIDE_TORQUE} Nm (UN R79/R171 override effort)")
        _check(self, "override_torque", self.override_torque <= R171_OVERRIDE_TORQUE,
               f"<= {R171_OVERRIDE_TORQUE} Nm (UN R79/R171 override effort)")
        _check(self, "release_torque", self.release_torque < self.override_torque,
               "< override_torque")
        _check(self, "override_rule", self.override_rule in OVERRIDE_RULES,
               f"one of {', '.join(OVERRIDE_RULES)}")
        _positive(self, "override_impulse")
        _check(self, "override_peak",
               self.override_torque <= self.override_peak <= R171_OVERRIDE_TORQUE,
               f"override_torque to {R171_OVERRIDE_TORQUE} Nm (UN R79/R171 override effort)")


MONITOR_PROFILES: dict[str, MonitorParams] = {
    "paper": MonitorParams(),
    # openpilot's VW MQB limits (opendbc volkswagen_mqb.h: 300 / 4 / 10 / 75 / 80 / 3 in
    # 0.01 Nm per 50 Hz frame), and panda's semantics where they are stricter. Override
    # at 1.8 Nm = tau_max / driver_factor + driver_allowance, the driver torque at which
    # panda's allowed maximum reaches zero.
    "vw-mqb": MonitorParams(
        tau_max=3.0, rate_up=2.0, rate_down=5.0, window=0.25, window_delta=0.75,
        override_torque=1.8, dt_max=0.02, profile="vw-mqb", fade_inactive=False,
        frame_period=0.02, quantum=0.01, rt_latch=True, driver_factor=3.0,
        driver_allowance=0.8, driver_samples=6),
}
"""Monitor limits per EPS: ``paper`` (the OCP's own limits), ``vw-mqb``."""


def monitor_profile(name: str) -> MonitorParams:
    """The :class:`MonitorParams` of profile ``name`` (a key of :data:`MONITOR_PROFILES`).

    Parameters
    ----------
    name : str
        Profile name, e.g. "paper" or "vw-mqb".

    Raises
    ------
    ValueError
        Naming the profile and the known ones.
    """
    try:
        return MONITOR_PROFILES[name]
    except (KeyError, TypeError):
        raise ValueError(f"monitor profile {name!r}: expected one of "
                         f"{', '.join(MONITOR_PROFILES)}") from None


# ------------------------------------------------------------------------- measurement validation

@dataclass(frozen=True)
class ValidationParams:
    """Physical ranges and time limits of :class:`MeasurementValidator`.

    Ranges are deliberately wide: they catch sensor faults (a wrong unit, a flipped sign
    bit, a saturated channel), not unusual driving.
    """

    vx_min: float = 0.0
    """Lowest plausible longitudinal speed [m/s] (no reversing in this function)."""
    vx_max: float = 70.0
    """Highest plausible longitudinal speed [m/s] (252 km/h)."""
    vy_max: float = 10.0
    """Largest plausible |lateral speed| [m/s]."""
    r_max: float = 2.0
    """Largest plausible |yaw rate| [rad/s]."""
    epsi_max: float = 0.5
    """Largest plausible |heading error| to the lane [rad] (about 29 deg)."""
    ey_max: float = 10.0
    """Largest plausible |lateral offset| from the starting lane's centre [m] (about
    three lanes)."""
    theta_max: float = 10.0
    """Largest plausible |steering-wheel angle| [rad] (lock is about 7.5 rad)."""
    theta_dot_max: float = 30.0
    """Largest plausible |steering-wheel rate| [rad/s] (humans reach about 15)."""
    kappa_max: float = 0.05
    """Largest plausible |road curvature| [1/m] (20 m radius)."""
    tau_d_max: float = 20.0
    """Largest plausible |driver torque| from the torque sensor [Nm]."""
    tau_applied_max: float = 10.0
    """Largest plausible |applied corrective torque| reported by the EPS [Nm]."""
    tv_v_max: float = 70.0
    """Highest plausible TV speed [m/s] (TVs drive forward: the lowest is 0)."""
    tv_range: float = 250.0
    """Largest plausible |s_tv - s_ev| [m] (beyond any radar's range)."""
    tv_lane_max: int = 5
    """Largest plausible |lane| of a TV, relative to the starting lane [-]."""
    tv_max_age: float = 0.5
    """Oldest TV measurement used, also the longest a missing TV is coasted [s]."""
    hold_time: float = 0.3
    """Longest the last valid EV state is held when the current one is invalid [s]."""
    time_jump_max: float = 5.0
    """Largest plausible advance of the measurement time between two samples [s]; a
    later one is rejected without becoming the reference (one stamp 1e6 s in the future
    must not make every later sample "from the past"). Longer than any outage after which
    the function would still be running."""
    resync_samples: int = 3
    """Rejected samples in a row, advancing among themselves in steps of at most
    ``time_jump_max``, after which the validator takes their clock as the new time base
    and starts afresh [-] (a clock that really jumped, forward or back, cannot lock the
    assistance out)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _nonnegative(self, "vx_min", "hold_time", "tv_max_age")
        _positive(self, "vy_max", "r_max", "epsi_max", "ey_max", "theta_max",
                  "theta_dot_max", "kappa_max", "tau_d_max", "tau_applied_max", "tv_v_max",
                  "tv_range")
        _check(self, "vx_max", self.vx_max > self.vx_min, "> vx_min")
        _check(self, "tv_lane_max", isinstance(self.tv_lane_max, int)
               and not isinstance(self.tv_lane_max, bool) and self.tv_lane_max >= 0,
               "an integer >= 0")
        _positive(self, "time_jump_max")
        _check(self, "resync_samples", isinstance(self.resync_samples, int)
               and not isinstance(self.resync_samples, bool) and self.resync_samples >= 1,
               "an integer >= 1")


# -------------------------------------------------------------------- the driver-intent estimator

_EXTRAPOLATIONS = ("ramp", "hold")


@dataclass(frozen=True)
class IntentParams:
    """Settings of :class:`IntentEstimator`."""

    b_dr_fraction: float = 0.8
    """Share of b_eq due to the driver's arms, ``b_dr = b_dr_fraction * b_eq`` [-]."""
    theta_std: float = 0.002
    """Measurement noise of the wheel angle [rad]."""
    theta_dot_std: float = 0.01
    """Measurement noise of the wheel rate [rad/s]."""
    intent_accel_psd: float = 0.3
    """Spectral density of the intent's acceleration ``th_d''`` [rad/s^2 / sqrt(Hz)],
    i.e. process noise [rad^2/s^3]; larger tracks faster and noisier."""
    model_torque_psd: float = 0.05
    """Spectral density of the unmodelled torque on the column [Nm / sqrt(Hz)] (model error
    of (7))."""
    extrapolation: str = "ramp"
    """"ramp": continue th_d's rate with decay; "hold": keep th_d constant."""
    rate_decay_time: float = 1.0
    """Decay time constant of the intent's rate over the horizon, for "ramp" [s]."""
    rate_threshold: float = 2.0
    """For "ramp", the rate is extrapolated only beyond this many of its standard
    deviations (soft threshold) [-], so noise on a steady wheel does not become a
    predicted lane change; 0 extrapolates the raw estimate."""
    max_gap: float = 0.1
    """A longer gap between measurements [s] (or a non-increasing time) restarts the filter."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _nonnegative(self, "rate_threshold")
        _positive(self, "theta_std", "theta_dot_std", "intent_accel_psd", "model_torque_psd",
                  "rate_decay_time", "max_gap")
        if not 0.0 <= self.b_dr_fraction <= 1.0:
            raise ValueError(f"IntentParams.b_dr_fraction = {self.b_dr_fraction!r}: "
                             "expected 0 <= b_dr_fraction <= 1")
        if self.extrapolation not in _EXTRAPOLATIONS:
            raise ValueError(f"IntentParams.extrapolation = {self.extrapolation!r}: "
                             f"expected one of {_EXTRAPOLATIONS}")


# -------------------------------------------------- online identification of the column model (7)

MAX_PROBE_AMPLITUDE = 0.2
"""Largest probing torque allowed [Nm] (at most 0.2 Nm; the probe is off by default)."""


@dataclass(frozen=True)
class IdentificationParams:
    """What every identification method has: the prior and its bounds, the output filter,
    the learning gates common to both, and the optional probing torque.

    Not used on its own: :class:`RLSIdentificationParams` and
    :class:`ProbeIdentificationParams` are the records of the two methods. The priors are
    the paper's Table 3.
    """

    method: ClassVar[str] = ""
    """Name of the method the record configures (:func:`make_identifier`)."""

    J_eq_prior: float = 0.5
    """Prior equivalent inertia J_eq of (7) [kg m^2]."""
    b_eq_prior: float = 2.5
    """Prior equivalent damping b_eq of (7) [Nm s/rad]."""
    k_eq_prior: float = 6.25
    """Prior equivalent stiffness k_eq of (7) [Nm/rad]."""
    bound_rel: float = 0.5
    """Estimates are clipped to ``prior * (1 - bound_rel) .. prior * (1 + bound_rel)`` [-]."""
    speed_min: float = 0.0
    """Learn only above this vehicle speed [m/s], when the speed is passed (0: no condition)."""
    quiet_time: float = 0.0
    """After ``|tau_c|`` last exceeded the learning gate's largest torque, wait this long
    before learning [s] (the driver's intent settles after an intervention)."""
    output_time: float = 1.0
    """Time constant of the first-order filter on the output estimate [s]."""
    max_gap: float = 0.1
    """A gap between measurements longer than this [s] (or a non-increasing time)
    restarts the filters [s]."""
    probe_amplitude: float = 0.0
    """Amplitude of an optional sinusoidal probing torque [Nm], at most 0.2 Nm; 0 is off.
    See :func:`~steerguard.control.identification.estimate.probe_torque`."""
    probe_frequency: float = 1.0
    """Frequency of the probing torque [Hz]."""
    probe_frequency_2: float = 0.0
    """Frequency of a second tone of the probing torque [Hz]; 0: one tone. One sine only
    gives the gain and phase at one frequency (two equations for three parameters); two
    tones determine J_eq, b_eq and k_eq. The two tones share ``probe_amplitude``."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _positive(self, "J_eq_prior", "b_eq_prior", "k_eq_prior", "output_time",
                  "probe_frequency", "max_gap")
        _nonnegative(self, "speed_min", "probe_amplitude", "probe_frequency_2", "quiet_time")
        name = type(self).__name__
        if not 0.0 < self.bound_rel < 1.0:
            raise ValueError(f"{name}.bound_rel = {self.bound_rel!r}: "
                             "expected 0 < bound_rel < 1")
        if self.probe_amplitude > MAX_PROBE_AMPLITUDE:
            raise ValueError(f"{name}.probe_amplitude = {self.probe_amplitude!r}:"
                             f" expected at most {MAX_PROBE_AMPLITUDE} Nm")

    @property
    def prior(self) -> np.ndarray:
        """``[J_eq, b_eq, k_eq]`` of the prior [kg m^2, Nm s/rad, Nm/rad]."""
        return np.array([self.J_eq_prior, self.b_eq_prior, self.k_eq_prior])

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of ``[J_eq, b_eq, k_eq]`` [kg m^2, Nm s/rad, Nm/rad]."""
        return self.prior * (1.0 - self.bound_rel)

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of ``[J_eq, b_eq, k_eq]`` [kg m^2, Nm s/rad, Nm/rad]."""
        return self.prior * (1.0 + self.bound_rel)

    @classmethod
    def from_steering(cls, p: SteeringParams, **kw):
        """Settings with the prior taken from the controller's model (7).

        Parameters
        ----------
        p : SteeringParams
            The controller's J_eq [kg m^2], b_eq [Nm s/rad], k_eq [Nm/rad] become the prior.
        **kw
            Other fields of the record.
        """
        return cls(J_eq_prior=p.J_eq, b_eq_prior=p.b_eq, k_eq_prior=p.k_eq, **kw)


@dataclass(frozen=True)
class RLSIdentificationParams(IdentificationParams):
    """Settings of :class:`~steerguard.control.identification.rls.RLSIdentifier`: the
    regression (7') on state-variable-filtered signals, learning while the corrective
    torque excites it; the priors are the paper's Table 3."""

    method: ClassVar[str] = "rls"

    forgetting: float = 0.995
    """Directional forgetting factor per informative sample [-] (0.995 at 100 Hz: the
    information along the current regressor has a memory of about 2 s)."""
    prior_std_rel: float = 0.5
    """Standard deviation of the prior, relative to the prior value [-]; sets the
    regularisation (weak: a few informative samples outweigh it)."""
    residual_std: float = 0.05
    """Expected standard deviation of the equation error of (7') [Nm] (noise, model
    error); scales the prior's weight and ``info_min``."""
    tau_c_min: float = 0.3
    """Learn only while ``|tau_c|`` is at least this [Nm] (the corrective torque is what
    excites the map from tau_c to theta)."""
    tau_c_max: float = 0.0
    """Learn only while ``|tau_c|`` is at most this [Nm] (0: no condition). With a probing
    torque, a value just above ``probe_amplitude`` learns from the probe alone, not from
    interventions, during which a driver who yields changes his intent (and so d in
    (7')) by several Nm (measured in the paper case: the fit's k_eq off by -85 %)."""
    theta_dot_min: float = 0.0
    """Learn only while ``|theta_dot|`` is at least this [rad/s] (0: no condition)."""
    info_min: float = 2.0
    """``confident`` once the smallest eigenvalue of the data information matrix, in
    prior-scaled parameters, is at least this [Nm^2]. With ``residual_std`` sigma the
    relative standard error of the worst direction is about ``sigma / sqrt(info_min)``
    (0.05 / sqrt(2) = 3.5 %)."""
    filter_time: float = 0.05
    """Time constant T_f of the state-variable filter's low-pass part [s]; after a
    (re)start learning waits ``6 filter_time`` for the filter's start transient."""
    highpass_time: float = 0.0
    """Time constant T_h of an optional high-pass part of the state-variable filter [s];
    0 (default) disables it. An alternative to ``offset_std`` for a steady driver torque,
    but its slow tail carries a preceding lane change into the fit (measured: up to 9 %
    error in J_eq with T_h = 2 s against 3 % without)."""
    offset_std: float = 1.0
    """Prior standard deviation of a steady driver torque ``d`` in (7') [Nm], estimated
    alongside J_eq, b_eq, k_eq and re-learned in every intervention (a steady intent
    off centre, e.g. on a curve); 0 leaves it out of the regression."""

    def __post_init__(self) -> None:
        super().__post_init__()
        name = type(self).__name__
        if self.tau_c_max != 0.0 and not self.tau_c_max >= self.tau_c_min:
            raise ValueError(f"{name}.tau_c_max = {self.tau_c_max!r}: expected "
                             "0 (no condition) or at least tau_c_min")
        _positive(self, "prior_std_rel", "residual_std", "filter_time")
        _nonnegative(self, "tau_c_min", "theta_dot_min", "info_min", "highpass_time",
                     "offset_std", "tau_c_max")
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"{name}.forgetting = {self.forgetting!r}: "
                             "expected 0 < forgetting <= 1")
        if 0.0 < self.highpass_time <= 2.0 * self.filter_time:
            raise ValueError(f"{name}.highpass_time = {self.highpass_time!r}: "
                             "expected 0 (off) or well above filter_time")


@dataclass(frozen=True)
class ProbeIdentificationParams(IdentificationParams):
    """Settings of :class:`~steerguard.control.identification.probe.ProbeIdentifier`: the
    frequency response of (7') at the two tones of a small probing torque, learned only
    while no intervention is under way.

    The defaults are the closed-loop configuration the controller uses: a two-tone probe
    of 0.2 Nm at 0.8 and 1.6 Hz, learning only while ``|tau_c|`` stays within the probe
    (no intervention) and 2 s after an intervention, from 2.5 s blocks sliding by 0.5 s,
    weighted by their unexplained wheel motion and their drift (blocks with up to 30 %
    unexplained motion and a drift up to 3 times the probe's response count; drift:
    quadratic plus the block's fundamental), the wheel's response to the torque other
    than the tones taken out first (``input_compensation``), confident once the latest 3
    running fits agree within 10 %, the output filtered with 0.3 s. Measured on 56
    simulated drivers 30-50 % off: docs/drivers.md. ``probe_amplitude = 0`` learns
    nothing (the prior is kept).
    """

    method: ClassVar[str] = "probe"

    quiet_time: float = 2.0
    """After ``|tau_c|`` last exceeded ``tau_c_max``, wait this long before learning [s]."""
    output_time: float = 0.3
    """Time constant of the first-order filter on the output estimate [s]."""
    probe_amplitude: float = 0.2
    """Amplitude of the two-tone probing torque [Nm], at most 0.2 Nm; 0: no probe, and
    nothing is learned."""
    probe_frequency: float = 0.8
    """Frequency of the probe's first tone [Hz]."""
    probe_frequency_2: float = 1.6
    """Frequency of the probe's second tone [Hz], not ``probe_frequency``."""

    probe_margin: float = 0.05
    """Learn only while ``|tau_c|`` is at most ``probe_amplitude`` plus this [Nm]: from
    the probe alone, not from interventions, during which a driver who yields changes his
    intent (and so d in (7')) by several Nm (measured in the paper case: a regression's
    k_eq off by -85 %)."""
    settle_time: float = 6.0 * 0.05
    """After a (re)start of the measurements (the first one, or a gap), wait this long
    before learning [s] (6 x 0.05 s, written so to keep the float the earlier settings
    gave)."""
    block_time: float = 2.5
    """Length of one demodulation block [s] (a whole number of periods of both tones:
    2.5 s is 2 and 4 periods of 0.8 and 1.6 Hz)."""
    block_hop: float = 0.5
    """A block is demodulated every ``block_hop`` [s] over the last ``block_time`` of
    contiguous data (sliding, overlapping blocks), so no probe data is lost to where a
    block happens to start; 0 (or ``block_time``): back-to-back blocks."""
    residual_max: float = 0.3
    """A block is used only if the wheel motion its fit (tones plus a drift, see
    ``drift_fundamental``) leaves unexplained has an RMS of at most this fraction of the
    first tone's amplitude [-]: the driver did something else during the block."""
    blocks_min: int = 1
    """``confident`` after usable blocks covering this many block lengths of data [-]
    (with overlapping blocks, ``blocks_min * block_time / block_hop`` blocks)."""
    block_forgetting: float = 0.9
    """Weight of the earlier blocks' sums, per block length of new usable data [-] (per
    new block when ``block_hop == block_time``)."""
    agree_fits: int = 3
    """``confident`` needs the latest this many running fits to agree within 10 % [-]; 0:
    one block length's worth (``blocks_min * block_time / block_hop``)."""
    drift_fundamental: bool = True
    """The drift model of a block is a quadratic plus a sinusoid at the block's
    fundamental frequency ``1 / block_time`` (0.4 Hz for 2.5 s), not the quadratic alone
    (the driver's lane keeping moves the wheel slowly but not quadratically) [-]."""
    residual_weighting: bool = True
    """Weight each usable block's phasors by ``1 / max(r, 0.01)^2``, ``r`` its unexplained
    wheel motion relative to the first tone's response, so a block in which the driver
    moved the wheel counts less instead of all or nothing [-]."""
    drift_weighting: bool = True
    """With ``residual_weighting``: count the block's drift (the driver's own slow
    steering, less its mean) as unexplained motion in its weight too [-]. A driver who
    corrects his lane during a block also answers the probe through the car's motion,
    coherently (so not in the residual), lowering the apparent k_eq and b_eq by 5-10 %
    (measured, docs/drivers.md); quiet blocks then count most."""
    drift_max: float = 3.0
    """With ``drift_weighting``: a block whose drift (RMS, less its mean) is more than
    this multiple of the first tone's response is not used at all [-]; 0: no limit (such
    blocks only weigh little)."""
    input_compensation: bool = True
    """Before a block's tones are read, take out of the wheel angle its response, by the
    current fit, to the torque that is not the tones (a probe faded or held by the safety
    layer on a bad measurement, the MPC's own small torque) [-]. Without it, its
    transient leaks into the phasors (measured: 1 % NaN measurements, k_eq up to 27 % off;
    with it, within 9 % over six seeds). Its price: where the driver's lane keeping, not
    the arms, answers the MPC's torque, it takes out too much (the drivers study's median
    error 2.2 % against 1.6 % without; docs/drivers.md)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        name = type(self).__name__
        _nonnegative(self, "probe_margin", "settle_time")
        if self.probe_frequency_2 <= 0.0 or self.probe_frequency_2 == self.probe_frequency:
            raise ValueError(f"{name}.probe_frequency_2 = {self.probe_frequency_2!r}: the "
                             "probe method needs a second tone, at another frequency")
        if not (self.block_time * min(self.probe_frequency, self.probe_frequency_2) >= 1.0
                and self.block_time <= 60.0):
            raise ValueError(f"{name}.block_time = {self.block_time!r}: "
                             "expected at least one period of the lower tone and at most 60 s")
        _positive(self, "residual_max")
        if not (isinstance(self.blocks_min, int) and self.blocks_min >= 1):
            raise ValueError(f"{name}.blocks_min = {self.blocks_min!r}: "
                             "expected an integer >= 1")
        if self.drift_fundamental and min(
                abs(self.block_time * f - 1.0)
                for f in (self.probe_frequency, self.probe_frequency_2)) < 1e-6:
            raise ValueError(f"{name}.drift_fundamental: the block's "
                             "fundamental 1 / block_time is one of the probe's tones")
        if not 0.0 <= self.block_hop <= self.block_time:
            raise ValueError(f"{name}.block_hop = {self.block_hop!r}: "
                             "expected 0 (back-to-back blocks) up to block_time")
        if self.drift_weighting and not self.residual_weighting:
            raise ValueError(f"{name}.drift_weighting needs "
                             "residual_weighting (it adds to the weight's residual)")
        if not (math.isfinite(self.drift_max) and self.drift_max >= 0.0):
            raise ValueError(f"{name}.drift_max = {self.drift_max!r}: "
                             "expected 0 (no limit) or a positive multiple")
        if not (isinstance(self.agree_fits, int) and self.agree_fits >= 0):
            raise ValueError(f"{name}.agree_fits = {self.agree_fits!r}: "
                             "expected an integer >= 0")
        if not 0.0 < self.block_forgetting <= 1.0:
            raise ValueError(f"{name}.block_forgetting = "
                             f"{self.block_forgetting!r}: expected 0 < value <= 1")

    @property
    def tau_c_max(self) -> float:
        """Largest ``|tau_c|`` learned from [Nm]: ``probe_amplitude + probe_margin``."""
        return self.probe_amplitude + self.probe_margin


# ------------------------------------------------------------------------- the angle-MPC baseline

@dataclass(frozen=True)
class AngleMPCParams:
    """Settings of the angle MPC and its low-level torque loop (module docstring)."""

    Q: float = 1.0e5
    """Weight on the correction (delta_i - delta_drv)^2 [1/rad^2]."""
    R: float = 1.0e5
    """Weight on the correction's change per step [1/rad^2]."""
    M: float = 1.0e4
    """Linear penalty on the slack of the lateral bounds [1/m]."""
    dv_max: float = 0.05
    """Largest road-wheel angle correction |delta - delta_drv| [rad]."""
    ddelta_max: float = 0.05
    """Road-wheel angle rate limit of the plan [rad/s]."""
    Kp: float = 20.0
    """Low-level loop: proportional gain on the steering-wheel angle error [Nm/rad]."""
    Kd: float = 2.0
    """Low-level loop: derivative gain on the steering-wheel rate error [Nm s/rad]."""
    deadband: float = 1.0e-3
    """Correction |delta_0 - delta_drv| below which the torque loop is off [rad]."""
    compensate_torque: bool = True
    """Estimate the driver's angle as theta - tau_applied / k_eq (else the measured theta)."""
    one_sided: bool = True
    """The loop's torque never opposes the plan's correction (no push toward the danger
    when the driver out-steers the reference); False: a plain PD servo."""
    substeps: int = 10
    """Euler substeps of (7) per Ts when the loop predicts the column [-]."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _nonnegative(self, "Q", "R", "M", "Kp", "Kd", "deadband")
        _positive(self, "dv_max", "ddelta_max")
        _check(self, "substeps", isinstance(self.substeps, int)
               and not isinstance(self.substeps, bool) and self.substeps >= 1,
               "an integer >= 1")


# --------------------------------------------------------------------- the sweep report's classes

@dataclass(frozen=True)
class ClassifyParams:
    """Thresholds of the classification (the sweep file's ``[report]`` may set the first
    two)."""

    margin_m: float = 5.0
    """"Safe with margin" needs the EV's CoG at least this far [m] along the road from a
    TV's safety box whenever its body was more than 0.1 m into that TV's lane (one car
    length: at the paper case's 9.4 m/s closing speed about half a second)."""
    margin_s: float = 1.0
    """... and at least this time [s] from a box at the current speeds whenever the EV was
    in a TV's lane: the MPC's horizon (N Ts = 1 s), and with the box's own 1 s time gap
    about 2 s to collision. A lane change that ends 5-10 m ahead of a box closing at
    10 m/s is safe only because the TV brakes; the controller, which does not count on
    that (docs/equations.md section 9), acts then, and that is not needless."""
    min_distance_m: float = 0.5
    """... and the EV's body at least this far [m] from every TV's body at all times."""
    action_nm: float = 0.05
    """|tau_c| [Nm] above which the assistance counts as acting (the summaries'
    intervention threshold)."""
    close_time_s: float = 0.5
    """A failure's TV was "too close at the start" when the EV's body, at its lateral speed
    at the intervention's start, was within this time [s] of entering the TV's lane (the
    driver needs 0.3 s to react to the torque, and the torque 0.1 s per 0.5 Nm)."""

    onset_s: float = 1.5
    """A failure's intervention had a "late onset" when it started less than this time [s]
    before the EV's body would enter the TV's lane at its lateral speed then: the
    compliant driver's 0.3 s reaction and 0.5 s blend plus 0.7 s of torque ramp at 5 Nm/s
    to the 3.5 Nm of the paper case. The MPC starts when its 1 s prediction, which
    assumes the driver lets go of his intent, violates the bounds; the driver keeps
    steering for those 0.8 s."""

    def __post_init__(self) -> None:
        for k in ("margin_m", "margin_s", "min_distance_m", "action_nm", "close_time_s",
                  "onset_s"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"ClassifyParams.{k} = {v!r}: expected a number >= 0")

    @classmethod
    def from_report(cls, report: dict) -> ClassifyParams:
        """The thresholds a sweep's ``[report]`` table sets (defaults elsewhere)."""
        kw = {k: float(report[k]) for k in ("margin_m", "margin_s", "min_distance_m")
              if k in report}
        return cls(**kw)
