"""Safety and comfort measures of one run, from its :class:`~steerguard.record.RunLog`
only; :func:`steerguard.analysis.metrics.summarize` merges them into every summary.

Definitions (SI units; ``L``, ``W`` the car length and width, all cars alike):

Lane sharing
    The EV shares TV i's lane when its body (its rectangle turned by e_psi; lateral
    half-extent ``0.5 L |sin e_psi| + 0.5 W cos e_psi``) reaches more than
    :data:`ENTRY_DEPTH_M` = 0.1 m into that lane. (For a TV in the EV's own lane this holds
    while the EV is in it.)
Time to collision and time headway (per TV, while sharing its lane)
    Bumper gap ``g = |s_t - s_e| - L`` (CoG to CoG minus one car length). The follower is
    the car behind. ``TTC = g / (v_follower - v_leader)`` when the follower is faster,
    ``headway = g / v_follower``; speeds along the road (the EV's ``vx cos e_psi - vy sin
    e_psi``). Only steps with ``g > 0`` count: side by side is measured by the distance and
    collision keys. None when the EV never shared the TV's lane (or never closed in).
Safety-box entry
    The EV's CoG inside TV i's box (9) along the road while its body is more than 0.1 m
    into that TV's lane. ``max_box_depth_m`` is the largest overlap of the EV's body with a
    TV's lane at steps where its CoG is inside that TV's box (negative: a lateral
    clearance; None if it never was inside a box). ``box_clearance_m`` is the smallest
    distance along the road from the EV's CoG to a TV's box at steps where the EV shares
    that TV's lane (0 inside; None if it never shared a TV's lane); ``box_time_margin_s``
    the smallest time, over those steps, until the box would reach the EV's CoG at the
    current speeds (0 inside, None if never sharing; inf is written as None too when the
    box never closes in).
Lateral acceleration and jerk (ISO 11270 / UN R79 way)
    ``a_y = dv_y/dt + r v_x`` (body frame), resampled to 100 Hz, low-passed by a 4th-order
    0.5 Hz Butterworth applied forward and backward (``scipy.signal.sosfiltfilt``,
    zero-phase: the measurement is offline, and a causal filter would delay the peaks by
    about 1 s and, being one-pass, filter at only 4th order); jerk is the derivative of the
    filtered ``a_y`` averaged over a 500 ms moving window. Flags against 3 m/s^2 and
    5 m/s^3.
Torque
    ``intervention_s``: time with |tau_c| > 0.05 Nm; ``torque_integral_nms``: integral of
    |tau_c| dt [Nm s]; ``peak_conflict_nm``: max over the steps where the assistance acts
    of the driver's torque against it, ``max(0, -sign(tau_c) tau_d)`` [Nm] (tau_d is the
    torque sensor's: it includes the share that holds the aligning torque).
At the intervention's start (for the causes of failures)
    ``start_lane_depth_m``: the EV body's overlap with the nearest other lane that holds a
    TV; ``start_ey_rate_m_s``: the EV's lateral speed toward it; ``start_time_to_box_s``:
    time until the EV's CoG would be inside such a TV's box at constant speeds (0 inside,
    None if never).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import signal

from ..control.constraints import box_extent
from ..params import MPCParams, RoadParams, SafetyParams, VehicleParams
from ..record.log import RunLog
from ..road import body_span, lane_of

__all__ = ["lateral_iso", "lane_measures", "torque_measures", "tv_size", "ENTRY_DEPTH_M",
           "AY_LIMIT", "JERK_LIMIT", "ISO_FS_HZ"]

ENTRY_DEPTH_M = 0.1
"""Depth of the EV's body in a TV's lane [m] above which it counts as sharing / entering."""
AY_LIMIT = 3.0
"""ISO 11270 lateral acceleration limit [m/s^2]."""
JERK_LIMIT = 5.0
"""ISO 11270 lateral jerk limit (500 ms moving average) [m/s^3]."""
ISO_FS_HZ = 100.0
"""Sampling rate of the ISO / R79 evaluation [Hz]."""
_CUTOFF_HZ = 0.5
_JERK_WINDOW_S = 0.5


def _none(v) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


@functools.cache
def _iso_filter(fs: float) -> np.ndarray:
    """The 4th-order Butterworth low-pass at ``_CUTOFF_HZ`` for sample rate ``fs`` [Hz], as
    second-order sections (designed once per rate)."""
    return signal.butter(4, _CUTOFF_HZ, btype="low", fs=fs, output="sos")


def lateral_iso(t: np.ndarray, vx: np.ndarray, vy: np.ndarray, r: np.ndarray) -> dict:
    """Peak filtered lateral acceleration [m/s^2] and jerk [m/s^3] as ISO 11270 / UN R79
    evaluate them (see the module docstring).

    Parameters
    ----------
    t : numpy.ndarray, shape (K,)
        Time [s], increasing.
    vx, vy : numpy.ndarray, shape (K,)
        Body-frame speeds [m/s].
    r : numpy.ndarray, shape (K,)
        Yaw rate [rad/s].

    Returns
    -------
    dict
        ``max_abs_ay_mps2``, ``max_abs_jerk_mps3``, ``ay_exceeded`` (> 3 m/s^2),
        ``jerk_exceeded`` (> 5 m/s^3).
    """
    if t.size < 3 or t[-1] <= t[0]:
        return {"max_abs_ay_mps2": 0.0, "max_abs_jerk_mps3": 0.0, "ay_exceeded": False,
                "jerk_exceeded": False}
    ay = np.gradient(vy, t) + r * vx
    fs = ISO_FS_HZ
    tt = np.arange(t[0], t[-1] + 0.5 / fs, 1.0 / fs)
    ay = np.interp(tt, t, ay)
    sos = _iso_filter(fs)
    # Odd extension over up to 3 s at both ends: the filter's response lasts about 2 s.
    ay_f = signal.sosfiltfilt(sos, ay, padlen=min(ay.size - 1, int(3 * fs)))
    jerk = np.gradient(ay_f, 1.0 / fs)
    w = max(1, int(round(_JERK_WINDOW_S * fs)))
    jerk_avg = np.convolve(jerk, np.ones(w) / w, mode="valid") if jerk.size >= w else jerk
    a_max = float(np.max(np.abs(ay_f)))
    j_max = float(np.max(np.abs(jerk_avg)))
    return {"max_abs_ay_mps2": a_max, "max_abs_jerk_mps3": j_max,
            "ay_exceeded": a_max > AY_LIMIT, "jerk_exceeded": j_max > JERK_LIMIT}


def tv_size(log: RunLog, i: int) -> tuple[float, float]:
    """Length and width [m] of TV ``i`` of ``log`` (the EV's where the log has none).

    Parameters
    ----------
    log : RunLog
        A run's log.
    i : int
        The TV's index [-].
    """
    rec, vp = log.record, log.record.scenario.vehicle
    L = rec.tv_length[i] if i < len(rec.tv_length) else vp.length
    W = rec.tv_width[i] if i < len(rec.tv_width) else vp.width
    return float(L), float(W)


def lane_measures(log: RunLog, vp: VehicleParams, road: RoadParams,
                  safety: SafetyParams, act: np.ndarray) -> dict:
    """Lane sharing, TTC, headway, box entry and the situation at the intervention's start
    (see the module docstring). ``act`` are the indices where the assistance acts.

    Parameters
    ----------
    log : RunLog
        One run's log (EV state columns, TV arc lengths [m], speeds [m/s], offsets [m]).
    vp : VehicleParams
        EV size (length and width [m]) for its body's lateral extent.
    road : RoadParams
        Lane width [m] and lanes.
    safety : SafetyParams
        Safety-box parameters of (9).
    act : ndarray of int
        Log rows where the assistance acts, ascending; the first is the intervention's
        start.

    Returns
    -------
    dict
        ``min_ttc_s``, ``min_headway_s``, ``box_entry``, ``max_box_depth_m``,
        ``box_clearance_m``, ``box_time_margin_s``, ``start_lane_depth_m``,
        ``start_ey_rate_m_s``, ``start_time_to_box_s`` and per TV ``tv{i}_min_ttc_s``,
        ``tv{i}_min_headway_s`` (None where not applicable).
    """
    ey, s = log.column("ey"), log.column("s")
    epsi, vx, vy = log.column("epsi"), log.column("vx"), log.column("vy")
    v_ev = vx * np.cos(epsi) - vy * np.sin(epsi)
    ey_rate = vx * np.sin(epsi) + vy * np.cos(epsi)  # (1e)
    half = 0.5 * vp.length * np.abs(np.sin(epsi)) + 0.5 * vp.width * np.cos(epsi)
    bot, top = ey - half, ey + half
    out: dict = {}
    ttc_all, hw_all = math.inf, math.inf
    entry = False
    depth_in_box = -math.inf
    clearance = math.inf
    time_margin = math.inf
    k0 = int(act[0]) if act.size else None
    start_depth, start_rate, start_ttb = -math.inf, None, math.inf
    for i in range(log.n_tv):
        st, vt = log.tv_s[:, i], log.tv_v[:, i]
        # The lanes its body touches at each step, at the EV's s; its side: where it starts.
        L_t, W_t = tv_size(log, i)
        lo, hi = body_span(road, W_t, log.tv_ey[:, i], st, s)
        lane = lane_of(road, float(log.tv_ey[0, i]), float(st[0]))
        overlap = np.minimum(top, hi) - np.maximum(bot, lo)
        sharing = overlap > ENTRY_DEPTH_M
        d_rear, d_front = box_extent(vt, vx, safety, 0.5 * (L_t - vp.length))  # (9a), (9b)
        rear, front = st - d_rear, st + d_front
        in_box = (s >= rear) & (s <= front)
        entry |= bool(np.any(in_box & sharing))
        if np.any(in_box):
            depth_in_box = max(depth_in_box, float(np.max(overlap[in_box])))
        if np.any(sharing):
            dist = np.maximum(np.maximum(rear - s, s - front), 0.0)
            clearance = min(clearance, float(np.min(dist[sharing])))
            # Time until the box reaches the EV's CoG at the current speeds (the MPC's
            # own prediction: constant speeds, the TV not braking for the EV).
            rel = v_ev - vt
            with np.errstate(divide="ignore", invalid="ignore"):
                ttb = np.where(s < rear, np.where(rel > 1e-9, (rear - s) / rel, np.inf),
                               np.where(s > front,
                                        np.where(rel < -1e-9, (s - front) / -rel, np.inf),
                                        0.0))
            time_margin = min(time_margin, float(np.min(ttb[sharing])))
        gap = np.abs(st - s) - 0.5 * (vp.length + L_t)
        ev_behind = s < st
        v_f = np.where(ev_behind, v_ev, vt)
        v_l = np.where(ev_behind, vt, v_ev)
        ok = sharing & (gap > 0)
        closing = ok & (v_f - v_l > 1e-6)
        ttc = float(np.min(gap[closing] / (v_f - v_l)[closing])) if np.any(closing) else None
        fwd = ok & (v_f > 0.1)
        hw = float(np.min(gap[fwd] / v_f[fwd])) if np.any(fwd) else None
        out[f"tv{i}_min_ttc_s"] = ttc
        out[f"tv{i}_min_headway_s"] = hw
        if ttc is not None:
            ttc_all = min(ttc_all, ttc)
        if hw is not None:
            hw_all = min(hw_all, hw)
        if k0 is not None and lane != 0:
            side = 1.0 if lane > 0 else -1.0
            start_depth = max(start_depth, float(overlap[k0]))
            rate = side * float(ey_rate[k0])
            start_rate = rate if start_rate is None else max(start_rate, rate)
            start_ttb = min(start_ttb, _time_to_box(s[k0], v_ev[k0], rear[k0], front[k0],
                                                    vt[k0]))
    res = {
        "min_ttc_s": _none(ttc_all),
        "min_headway_s": _none(hw_all),
        "box_entry": entry,
        "max_box_depth_m": _none(depth_in_box),
        "box_clearance_m": _none(clearance),
        "box_time_margin_s": _none(time_margin) if math.isfinite(clearance) else None,
        "start_lane_depth_m": _none(start_depth),
        "start_ey_rate_m_s": start_rate,
        "start_time_to_box_s": _none(start_ttb),
    }
    res.update(out)
    return res


def _time_to_box(s: float, v: float, rear: float, front: float, v_t: float) -> float:
    """Time [s] until ``s`` moving at ``v`` is inside [rear, front] moving at ``v_t`` (the
    box's edges move with the TV at constant speeds); 0 inside, inf if never."""
    if rear <= s <= front:
        return 0.0
    rel = v - v_t  # the EV's speed relative to the box
    if s < rear:
        return (rear - s) / rel if rel > 1e-9 else math.inf
    return (s - front) / -rel if rel < -1e-9 else math.inf


def torque_measures(log: RunLog, mpc: MPCParams, dt: float, threshold: float) -> dict:
    """Intervention duration [s], torque integral [Nm s], peak driver conflict [Nm], and the
    time at the torque limit and at the rate limit [s].

    Parameters
    ----------
    log : RunLog
        One run's log (``tau_c`` and ``tau_d`` [Nm] per fine step).
    mpc : MPCParams
        Torque limits (13c) [Nm], rate limits (13d) [Nm/s] and move period Ts [s].
    dt : float
        Log step (the plant's fine step) [s].
    threshold : float
        |tau_c| above which the assistance counts as acting [Nm].

    Returns
    -------
    dict
        ``intervention_s``, ``torque_integral_nms``, ``peak_conflict_nm``,
        ``torque_limit_s``, ``rate_limit_s``.
    """
    tau, tau_d = log.tau_c, log.tau_d
    if tau.size < 2:
        return {"intervention_s": 0.0, "torque_integral_nms": 0.0, "peak_conflict_nm": 0.0,
                "torque_limit_s": 0.0, "rate_limit_s": 0.0}
    held = tau[:-1]  # row k's torque acts from t_k to t_k+1
    acting = np.abs(held) > threshold
    conflict = np.where(acting, np.maximum(0.0, -np.sign(held) * tau_d[:-1]), 0.0)
    at_limit = (held >= mpc.tau_max - 1e-6) | (held <= mpc.tau_min + 1e-6)
    step = max(1, int(round(mpc.Ts / dt)))
    moves = tau[::step]
    d = np.diff(moves) / mpc.Ts
    at_rate = (d >= mpc.dtau_max - 1e-6) | (d <= mpc.dtau_min + 1e-6)
    return {
        "intervention_s": float(np.count_nonzero(acting) * dt),
        "torque_integral_nms": float(np.sum(np.abs(held)) * dt),
        "peak_conflict_nm": float(conflict.max()),
        "torque_limit_s": float(np.count_nonzero(at_limit) * dt),
        "rate_limit_s": float(np.count_nonzero(at_rate) * mpc.Ts),
    }
