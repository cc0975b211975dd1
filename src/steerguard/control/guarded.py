"""A controller wrapped by measurement validation and the safety monitor.

:class:`GuardedController` implements the :class:`~steerguard.control.base.Controller`
protocol, so the simulation loop steps it like any controller:

    observation -> MeasurementValidator -> inner controller -> SafetyMonitor -> moves

Whatever the inner controller does (raises, returns NaN, the wrong shape, not a
Command), the moves it returns are finite and within the monitor's limits.

Built with ``monitor=None`` it is validation only, for a loop whose actuator passes every
command through a monitor of its own at the actuator rate (the simulator's EPS,
:mod:`steerguard.sim.eps`; a CAN node): the moves are then the inner controller's, made
finite (a missing or non-finite move, or a step without the inner controller, asks for
0 Nm), and limiting and fading them is that monitor's job alone -- one mechanism, not two
monitors in series.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..state import Command, Observation, StepInfo, X
from .base import Controller, ControllerReport
from .guard import MonitorOutput, SafetyMonitor
from .validation import MeasurementValidator, ValidationResult

__all__ = ["GuardedStepInfo", "GuardedController"]

_DEFAULT = object()  # GuardedController(monitor=...) not given: a default SafetyMonitor


@dataclass(frozen=True)
class GuardedStepInfo(StepInfo):
    """:class:`~steerguard.state.StepInfo` of the inner controller (copied field by field
    when it ran), plus what validation and the monitor did.

    ``status`` is the inner controller's, or "fallback-ramp" when it was not stepped
    (observation rejected or faded out), raised, or returned garbage.
    """

    inner: StepInfo | None = None
    """The inner controller's own info, None when it did not run or returned garbage."""
    validation: ValidationResult | None = None
    """The validator's verdict on the observation."""
    monitor: tuple[MonitorOutput, ...] = ()
    """The monitor's output for each move (empty without a monitor)."""
    requested: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Moves asked for before the monitor [Nm] (NaN where the inner controller gave none)."""

    @property
    def limited(self) -> bool:
        """Whether the monitor clipped any move."""
        return any(m.limited for m in self.monitor)

    @property
    def overridden(self) -> bool:
        """Whether the driver override was latched at any move."""
        return any(m.overridden for m in self.monitor)


class GuardedController(Controller):
    """Validate, step the inner controller, and pass each move through the monitor.

    The inner controller's moves are held ``mpc.Ts`` each; move ``k`` of the command for
    an observation at ``t`` is filtered at time ``t + k Ts``, with the driver torque,
    speed and activity of that observation. (A loop that has fresher driver torque at
    the actuator rate builds it with ``monitor=None`` and filters each actuator step
    itself, as the simulator does; the monitor works for any step.)

    Parameters
    ----------
    controller : Controller
        The inner controller (its ``mpc`` gives Ts and the number of moves per step).
    validator : MeasurementValidator, optional
        Defaults to one with default ranges.
    monitor : SafetyMonitor or None, optional
        Defaults to one with default limits; None: no monitor here (see the module
        docstring), the caller's actuator filters every move.
    """

    def __init__(self, controller, validator: MeasurementValidator | None = None,
                 monitor: SafetyMonitor | None = _DEFAULT) -> None:
        self.controller = controller
        self.mpc = controller.mpc
        self.validator = validator if validator is not None else MeasurementValidator()
        self.monitor = SafetyMonitor() if monitor is _DEFAULT else monitor
        self._t_next: float | None = None  # time after the last move sent [s]
        self._last = 0.0  # last move returned [Nm]

    @property
    def kind(self) -> str:
        """The inner controller's kind."""
        return self.controller.kind

    def observe(self, t: float, theta: float, theta_dot: float, tau_c: float,
                tau_d: float = math.nan, vx: float | None = None) -> None:
        """Pass one EPS measurement to the inner controller (see
        :meth:`~steerguard.control.base.Controller.observe` for the parameters)."""
        self.controller.observe(t, theta, theta_dot, tau_c, tau_d, vx)

    def report(self) -> ControllerReport:
        """The inner controller's report."""
        return self.controller.report()

    def reset(self) -> None:
        """Reset the inner controller, the validator and the monitor (a new run)."""
        self.controller.reset()
        self.validator.reset()
        if self.monitor is not None:
            self.monitor.reset()
        self._t_next = None
        self._last = 0.0

    def step(self, obs: Observation) -> Command:
        """Return ``mpc.moves_per_solve`` moves, each held ``mpc.Ts``, all monitored.

        Parameters
        ----------
        obs : Observation
            The raw measurement (may be invalid in any way).

        Returns
        -------
        Command
            Finite moves within the monitor's limits (without a monitor: finite); ``info``
            is a GuardedStepInfo. Never raises, unless the inner controller's ``reset``
            does.
        """
        n, ts = self.mpc.moves_per_solve, self.mpc.Ts
        res = self.validator.check(obs)
        clean = res.obs
        t_raw = _float(getattr(obs, "t", math.nan))
        if clean is not None:
            t0 = clean.t
        elif math.isfinite(t_raw) and (self._t_next is None or t_raw > self._t_next - ts):
            t0 = t_raw
        else:  # no usable time: continue our own clock, so the monitor can still fade
            t0 = self._t_next if self._t_next is not None else 0.0

        inner_info = None
        message = ""
        requested = np.full(n, math.nan)
        if clean is None:
            message = f"validation: {res.action}"
        else:
            if math.isnan(clean.tau_applied):
                # The MPC's u_{-1} must be what was sent, not what it asked for.
                sent = self._last if self.monitor is None else self.monitor.last_output
                clean = replace(clean, tau_applied=sent)
            try:
                cmd = self.controller.step(clean)
                moves = np.asarray(cmd.moves, dtype=float).reshape(-1)
                if not isinstance(cmd.info, StepInfo):
                    raise TypeError(f"info is {type(cmd.info).__name__}, not StepInfo")
                if not math.isclose(_float(cmd.dt), ts, rel_tol=1e-9):
                    raise ValueError(f"moves held {cmd.dt!r} s, expected Ts = {ts} s")
                k = min(n, moves.size)
                requested[:k] = moves[:k]  # missing moves stay NaN: the monitor fades
                inner_info = cmd.info
            except Exception as e:  # a failing controller must not stop the torque path
                message = f"controller: {type(e).__name__}: {e}"

        stepped = inner_info is not None
        tau_d = clean.tau_d if clean is not None else _float(getattr(obs, "tau_d", math.nan))
        vx = clean.state[X.VX] if clean is not None else _vx(obs)
        active = bool(clean.active) if stepped else False
        if self.monitor is None:
            outs = ()
            ok = np.isfinite(requested) if stepped else np.zeros(n, dtype=bool)
            moves = np.where(ok, requested, 0.0)  # 0 Nm: let go; the actuator's monitor fades
        else:
            outs = tuple(
                self.monitor.filter(t0 + k * ts, requested[k] if stepped else 0.0, tau_d, vx,
                                    active)
                for k in range(n)
            )
            moves = np.array([m.torque for m in outs])
        self._t_next = t0 + n * ts
        self._last = float(moves[-1])

        base = {name: getattr(inner_info, name) for name in _STEP_INFO_FIELDS} if stepped \
            else {"status": "fallback-ramp"}
        reasons = ",".join(sorted({m.reason for m in outs} - {"ok"}))
        notes = [x for x in (base.get("message", ""), message,
                             f"validation: {res.action}" if stepped and not res.ok else "",
                             f"monitor: {reasons}" if reasons else "") if x]
        base["message"] = "; ".join(notes)
        info = GuardedStepInfo(**base, inner=inner_info, validation=res, monitor=outs,
                               requested=requested)
        return Command(moves, ts, info)


_STEP_INFO_FIELDS = tuple(f.name for f in fields(StepInfo))
"""The field names of StepInfo, looked up once (``fields()`` costs microseconds a step)."""


def _float(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _vx(obs) -> float:
    try:
        return float(np.asarray(obs.state, dtype=float).reshape(-1)[X.VX])
    except Exception:
        return math.nan
