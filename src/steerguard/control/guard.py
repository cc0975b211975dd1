"""Independent safety monitor between any torque source and the EPS.

Every corrective-torque command passes through :meth:`SafetyMonitor.filter` before it
reaches the steering column, whatever produced it (MPC, fallback, a bug). The monitor
knows nothing of the MPC: it sees only the requested torque, the driver's measured
torque, the speed, the activity flag and a time stamp, and it is small enough to review
in one sitting. It follows openpilot's panda safety layer (``opendbc/safety``:
``steer_torque_cmd_checks``, ``driver_limit_check``, ``rt_rate_limit_check``), with one
difference: the panda *blocks* a violating command (and the car faults), while this
monitor *clamps* the command to the nearest allowed value, so that a bad request turns
into a rate-limited fade instead of a torque step.

Guarantees, for any input (NaN, inf, huge, wrong type) and any sequence of time stamps:

1. absolute limit: ``|out| <= tau_max``;
2. per-step rate limit: the magnitude grows by at most ``rate_up * dt`` and shrinks by at
   most ``rate_down * dt``, with ``dt = min(t_k - t_{k-1}, dt_max)``; hence
   ``|out_k - out_{k-1}| <= max(rate_up, rate_down) * dt``; when time does not advance
   the output is held (with ``frame_period``: ``dt`` is one frame, and the output is held
   between frames);
3. real-time window: ``min(out_j, 0) - window_delta <= out_k <= max(out_j, 0) +
   window_delta`` for every earlier output ``j`` with ``t_k - t_j <= window`` (a sliding
   window; the panda latches a reference every 250 ms, which is weaker). Like the panda's
   ``rt_torque_rate_limit_check`` the window limits moves away from zero only: zero is
   always inside it, so it never slows a fade;
4. no torque (a fade to zero at ``rate_down``) while inactive, below ``v_min``, with a
   non-finite request, driver torque or speed, or while the driver overrides; with
   ``fade_inactive`` off, zero at once while inactive (panda: no torque without
   ``controls_allowed``).

The override is latched by panda's level rule (``override_rule = "level"``: a driver torque
opposing the assistance beyond ``override_torque``) or, with ``"torque-time"``, by a
one-sided CUSUM of the opposing excess that lets a reflex of the arms pass and latches a
held effort within ``override_impulse / excess`` (at once at ``override_peak``).

Options for a production EPS (all off by default, set by a profile of
:data:`MONITOR_PROFILES`, e.g. ``vw-mqb`` with openpilot's VW MQB limits): frames
(``frame_period``: limits per frame like the panda's, the output held between frames),
bus quantisation (``quantum``), panda's latched real-time reference (``rt_latch``), its
proportional driver-torque limit (``driver_factor``, ``driver_allowance``) and its check of
the measured motor torque against the command (``motor_max_error``).

The clamp is always feasible: the previous output satisfies every bound of the next step,
so the intersection of the allowed intervals is never empty.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..params import MONITOR_PROFILES, R171_OVERRIDE_TORQUE, MonitorParams, monitor_profile

__all__ = [
    "R171_OVERRIDE_TORQUE",
    "MONITOR_PROFILES",
    "monitor_profile",
    "MonitorParams",
    "MonitorOutput",
    "MonitorCounters",
    "SafetyMonitor",
]

@dataclass(frozen=True)
class MonitorOutput:
    """What the monitor sent at one step, and why."""

    torque: float
    """Torque command sent to the EPS [Nm]; always finite and within every limit."""
    requested: float
    """The request as received, converted to float (NaN when not a number) [Nm]."""
    limited: bool
    """An absolute, rate or window limit changed an allowed request."""
    overridden: bool
    """The driver override is latched."""
    inactive: bool
    """No torque is allowed this step (inactive, low speed, invalid input, override):
    the output fades towards zero."""
    reason: str
    """The dominant reason, by priority: "clock" (time did not advance: output held),
    "bad-request", "bad-sensor" (non-finite driver torque or speed), "inactive",
    "low-speed", "override", "window-limit", "rate-limit", "driver-limit",
    "motor-limit", "abs-limit", "ok"; "frame-hold" between frames (``frame_period``)."""


@dataclass(frozen=True)
class MonitorCounters:
    """Totals since the last :meth:`SafetyMonitor.reset`."""

    steps: int = 0
    """Calls of :meth:`SafetyMonitor.filter` [-]."""
    abs_clips: int = 0
    """Steps whose allowed request exceeded tau_max [-]."""
    rate_limited: int = 0
    """Steps where the rate limit changed the target [-]."""
    window_limited: int = 0
    """Steps where the real-time window changed the target [-]."""
    bad_inputs: int = 0
    """Steps with a non-finite request, driver torque or speed [-]."""
    clock_faults: int = 0
    """Steps whose time stamp was not finite or did not advance [-]."""
    overrides: int = 0
    """Times the driver override was latched [-]."""
    override_s: float = 0.0
    """Time spent with the override latched [s]."""


_NO_TORQUE = 1e-6
"""Commands below this have no direction for the override latch [Nm] (far below any bus
resolution: VW MQB's is 0.01 Nm)."""


def _float(x) -> float:
    """``float(x)``, or NaN when ``x`` is not a number (the monitor never raises)."""
    try:
        return float(x)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _quantise(x: float, q: float) -> float:
    """``x`` rounded to a multiple of ``q`` (NaN and inf pass through)."""
    return round(x / q) * q if math.isfinite(x) else x


def _us(t: float) -> int:
    """Time in whole microseconds, the panda's clock [us]."""
    return round(t * 1e6)


class SafetyMonitor:
    """Clamp every torque command to the limits of :class:`MonitorParams`.

    Call :meth:`filter` once per actuator step (any step, even irregular: the limits use
    the time stamps), with the torque about to be sent. Its output is what goes to the EPS.

    Parameters
    ----------
    params : MonitorParams
        Limits to enforce.
    """

    def __init__(self, params: MonitorParams = MonitorParams()) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Start again from zero torque, no history, no override (a new run)."""
        self._t: float | None = None  # time of the last accepted step [s]
        self._out = 0.0  # last output [Nm]
        self._hist: deque[tuple[float, float]] = deque()  # (t, out) within the window
        self._overridden = False
        self._effort = 0.0  # CUSUM of the opposing excess, override_rule "torque-time" [Nm s]
        self._quiet_since: float | None = None  # start of |tau_d| < release_torque [s]
        n = self.params.driver_samples
        self._drv: deque[float] = deque([0.0] * n, maxlen=n)  # last driver torques [Nm]
        self._mot: deque[float] = deque([0.0] * n, maxlen=n)  # last motor torques [Nm]
        self._t_frame: float | None = None  # time of the last frame [s]
        self._rt: tuple[float, float] | None = None  # latched (t, reference) [s, Nm]
        self._c = dict(steps=0, abs_clips=0, rate_limited=0, window_limited=0,
                       bad_inputs=0, clock_faults=0, overrides=0, override_s=0.0)

    @property
    def last_output(self) -> float:
        """The last torque sent [Nm] (0 after reset)."""
        return self._out

    @property
    def overridden(self) -> bool:
        """Whether the driver override is latched."""
        return self._overridden

    @property
    def counters(self) -> MonitorCounters:
        """Totals since the last reset."""
        return MonitorCounters(**self._c)

    def filter(self, t, requested, tau_d, vx, active, tau_motor=0.0) -> MonitorOutput:
        """Return the torque to send at time ``t``.

        Parameters
        ----------
        t : float
            Time stamp of this actuator step [s]. Must increase from call to call; a
            non-finite or non-increasing stamp holds the last output (no elapsed time,
            so no change is allowed).
        requested : float
            Torque the controller asks for [Nm]; NaN, inf or a non-number fades to zero.
        tau_d : float
            Driver torque measured by the EPS torque sensor [Nm], same sign convention.
        vx : float
            Longitudinal speed [m/s].
        active : bool
            Whether the assistance may act (driver setting, system state).
        tau_motor : float, optional
            Motor torque the EPS reports [Nm]; used only with ``motor_max_error``.

        Returns
        -------
        MonitorOutput
            The torque sent and the flags explaining it. Never raises.
        """
        p = self.params
        c = self._c
        c["steps"] += 1
        t, req, tau_d, vx = _float(t), _float(requested), _float(tau_d), _float(vx)
        try:
            active = bool(active)
        except Exception:  # e.g. an ambiguous array: not a clear "yes"
            active = False
        prev = self._out

        if not math.isfinite(t) or (self._t is not None and t <= self._t):
            # No elapsed time: the rate limit allows no change, so hold.
            c["clock_faults"] += 1
            return MonitorOutput(prev, req, False, self._overridden, False, "clock")
        elapsed = 0.0 if self._t is None else t - self._t  # first call: start from 0 Nm
        dt = min(elapsed, p.dt_max)
        tau_m = _float(tau_motor)
        if p.quantum > 0.0:  # what the EPS reports on the bus
            tau_d, tau_m = _quantise(tau_d, p.quantum), _quantise(tau_m, p.quantum)
        if math.isfinite(tau_d):  # a dead sensor adds no reading (the EPS is silent)
            self._drv.append(tau_d)
        if math.isfinite(tau_m):
            self._mot.append(tau_m)
        self._update_override(t, elapsed, prev, req, tau_d)
        if p.frame_period > 0.0:
            if self._t_frame is not None and t - self._t_frame < p.frame_period - 1e-9:
                self._t = t  # between frames: the EPS holds the last frame
                return MonitorOutput(prev, req, False, self._overridden, False, "frame-hold")
            # Per-frame limits, like the panda's (a late frame gets no extra credit).
            dt = 0.0 if self._t_frame is None else p.frame_period
            self._t_frame = t

        # "Not allowed -> zero" is the first branch (openpilot: controls_allowed).
        reason = None
        if not math.isfinite(req):
            reason = "bad-request"
        elif not (math.isfinite(tau_d) and math.isfinite(vx)):
            reason = "bad-sensor"  # without tau_d no override can be detected
        elif not active:
            reason = "inactive"
        elif vx < p.v_min:
            reason = "low-speed"
        elif self._overridden:
            reason = "override"
        if reason in ("bad-request", "bad-sensor"):
            c["bad_inputs"] += 1
        abs_clip = reason is None and abs(req) > p.tau_max
        target = 0.0 if reason is not None else _clip(req, -p.tau_max, p.tau_max)
        clipped = target
        if p.driver_factor > 0.0:
            # openpilot driver_limit_check: the allowed maximum shrinks as the driver's
            # torque opposes it (never below zero); above it, fall at rate_down (below).
            d_hi = p.tau_max + (p.driver_allowance + max(self._drv)) * p.driver_factor
            d_lo = -p.tau_max + (-p.driver_allowance + min(self._drv)) * p.driver_factor
            target = _clip(target, min(d_lo, 0.0), max(d_hi, 0.0))
        driver_clip = target != clipped
        if p.motor_max_error > 0.0:
            # openpilot dist_to_meas_check: no further than max_error from the measured
            # motor torque, away from zero.
            target = _clip(target, min(min(self._mot), 0.0) - p.motor_max_error,
                           max(max(self._mot), 0.0) + p.motor_max_error)
        motor_clip = target != clipped and not driver_clip

        # Per-step rate limit, magnitude up/down (openpilot driver_limit_check). Moving
        # towards zero uses rate_down; past zero the magnitude grows again at rate_up.
        mag = abs(prev)
        sgn = 1.0 if prev >= 0.0 else -1.0
        toward = mag - p.rate_down * dt
        if toward < 0.0:
            toward = -p.rate_up * max(0.0, dt - mag / p.rate_down)
        lo, hi = sgn * toward, sgn * (mag + p.rate_up * dt)
        if sgn < 0.0:
            lo, hi = hi, lo
        out_rate = _clip(target, lo, hi)
        off = not active and not p.fade_inactive
        if off:  # zero at once, whatever else is wrong (target is zero)
            out_rate = target

        # Real-time window: at most window_delta beyond every output of the last `window`
        # seconds, away from zero (openpilot rt_torque_rate_limit_check: its bounds
        # max(ref, 0) + delta and min(ref, 0) - delta always hold zero, so a fade towards
        # zero is never slowed; here a sliding window instead of a latched reference).
        hist = self._hist
        while hist and hist[0][0] < t - p.window:
            hist.popleft()
        out = out_rate
        if hist:
            w_hi = max(min(v for _, v in hist), 0.0) + p.window_delta
            w_lo = min(max(v for _, v in hist), 0.0) - p.window_delta
            out = _clip(out_rate, w_lo, w_hi)
        if p.rt_latch and self._rt is not None:  # openpilot rt_torque_rate_limit_check
            ref = self._rt[1]
            out = _clip(out, min(ref, 0.0) - p.window_delta, max(ref, 0.0) + p.window_delta)
        # Redundant by construction (target and prev are within it); kept as the last line
        # of defence that a reviewer can check without reading the rest.
        out = _clip(out, -p.tau_max, p.tau_max)
        if p.quantum > 0.0:
            # Onto the bus grid, rounding the step towards the previous output (on the grid
            # already): every bound that prev and out both meet still holds. The 1e-6 keeps
            # a whole number of quanta whole despite float rounding.
            n = (out - prev) / p.quantum
            n = math.copysign(math.floor(abs(n) + 1e-6), n)
            out = round(prev / p.quantum + n) * p.quantum
        if p.rt_latch:
            if off:
                self._rt = (t, 0.0)  # panda restarts its reference without controls
            elif self._rt is None or _us(t) - _us(self._rt[0]) > _us(p.window):
                self._rt = (t, out)

        c["abs_clips"] += abs_clip
        c["rate_limited"] += out_rate != target
        c["window_limited"] += out != out_rate
        if reason is None:
            if out != out_rate:
                reason = "window-limit"
            elif out_rate != target:
                reason = "rate-limit"
            elif driver_clip:
                reason = "driver-limit"
            elif motor_clip:
                reason = "motor-limit"
            elif abs_clip:
                reason = "abs-limit"
        limits = ("window-limit", "rate-limit", "driver-limit", "motor-limit", "abs-limit")
        limited = reason in limits
        inactive = reason not in (None, *limits)

        self._t, self._out = t, out
        hist.append((t, out))
        return MonitorOutput(out, req, limited, self._overridden, inactive, reason or "ok")

    def _update_override(self, t: float, elapsed: float, prev: float, req: float,
                         tau_d: float) -> None:
        """Latch the override when the driver opposes beyond the allowance; release it once
        |tau_d| has stayed below release_torque for release_time."""
        p = self.params
        if self._overridden:
            self._c["override_s"] += elapsed
            if abs(tau_d) < p.release_torque:  # False for NaN: a dead sensor never releases
                if self._quiet_since is None:
                    self._quiet_since = t
                if t - self._quiet_since >= p.release_time:
                    self._overridden = False
            else:
                self._quiet_since = None
            return
        # The assistance opposes the driver if what is being applied does, or what is about
        # to be: judging by the request too keeps the torque from building up (or crossing
        # zero, even for one frame) against a driver who already steers hard the other way
        # (openpilot shrinks the allowed maximum).
        # A command below _NO_TORQUE has no direction: an idle solver's -1.5e-33 Nm is not
        # an assistance the driver fights (it latched an override in a tight curve).
        req = req if math.isfinite(req) else 0.0
        opposes = ((abs(prev) > _NO_TORQUE and prev * tau_d < 0.0)
                   or (abs(req) > _NO_TORQUE and req * tau_d < 0.0))
        if p.override_rule == "torque-time":
            # One-sided CUSUM of the opposing torque's excess over override_torque: a
            # reflex of the arms (a short spike) drains away, a held effort latches.
            opp = abs(tau_d) if opposes and math.isfinite(tau_d) else 0.0
            self._effort = max(0.0, self._effort + (opp - p.override_torque)
                               * min(elapsed, p.dt_max))
            latch = self._effort >= p.override_impulse or opp >= p.override_peak
        else:
            latch = opposes and abs(tau_d) > p.override_torque
        if latch:
            self._overridden = True
            self._quiet_since = None
            self._effort = 0.0
            self._c["overrides"] += 1
