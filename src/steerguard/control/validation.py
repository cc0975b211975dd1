"""Measurement validation in front of the controller.

:meth:`MeasurementValidator.check` looks at every :class:`~steerguard.state.Observation`
before the controller sees it and returns a cleaned observation (or none) with an
action and a diagnostic record per finding. It never raises: whatever arrives, the
control loop gets a defined answer. Only the constructor of :class:`ValidationParams`
raises (``ValueError`` naming the field).

Defined behaviour per fault (the overall ``action`` is the most severe one found):

=================================================  ===============  ==================
fault                                              code             action
=================================================  ===============  ==================
``t`` NaN/inf                                      time-nonfinite   reject
``t`` earlier than the last accepted time          time-backwards   reject
``t`` later by more than ``time_jump_max``          time-jump        reject
``t`` equal to the last accepted time              time-repeat      reject
``resync_samples`` rejected jumps in a new clock   time-resync      hold (restart)
EV state wrong shape / not numeric                 state-shape      hold, then fade-out
EV state or ``kappa`` NaN/inf                      nonfinite        hold, then fade-out
EV state or ``kappa`` out of physical range        out-of-range     hold, then fade-out
no valid EV state for longer than ``hold_time``    hold-expired     fade-out
driver torque ``tau_d`` NaN/inf/out of range       nonfinite / ...  fade-out
``active`` not a bool                              bad-type         fade-out
``tau_applied`` inf or out of range (NaN is fine)  nonfinite / ...  ignore-field
``targets`` not iterable                           bad-type         ignore-tv
TV with a bad field, out of range, or stale        see below        ignore-tv (+coast)
TV ``ey`` non-finite, ``length``/``width`` <= 0    nonfinite / ...  ignore-tv (+coast)
TV seen before, missing or bad now, still fresh    tv-missing       coast-tv
TV missing for longer than ``tv_max_age``          tv-lost          ignore-tv
any unexpected error inside the validator          internal-error   fade-out
=================================================  ===============  ==================

*reject*: the observation is discarded (``obs`` is None) and the validator's memory is
untouched; *hold*: the last valid EV state is reused (its ``s`` advanced at constant
speed, as the prediction of docs/equations.md section 9 does) for at most ``hold_time``;
*fade-out*: ``obs`` is None and the caller ramps the torque to zero (ISO 11270: on
failure, fade out and tell the driver); *ignore-tv*: that TV measurement is dropped;
*coast-tv*: the track's last good measurement is predicted at constant speed, with its
age growing, until it exceeds
``tv_max_age`` -- a TV briefly lost by the sensor is not a TV that went away, and
forgetting it would drop the protection exactly when a dropout happens.

*restart* (clock recovery): a measurement clock that jumped, forward or back, must not
lock the assistance out. A time stamp far in the future is rejected without becoming the
reference (so one bad stamp costs one sample), and when ``resync_samples`` rejected
samples in a row advance among themselves in plausible steps (each later than the one
before by at most ``time_jump_max``), the clock really moved: the validator forgets its
time, EV state and tracks and starts afresh on the new time base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..params import ValidationParams
from ..state import NX, STATE_FIELDS, Observation, TargetObservation, X

__all__ = [
    "ACTIONS",
    "ValidationParams",
    "state_bounds",
    "Diagnostic",
    "ValidationResult",
    "MeasurementValidator",
]

ACTIONS = ("ok", "ignore-field", "coast-tv", "ignore-tv", "hold", "fade-out", "reject")
"""Actions from the least to the most severe."""
_SEVERITY = {a: i for i, a in enumerate(ACTIONS)}


def state_bounds(params: ValidationParams) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper plausible value of each state component, laid out as X.

    Parameters
    ----------
    params : ValidationParams
        The plausible ranges.
    """
    inf = math.inf
    lo = np.full(NX, -inf)
    hi = np.full(NX, inf)
    lo[X.VX], hi[X.VX] = params.vx_min, params.vx_max
    for i, b in ((X.VY, params.vy_max), (X.R, params.r_max), (X.EPSI, params.epsi_max),
                 (X.EY, params.ey_max), (X.THETA, params.theta_max),
                 (X.THETA_DOT, params.theta_dot_max)):
        lo[i], hi[i] = -b, b
    return lo, hi  # s: any finite value


@dataclass(frozen=True)
class Diagnostic:
    """One finding of the validator."""

    code: str
    """What is wrong: "time-nonfinite", "nonfinite", "out-of-range", "tv-stale", ... ."""
    field: str
    """Which field, e.g. "state.ey", "kappa", "targets[3].s" ("" for the whole record)."""
    value: object
    """The offending value as received (or the age / elapsed time it refers to)."""
    action: str
    """What was done about it (one of ACTIONS)."""


@dataclass(frozen=True)
class ValidationResult:
    """The outcome of :meth:`MeasurementValidator.check`."""

    obs: Observation | None
    """Cleaned observation for the controller, or None: do not step the controller, ramp
    the torque to zero ("fade-out") or skip this sample ("reject")."""
    action: str
    """The most severe action taken (one of ACTIONS); "ok" when nothing was found."""
    diagnostics: tuple[Diagnostic, ...] = ()
    """One record per finding."""

    @property
    def ok(self) -> bool:
        """Whether the observation passed unchanged."""
        return self.action == "ok"


def _float(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _range_code(x: float, lo: float, hi: float) -> str | None:
    """None when ``lo <= x <= hi``, else the diagnostic code."""
    if not math.isfinite(x):
        return "nonfinite"
    if not lo <= x <= hi:
        return "out-of-range"
    return None


def _positive_or_none(x) -> bool:
    """Whether an optional size is None or a finite float > 0 (as :meth:`_tv_fault`)."""
    return x is None or (type(x) is float and 0.0 < x < math.inf)


def _tv_body(tv) -> dict:
    """A TV's optional lateral offset [m], length [m] and width [m], as floats or None."""
    out = {}
    for name in ("ey", "length", "width"):
        raw = getattr(tv, name, None)
        out[name] = None if raw is None else float(raw)
    return out


class MeasurementValidator:
    """Check each observation before the controller sees it (see the module's table).

    Parameters
    ----------
    params : ValidationParams
        Ranges and time limits.
    """

    def __init__(self, params: ValidationParams = ValidationParams()) -> None:
        self.params = params
        self._lo, self._hi = state_bounds(params)
        # The state's ranges as Python floats, per field (the check runs on floats).
        self._ranges = [(f, float(self._lo[f.index]), float(self._hi[f.index]))
                        for f in STATE_FIELDS]
        self.reset()

    def reset(self) -> None:
        """Forget the last time, the last valid EV state and all TV tracks (a new run)."""
        self._t: float | None = None  # last accepted time [s]
        self._ego: tuple[float, np.ndarray, float] | None = None  # (t, state, kappa)
        self._tracks: dict[int, tuple[float, TargetObservation]] = {}  # id -> (t, last good)
        self._new_clock: list[float] = []  # rejected jumps that agree with each other [s]

    def check(self, obs: Observation) -> ValidationResult:
        """Validate one observation.

        Parameters
        ----------
        obs : Observation
            The raw measurement. Anything else is tolerated too (and rejected).

        Returns
        -------
        ValidationResult
            The cleaned observation or None, the action and the diagnostics. Never raises.
        """
        try:
            return self._check(obs)
        except Exception as e:  # never let a validator bug stop the control loop
            d = Diagnostic("internal-error", "", repr(e), "fade-out")
            return ValidationResult(None, "fade-out", (d,))

    def _check(self, obs: Observation) -> ValidationResult:
        p = self.params
        diags: list[Diagnostic] = []

        # Time first: a sample from the past (or a duplicate) must not overwrite newer
        # knowledge, so it is discarded before anything is remembered.
        t = _float(getattr(obs, "t", math.nan))
        code = None
        if not math.isfinite(t):
            code = "time-nonfinite"
        elif self._t is not None and t < self._t:
            code = "time-backwards"
        elif self._t is not None and t == self._t:
            code = "time-repeat"
        elif self._t is not None and t - self._t > p.time_jump_max:
            code = "time-jump"
        if code in ("time-backwards", "time-jump") and self._clock_moved(t):
            self.reset()
            diags.append(Diagnostic("time-resync", "t", t, "hold"))
            code = None
        if code is not None:
            d = Diagnostic(code, "t", getattr(obs, "t", None), "reject")
            return ValidationResult(None, "reject", (d,))
        self._new_clock.clear()
        self._t = t

        state, kappa, ego_ok = self._ego_check(obs, diags)
        if ego_ok:
            self._ego = (t, state, kappa)
        elif self._ego is not None and t - self._ego[0] <= p.hold_time:
            t0, state, kappa = self._ego
            state = state.copy()
            state[X.S] += state[X.VX] * (t - t0)  # constant speed, as in the prediction
        else:
            state = None
            age = t - self._ego[0] if self._ego is not None else math.inf
            diags.append(Diagnostic("hold-expired", "state", age, "fade-out"))

        fade = False
        tau_d = _float(getattr(obs, "tau_d", math.nan))
        code = _range_code(tau_d, -p.tau_d_max, p.tau_d_max)
        if code is not None:
            # Without the driver's torque no override can be detected: switch off.
            diags.append(Diagnostic(code, "tau_d", getattr(obs, "tau_d", None), "fade-out"))
            fade = True
        active = getattr(obs, "active", None)
        if not isinstance(active, (bool, np.bool_)):
            diags.append(Diagnostic("bad-type", "active", active, "fade-out"))
            fade = True
        tau_applied = _float(getattr(obs, "tau_applied", math.nan))
        if not math.isnan(tau_applied):  # NaN means "unknown", a legal value
            code = _range_code(tau_applied, -p.tau_applied_max, p.tau_applied_max)
            if code is not None:
                diags.append(Diagnostic(code, "tau_applied", tau_applied, "ignore-field"))
                tau_applied = math.nan

        s_ev = None if state is None else float(state[X.S])
        targets = self._targets(getattr(obs, "targets", ()), t, s_ev, diags)

        action = max((d.action for d in diags), key=_SEVERITY.__getitem__) if diags else "ok"
        if state is None or fade:
            return ValidationResult(None, "fade-out", tuple(diags))
        clean = Observation(t, state.copy(), kappa, tau_d, targets, bool(active), tau_applied)
        return ValidationResult(clean, action, tuple(diags))

    def _clock_moved(self, t: float) -> bool:
        """Remember the rejected time ``t``; True once ``resync_samples`` of them in a row
        advance in plausible steps (a new time base)."""
        c = self._new_clock
        if c and not 0.0 < t - c[-1] <= self.params.time_jump_max:
            c.clear()
        c.append(t)
        return len(c) >= self.params.resync_samples

    def _ego_check(self, obs, diags: list[Diagnostic]) -> tuple[np.ndarray, float, bool]:
        """Check the EV state and the curvature; findings are "hold" diagnostics."""
        p = self.params
        raw = getattr(obs, "state", None)
        try:
            state = np.array(raw, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            state = np.zeros(0)
        ok = True
        if state.shape != (NX,):
            diags.append(Diagnostic("state-shape", "state", np.shape(raw), "hold"))
            state = np.full(NX, math.nan)
            ok = False
        else:
            vals = state.tolist()
            for f, lo, hi in self._ranges:
                x = vals[f.index]
                if lo <= x <= hi and math.isfinite(x):  # in range: the common case
                    continue
                code = _range_code(x, lo, hi)
                diags.append(Diagnostic(code, f"state.{f.name}", state[f.index], "hold"))
                ok = False
        kappa = _float(getattr(obs, "kappa", math.nan))
        code = _range_code(kappa, -p.kappa_max, p.kappa_max)
        if code is not None:
            diags.append(Diagnostic(code, "kappa", getattr(obs, "kappa", None), "hold"))
            ok = False
        return state, kappa, ok

    def _targets(self, raw, t: float, s_ev: float | None,
                 diags: list[Diagnostic]) -> tuple[TargetObservation, ...]:
        """Keep the valid TV measurements, coast the tracks that went missing."""
        p = self.params
        try:
            items = list(raw)
        except TypeError:
            diags.append(Diagnostic("bad-type", "targets", raw, "ignore-tv"))
            items = []
        kept: dict[int, TargetObservation] = {}
        for k, tv in enumerate(items):
            if type(tv) is TargetObservation and self._tv_good(tv, s_ev) and tv.id not in kept:
                # Plain ints and floats already: the clean copy would equal it (frozen).
                kept[tv.id] = tv
                self._tracks[tv.id] = (t, tv)
                continue
            tid = getattr(tv, "id", None)
            name = f"targets[{tid if _is_int(tid) else k}]"
            code, fld, val = self._tv_fault(tv, s_ev)
            if code is None and int(tid) in kept:
                code, fld, val = "tv-duplicate", "id", tid
            if code is not None:
                diags.append(Diagnostic(code, f"{name}.{fld}" if fld else name, val,
                                        "ignore-tv"))
                continue
            clean = TargetObservation(int(tid), float(tv.s), float(tv.v), int(tv.lane),
                                      float(tv.age), **_tv_body(tv))
            kept[clean.id] = clean
            self._tracks[clean.id] = (t, clean)
        for tid, (t_seen, last) in list(self._tracks.items()):
            if tid in kept:
                continue
            age = last.age + (t - t_seen)
            if age <= p.tv_max_age:
                kept[tid] = replace(last, s=last.s + last.v * (t - t_seen), age=age)
                diags.append(Diagnostic("tv-missing", f"targets[{tid}]", age, "coast-tv"))
            else:
                del self._tracks[tid]
                diags.append(Diagnostic("tv-lost", f"targets[{tid}]", age, "ignore-tv"))
        return tuple(kept[i] for i in sorted(kept))

    def _tv_good(self, tv: TargetObservation, s_ev: float | None) -> bool:
        """True only if :meth:`_tv_fault` would find nothing: the common case of plain ints
        and floats, checked on floats; anything else (NumPy scalars, a fault) gives False
        and takes the full check.

        Parameters
        ----------
        tv : TargetObservation
            One TV measurement.
        s_ev : float or None
            The EV's arc length [m] (None: no valid EV state, no range check).
        """
        p = self.params
        tid, lane, s, v, age, ey = tv.id, tv.lane, tv.s, tv.v, tv.age, tv.ey
        return (type(tid) is int and type(lane) is int and -p.tv_lane_max <= lane
                <= p.tv_lane_max and type(s) is float and type(v) is float
                and type(age) is float and -math.inf < s < math.inf
                and 0.0 <= v <= p.tv_v_max < math.inf and 0.0 <= age <= p.tv_max_age
                and age < math.inf and (ey is None or (type(ey) is float
                                                       and -math.inf < ey < math.inf))
                and _positive_or_none(tv.length) and _positive_or_none(tv.width)
                and (s_ev is None or abs(s - s_ev) <= p.tv_range))

    def _tv_fault(self, tv, s_ev: float | None) -> tuple[str | None, str, object]:
        """The first fault of one TV measurement as (code, field, value), or (None, ...)."""
        p = self.params
        tid = getattr(tv, "id", None)
        if not _is_int(tid):
            return "bad-type", "id", tid
        lane = getattr(tv, "lane", None)
        if not _is_int(lane):
            return "bad-type", "lane", lane
        if abs(int(lane)) > p.tv_lane_max:
            return "out-of-range", "lane", lane
        s, v, age = (_float(getattr(tv, n, math.nan)) for n in ("s", "v", "age"))
        for name, x, lo, hi in (("s", s, -math.inf, math.inf), ("v", v, 0.0, p.tv_v_max),
                                ("age", age, 0.0, math.inf)):
            code = _range_code(x, lo, hi)
            if code is not None:
                return code, name, getattr(tv, name, None)
        if age > p.tv_max_age:
            return "tv-stale", "age", age
        for name, lo in (("ey", -math.inf), ("length", 0.0), ("width", 0.0)):
            raw = getattr(tv, name, None)  # optional: None is the lane centre / EV's size
            if raw is not None:
                x = _float(raw)
                code = _range_code(x, -math.inf, math.inf)
                if code is None and not x > lo:  # a size must be positive
                    code = "out-of-range"
                if code is not None:
                    return code, name, raw
        if s_ev is not None and abs(s - s_ev) > p.tv_range:
            return "out-of-range", "s", s
        return None, "", None
