"""Intelligent Driver Model for target vehicles (docs/equations.md section 4), and the
choice of each vehicle's preceding vehicle on one lane.

NumPy only: the IDM runs in the simulator and in the controller's prediction of the TVs,
never inside the OCP (the bounds are fixed during one solve, docs/equations.md section 9).
"""

from __future__ import annotations

import math

import numpy as np

from ..params import IDMParams

__all__ = ["idm_accel", "desired_gap", "equilibrium_gap", "preceding", "predict"]


def desired_gap(v, v_lead, p: IDMParams):
    """Desired bumper gap d* [m] behind a leader at ``v_lead`` [m/s] (Treiber and Kesting's
    clamped form; approaching, v > v_lead, enlarges it: the paper's text has a sign slip).

    Parameters
    ----------
    v : float or array_like
        Speed of the follower [m/s].
    v_lead : float or array_like
        Speed of its leader [m/s].
    p : IDMParams
        Standstill gap d0 [m], time gap T [s], acceleration a and comfortable braking b
        [m/s^2].

    Returns
    -------
    ndarray
        d* [m], the broadcast shape of ``v`` and ``v_lead``.
    """
    v = np.asarray(v, dtype=float)
    dv = v - np.asarray(v_lead, dtype=float)
    return p.d0 + np.maximum(0.0, p.T * v + v * dv / (2.0 * np.sqrt(p.a * p.b)))  # (8b)


def idm_accel(v, v_des, gap=None, v_lead=None, p: IDMParams = IDMParams()):
    """IDM acceleration [m/s^2] (8a), vectorised.

    Parameters
    ----------
    v : float or array_like
        Speed [m/s].
    v_des : float or array_like
        Desired speed [m/s].
    gap : float or array_like, optional
        Bumper gap to the preceding vehicle [m]; ``None`` or ``inf`` where there is none.
    v_lead : float or array_like, optional
        Speed of the preceding vehicle [m/s]; ignored where there is no leader.
    p : IDMParams, optional
        IDM parameters; the result is clipped below at ``-p.b_max`` [m/s^2].

    Returns
    -------
    ndarray
        Acceleration [m/s^2].
    """
    v = np.asarray(v, dtype=float)
    free = 1.0 - (np.maximum(v, 0.0) / np.asarray(v_des, dtype=float)) ** p.delta  # (8a)
    if gap is None:
        acc = p.a * free
    else:
        gap = np.asarray(gap, dtype=float)
        has = np.isfinite(gap)
        vl = np.where(has, np.asarray(v if v_lead is None else v_lead, dtype=float), 0.0)
        d_star = desired_gap(v, vl, p)
        # A gap at or below zero is a collision; keep the term finite and braking maximal.
        g = np.where(has, np.maximum(gap, 1e-3), 1.0)
        acc = p.a * (free - np.where(has, (d_star / g) ** 2, 0.0))  # (8a)
    return np.maximum(acc, -p.b_max)


def equilibrium_gap(v: float, p: IDMParams, v_des: float | None = None) -> float:
    """Steady bumper gap [m] behind a leader at the same speed ``v`` [m/s] (8a) = 0.

    Parameters
    ----------
    v : float
        Speed of follower and leader [m/s].
    p : IDMParams
        IDM parameters (d0 [m], T [s], delta [-], default desired speed [m/s]).
    v_des : float, optional
        Desired speed [m/s]; default ``p.v_des``.

    Returns
    -------
    float
        Gap [m]; inf when ``v`` is at or above the desired speed.
    """
    vd = p.v_des if v_des is None else v_des
    rest = 1.0 - (v / vd) ** p.delta
    if rest <= 0.0:
        return float("inf")
    return float((p.d0 + p.T * v) / np.sqrt(rest))


def preceding(s: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Preceding vehicle of each vehicle on one lane.

    Parameters
    ----------
    s : ndarray
        CoG positions along the lane [m].
    length : float or array_like
        Car length [m], one for all or one per vehicle (the gap is then between the
        bumpers: half of each car's length from its CoG).

    Returns
    -------
    lead : ndarray of int
        Index of the preceding vehicle (-1 where none).
    gap : ndarray
        Bumper gap to it [m] (inf where none).
    """
    s = np.asarray(s, dtype=float)
    n = s.size
    lead = np.full(n, -1)
    gap = np.full(n, np.inf)
    order = np.argsort(s, kind="stable")
    per_car = np.ndim(length) > 0
    for a, b in zip(order[:-1], order[1:], strict=True):
        lead[a] = b
        gap[a] = s[b] - s[a] - (0.5 * (length[a] + length[b]) if per_car else length)
    return lead, gap


def predict(s0, v0, lanes, N: int, Ts: float, p: IDMParams, length: float,
            ev: tuple[float, float, int] | None = None,
            lengths=None) -> tuple[np.ndarray, np.ndarray]:
    """Predict vehicles over ``N`` steps of ``Ts`` [s] by the IDM (8a) with forward Euler,
    each following the next vehicle ahead in its lane and keeping its current speed as
    desired speed (the prediction of :func:`steerguard.control.constraints.predict_targets`).

    Scalar arithmetic on Python floats: for the few vehicles of a scene this is about ten
    times faster than NumPy on arrays of one or two elements, and it gives the same bits
    (the same IEEE operations in the same order; a square is a product as in NumPy).

    Parameters
    ----------
    s0 : sequence of float
        Arc lengths at the start [m] (finite).
    v0 : sequence of float
        Speeds at the start [m/s], at least 0 (finite).
    lanes : sequence of int
        Lane of each vehicle [-].
    N : int
        Steps [-].
    Ts : float
        Step [s].
    p : IDMParams
        IDM parameters (a, b [m/s^2], d0 [m], T [s], delta [-], b_max [m/s^2]).
    length : float
        Car length [m], for the bumper gaps.
    ev : (float, float, int), optional
        The EV's arc length [m], its constant speed [m/s] and lane: then it leads the
        vehicles behind it in that lane, placed after vehicles at the same arc length.
    lengths : sequence of float, optional
        Each vehicle's own length [m] (the gap is then between the bumpers, half of each
        car's length from its CoG; the EV's is ``length``); None: ``length`` for all.
        A vehicle standing still at the start (speed 0) stays where it is.

    Returns
    -------
    s, v : ndarray
        Arc lengths [m] and speeds [m/s], shape ``(n, N + 1)``.
    """
    n = len(s0)
    s = [float(x) for x in s0]
    v = [float(x) for x in v0]
    lanes = [int(x) for x in lanes]
    v_des = [x if x > 0.1 else 0.1 for x in v]  # np.maximum(v, 0.1)
    standing = [x <= 0.0 for x in v]
    own = lengths is not None
    L = [float(x) for x in lengths] if own else [length] * n
    S, V = [s], [v]
    sab = 2.0 * math.sqrt(p.a * p.b)
    pa, delta, T, d0, b_max = p.a, p.delta, p.T, p.d0, -p.b_max
    mates = [[q for q in range(n) if q != j and lanes[q] == lanes[j]] for j in range(n)]
    ev_here = [ev is not None and lanes[j] == ev[2] for j in range(n)]
    for i in range(N):
        e = ev[0] + i * Ts * ev[1] if ev is not None else 0.0
        acc = [0.0] * n
        for j in range(n):
            sj, vj = s[j], v[j]
            # The leader: the next one after j in a stable sort on s of its lane (preceding),
            # the EV placed after the vehicles of its lane.
            lead_s = lead_v = None
            lead_q = -1
            lead_len = length
            for q in mates[j]:
                sq = s[q]
                if (sq > sj or (sq == sj and q > j)) and (
                        lead_s is None or sq < lead_s or (sq == lead_s and q < lead_q)):
                    lead_s, lead_v, lead_q, lead_len = sq, v[q], q, L[q]
            if ev_here[j] and e >= sj and (lead_s is None or e < lead_s):
                lead_s, lead_v, lead_len = e, ev[1], length
            free = 1.0 - ((vj if vj > 0.0 else 0.0) / v_des[j]) ** delta  # (8a)
            if lead_s is None:
                a = pa * free
            else:
                gap = lead_s - sj - (0.5 * (L[j] + lead_len) if own else length)
                d = T * vj + vj * (vj - lead_v) / sab
                d_star = d0 + (d if d > 0.0 else 0.0)  # (8b)
                r = d_star / (gap if gap > 1e-3 else 1e-3)
                a = pa * (free - r * r)  # (8a)
            acc[j] = a if a > b_max else b_max
        s = [s[j] + Ts * v[j] for j in range(n)]
        v = [0.0 if standing[j] else max(v[j] + Ts * acc[j], 0.0) for j in range(n)]
        S.append(s)
        V.append(v)
    return np.array(S).T.reshape(n, N + 1), np.array(V).T.reshape(n, N + 1)
