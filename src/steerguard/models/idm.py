"""Intelligent Driver Model for target vehicles (docs/equations.md section 4), and the
choice of each vehicle's preceding vehicle on one lane.

NumPy only: the IDM runs in the simulator and in the controller's prediction of the TVs,
never inside the OCP (the bounds are fixed during one solve, docs/equations.md section 9).
"""

from __future__ import annotations

import numpy as np

from ..params import IDMParams

__all__ = ["idm_accel", "desired_gap", "equilibrium_gap", "preceding"]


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
