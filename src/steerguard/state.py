"""The one named layout of the augmented state vector, and the records the controller
exchanges with the world: :class:`Observation` in, :class:`Command` out.

Used by the models, the OCP, the logs and the plots alike (docs/architecture.md, habit 3).
"""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

__all__ = [
    "X",
    "STATE_FIELDS",
    "NX",
    "StateField",
    "TargetObservation",
    "Observation",
    "StepInfo",
    "Command",
    "ControllerReport",
    "DriverReport",
    "eps_sample_doc",
]


class X(IntEnum):
    """Index of each component of the augmented state zeta (docs/equations.md section 3)."""

    VX = 0
    VY = 1
    R = 2
    EPSI = 3
    EY = 4
    S = 5
    THETA = 6
    THETA_DOT = 7


@dataclass(frozen=True)
class StateField:
    """Name, unit and plot label of one state component."""

    index: int
    name: str
    unit: str
    label: str


STATE_FIELDS: tuple[StateField, ...] = (
    StateField(X.VX, "vx", "m/s", "longitudinal speed $v_x$ [m/s]"),
    StateField(X.VY, "vy", "m/s", "lateral speed $v_y$ [m/s]"),
    StateField(X.R, "r", "rad/s", "yaw rate $r$ [rad/s]"),
    StateField(X.EPSI, "epsi", "rad", "heading error $e_\\psi$ [rad]"),
    StateField(X.EY, "ey", "m", "lateral position $e_y$ [m]"),
    StateField(X.S, "s", "m", "arc length $s$ [m]"),
    StateField(X.THETA, "theta", "rad", "steering-wheel angle $\\theta$ [rad]"),
    StateField(X.THETA_DOT, "theta_dot", "rad/s", "steering-wheel rate $\\dot\\theta$ [rad/s]"),
)
NX = len(STATE_FIELDS)
"""Length of the augmented state [-]."""
NXI = 6
"""Length of the vehicle state xi (the first NXI components) [-]."""


@dataclass(frozen=True)
class TargetObservation:
    """What the sensors report of one target vehicle (TV)."""

    id: int
    """Track id [-]."""
    s: float
    """Arc length of its CoG along the EV's reference (starting-lane) centre line [m]."""
    v: float
    """Speed along the road [m/s]."""
    lane: int
    """Lane of its CoG, relative to the EV's starting lane (+1 left, -1 right) [-]."""
    age: float = 0.0
    """Time since this track was last measured [s]."""
    ey: float | None = None
    """Lateral offset of its CoG from the reference line [m], positive to the left; None:
    the centre of ``lane``."""
    length: float | None = None
    """Its length [m]; None: the EV's (``VehicleParams.length``)."""
    width: float | None = None
    """Its width [m]; None: the EV's (``VehicleParams.width``)."""


@dataclass(frozen=True)
class Observation:
    """One measurement of the world, as a car's sensors give it, at time ``t``."""

    t: float
    """Time [s]."""
    state: np.ndarray
    """Measured augmented state zeta, laid out as :class:`X` (SI units per STATE_FIELDS)."""
    kappa: float = 0.0
    """Road curvature at the EV [1/m]."""
    tau_d: float = 0.0
    """Driver torque from the EPS torque sensor [Nm]."""
    targets: tuple[TargetObservation, ...] = ()
    """Tracked target vehicles."""
    active: bool = True
    """Whether the assistance is switched on (driver setting, system state)."""
    tau_applied: float = float("nan")
    """Corrective torque the EPS applied last [Nm], as it reports it; NaN when unknown (the
    controller then takes its own last move as u_{-1})."""


@dataclass(frozen=True)
class StepInfo:
    """Per-solve diagnostic record returned with every :class:`Command`."""

    status: str
    """"ok", "inactive", "fallback-shift", "fallback-ramp", "max-iter", ... ."""
    iterations: int = 0
    """Solver iterations (SQP steps for RTI) [-]."""
    cost: float = float("nan")
    """Optimal cost (13a) [-]."""
    slack: float = 0.0
    """Slack eps of (13e) [m]."""
    solve_ms: float = 0.0
    """Wall time of the solve [ms]."""
    ey_min: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Lower lateral bound per prediction index 0..N [m] (index 0 is not constrained)."""
    ey_max: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Upper lateral bound per prediction index 0..N [m]."""
    plan_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Planned torques u_0..u_{N-1} [Nm]."""
    plan_x: np.ndarray = field(default_factory=lambda: np.zeros((0, NX)))
    """Predicted states zeta_0..zeta_N, shape (N+1, NX)."""
    message: str = ""
    """Why a fallback happened, or what the solver said."""

    @property
    def fallback(self) -> bool:
        """Whether the command came from a fallback rather than a fresh solution."""
        return self.status.startswith("fallback")


@dataclass(frozen=True)
class Command:
    """The controller's output: torques to apply in turn, each held for ``dt``."""

    moves: np.ndarray
    """Corrective torques tau_c [Nm], applied one after the other."""
    dt: float
    """How long each move is held [s]."""
    info: StepInfo


@dataclass(frozen=True)
class ControllerReport:
    """What a controller is, and what an adapting one ended a run with."""

    kind: str
    """Its registered kind ("rti", "exact", "none", "angle-mpc", ...)."""
    prediction: str | None = None
    """The prediction model of (7): "paper" or "intent"; None for controllers without it."""
    identified: dict | None = None
    """``{"J_eq", "b_eq", "k_eq"}`` of its final online estimate [kg m^2, Nm s/rad,
    Nm/rad]; None when it does not identify."""
    probe_nm: float = 0.0
    """Amplitude of the identification probe it adds to its moves [Nm]; 0: none. The
    summary does not count the probe as an intervention."""
    history: dict | None = None
    """Per solve: ``t`` [s], the model's ``J_eq``, ``b_eq``, ``k_eq``, ``confident`` and
    the predicted driver torque ``w0`` [Nm]; None when it keeps none."""


@dataclass(frozen=True)
class DriverReport:
    """What a simulated driver did in a run (None where a driver model does not say)."""

    amplitude_rad: float | None = None
    """Amplitude of his lane-change steering [rad] (0 when he keeps his lane)."""
    felt_s: float | None = None
    """When he first felt the corrective torque [s]."""
    yield_s: float | None = None
    """When he gave up his manoeuvre [s]."""
    resist_s: float | None = None
    """When he started pushing against the assistance [s]."""
    target_lane: int | None = None
    """The lane he steered to at the end [-]."""
    arm: dict | None = None
    """His relaxed arms: ``k`` [Nm/rad], ``b`` [Nm s/rad], ``J`` [kg m^2], ``comp`` [-]."""
    max_arm_stiffness: float | None = None
    """Largest arm stiffness he reached (co-contraction) [Nm/rad]."""


_EPS_SAMPLE = {
    "t": ("float", "Time [s]."),
    "theta": ("float", "Measured steering-wheel angle [rad]."),
    "theta_dot": ("float", "Measured steering-wheel rate [rad/s]."),
    "tau_c": ("float", "Corrective torque the EPS applied over the interval that ends at "
                       "``t`` [Nm] (any probing torque included)."),
    "tau_d": ("float", "Driver torque from the torque sensor [Nm] (NaN when unknown)."),
    "vx": ("float or None", "Vehicle speed [m/s], None when unknown."),
    "speed": ("float or None", "Vehicle speed [m/s], None when unknown."),
}


def eps_sample_doc(fn):
    """Fill ``{eps_sample}`` in ``fn``'s docstring with numpydoc entries for the parameters
    of one EPS measurement that ``fn`` takes (``t``, ``theta``, ``theta_dot``, ``tau_c``,
    ``tau_d``, ``vx`` or ``speed``): one text for every estimator's ``update`` and every
    controller's ``observe``.

    Parameters
    ----------
    fn : callable
        The function whose docstring holds the placeholder on a line of its own.
    """
    doc = fn.__doc__ or ""
    m = re.search(r"^( *)\{eps_sample\}$", doc, re.M)
    if m:
        ind = m.group(1)
        names = [n for n in inspect.signature(fn).parameters if n in _EPS_SAMPLE]
        text = "\n".join(f"{ind}{n} : {_EPS_SAMPLE[n][0]}\n{ind}    {_EPS_SAMPLE[n][1]}"
                          for n in names)
        fn.__doc__ = doc[:m.start()] + text + doc[m.end():]
    return fn
