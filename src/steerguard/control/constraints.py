"""Safety box (9), TV prediction by the IDM, and the lateral bounds (10) over the horizon,
generalised to any number of TVs and to both neighbouring lanes (docs/equations.md
sections 5 and 9).

The bounds are computed before a solve and stay fixed during it: the EV's s is predicted at
constant speed, each TV by the IDM, its lateral position held (docs/equations.md section
9, also "The road along s" and "A TV at any lateral position").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from itertools import accumulate

import numpy as np

from ..docfill import fill_doc
from ..models.idm import idm_accel, preceding
from ..models.idm import predict as idm_predict
from ..params import IDMParams, RoadParams, SafetyParams, VehicleParams
from ..road import curvature_at, has_lane, lane_centre, lane_of, lane_span
from ..state import TargetObservation

__all__ = ["Bounds", "box_extent", "predict_targets", "lateral_bounds", "finish_check",
           "finish_clear"]


@dataclass(frozen=True)
class Bounds:
    """Lateral bounds per prediction index 0..N (index 0 is the measured state, not
    constrained) and the predictions they were built from."""

    ey_min: np.ndarray
    """Lower bound on e_y [m], shape (N+1,)."""
    ey_max: np.ndarray
    """Upper bound on e_y [m], shape (N+1,)."""
    s_ev: np.ndarray
    """Predicted EV arc length [m], shape (N+1,)."""
    s_tv: np.ndarray
    """Predicted TV arc lengths [m], shape (n_tv, N+1)."""
    v_tv: np.ndarray
    """Predicted TV speeds [m/s], shape (n_tv, N+1)."""
    home_lane: int
    """The EV's lane at the solve, relative to its starting lane [-]."""
    kappa: np.ndarray | None = None
    """Road curvature at the predicted EV arc lengths [1/m], shape (N+1,) (kappa_i of
    (13b) for i = 0..N-1, from the road the controller knows)."""


def box_extent(v_tv, v_ev, sp: SafetyParams, extra=0.0):
    """Rear and front extent of a TV's safety box [m] (9a), (9b); dv_t = v_t - v_e.

    Parameters
    ----------
    v_tv : float or array_like
        TV speed(s) along the road [m/s].
    v_ev : float or array_like
        EV speed(s) along the road [m/s], broadcast against ``v_tv``.
    sp : SafetyParams
        Constant distance d0 [m] and time gap [s] of the box.
    extra : float or array_like, optional
        Added to both extents [m]: half of how much longer the TV is than the EV (d0 is
        measured for two cars of the EV's length), broadcast against ``v_tv``; default 0.

    Returns
    -------
    tuple of ndarray
        Rear and front extent from the TV's CoG [m], the shape of ``v_tv - v_ev``.
    """
    dv = np.asarray(v_tv, dtype=float) - np.asarray(v_ev, dtype=float)
    d_front = sp.d0 + sp.t_gap * np.maximum(0.0, dv)  # (9a)
    d_rear = sp.d0 - sp.t_gap * np.minimum(0.0, dv)  # (9b)
    if np.any(extra):
        d_front, d_rear = d_front + extra, d_rear + extra
    return d_rear, d_front


def predict_targets(
    targets: tuple[TargetObservation, ...],
    N: int,
    Ts: float,
    idm: IDMParams,
    length: float,
    ev_s: float | None = None,
    ev_v: float | None = None,
    ev_lane: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Predict TVs over N steps of Ts [s] by the IDM with forward Euler.

    Each TV keeps its current speed as desired speed (the controller cannot know the
    driver's wish) and follows the TV ahead of it in its lane (the lane of its CoG); a TV
    standing still at the solve (a static obstacle) stays where it is. When
    ``ev_s``/``ev_v``/``ev_lane`` are given, the EV (moving at constant speed) is a
    preceding vehicle too: the paper's variant, off by default.

    Parameters
    ----------
    targets : tuple of TargetObservation
        The TVs at the solve (arc length [m], speed [m/s], lane, length [m]).
    N : int
        Prediction horizon [steps].
    Ts : float
        Prediction step [s].
    idm : IDMParams
        IDM parameters of the prediction (8a).
    length : float
        Car length [m] of the EV and of every TV without its own length, for the
        bumper-to-bumper gaps.
    ev_s : float, optional
        EV arc length at the solve [m].
    ev_v : float, optional
        EV speed along the road [m/s], held constant.
    ev_lane : int, optional
        EV lane, relative to its starting lane [-].

    Returns
    -------
    tuple of ndarray
        s [m] and v [m/s] of shape (n_tv, N+1).
    """
    n = len(targets)
    s = np.zeros((n, N + 1))
    v = np.zeros((n, N + 1))
    if n == 0:
        return s, v
    with_ev = ev_s is not None and ev_v is not None and ev_lane is not None
    if all(math.isfinite(t.s) and math.isfinite(t.v) for t in targets) and (
            not with_ev or (math.isfinite(ev_s) and math.isfinite(ev_v))):
        own = any(t.length is not None for t in targets)
        return _predict_finite([t.s for t in targets], [max(t.v, 0.0) for t in targets],
                               [t.lane for t in targets], N, Ts, idm, length,
                               (ev_s, ev_v, ev_lane) if with_ev else None,
                               [length if t.length is None else t.length for t in targets]
                               if own else None)
    s[:, 0] = [t.s for t in targets]
    v[:, 0] = [max(t.v, 0.0) for t in targets]
    v_des = np.maximum(v[:, 0], 0.1)
    standing = v[:, 0] <= 0.0
    lanes = np.array([t.lane for t in targets])
    own = any(t.length is not None for t in targets)
    lens = np.array([length if t.length is None else t.length for t in targets])
    with_ev = ev_s is not None and ev_v is not None and ev_lane is not None
    for i in range(N):
        gap = np.full(n, np.inf)
        vl = v[:, i].copy()
        for lane in np.unique(lanes):
            idx = np.flatnonzero(lanes == lane)
            pos = s[idx, i]
            spd = v[idx, i]
            ln = lens[idx]
            if with_ev and lane == ev_lane:
                pos = np.append(pos, ev_s + i * Ts * ev_v)
                spd = np.append(spd, ev_v)
                ln = np.append(ln, length)
            lead, g = preceding(pos, ln if own else length)
            for k, j in enumerate(idx):
                if lead[k] >= 0:
                    gap[j] = g[k]
                    vl[j] = spd[lead[k]]
        a = idm_accel(v[:, i], v_des, gap, vl, idm)
        s[:, i + 1] = s[:, i] + Ts * v[:, i]
        v[:, i + 1] = np.where(standing, 0.0, np.maximum(v[:, i] + Ts * a, 0.0))
    return s, v


def _predict_finite(s0: list, v0: list, lanes: list, N: int, Ts: float, idm: IDMParams,
                    length: float, ev: tuple | None, lengths: list | None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`predict_targets` on finite data: the same bits as its NumPy loop, cheaper.

    A TV alone in its lane (no other TV there, and not the EV's lane when the EV leads)
    that stands (v = 0) or moves at 0.1 m/s or more keeps its speed exactly: its desired
    speed is its speed, so (8a) gives ``1 - 1**delta = 0``, and its arc length is the
    running sum of ``Ts v``, added in the Euler loop's order. The other TVs take the
    scalar IDM code of :func:`steerguard.models.idm.predict` (it is fed only them: a lone
    TV leads no one and follows no one).

    Parameters
    ----------
    s0, v0, lanes : list
        Arc lengths [m], speeds [m/s] (at least 0) and lanes [-] of the TVs.
    N : int
        Steps [-].
    Ts : float
        Step [s].
    idm : IDMParams
        IDM of the prediction (8a).
    length : float
        Car length [m] of the EV (and of every TV without ``lengths``).
    ev : (float, float, int) or None
        EV arc length [m], constant speed [m/s] and lane, when it leads (else None).
    lengths : list or None
        Each TV's own length [m]; None: ``length`` for all.

    Returns
    -------
    tuple of ndarray
        s [m] and v [m/s] of shape (n_tv, N+1).
    """
    n = len(s0)
    ev_lane = None if ev is None else ev[2]
    rows_s: list = [None] * n
    rows_v: list = [None] * n
    group = []
    count: dict[int, int] = {}
    for lane in lanes:
        count[lane] = count.get(lane, 0) + 1
    for j in range(n):
        lane, vj = lanes[j], v0[j]
        if 0.0 < vj < 0.1 or lane == ev_lane or count[lane] > 1:
            group.append(j)
            continue
        step = Ts * vj  # (8a) is 0: v_i = v_0, s_i+1 = s_i + Ts v_0
        rows_s[j] = list(accumulate([s0[j]] + [step] * N))
        rows_v[j] = [vj] * (N + 1)
    if len(group) == n:  # no lone TV: the scalar code on the lists as they are
        return idm_predict(s0, v0, lanes, N, Ts, idm, length, ev, lengths)
    if group:
        gs, gv = idm_predict([s0[j] for j in group], [v0[j] for j in group],
                             [lanes[j] for j in group], N, Ts, idm, length, ev,
                             None if lengths is None else [lengths[j] for j in group])
        for k, j in enumerate(group):
            rows_s[j], rows_v[j] = gs[k], gv[k]
    return np.array(rows_s, dtype=float), np.array(rows_v, dtype=float)


def _occupied(road: RoadParams, lane: int, s_tv: np.ndarray, ey_tv: np.ndarray,
              half: np.ndarray) -> np.ndarray:
    """Whether each TV's body overlaps lane ``lane`` at its predicted s (shape of s_tv).

    The body spans ``ey_tv - half`` to ``ey_tv + half`` [m] (road-aligned); touching a
    boundary is not overlapping, and a lane of width 0 is never occupied.
    """
    lo, hi = lane_span(road, lane, s_tv)
    return (ey_tv - half + 1e-12 < hi) & (ey_tv + half - 1e-12 > lo) & (hi > lo)


def lateral_bounds(
    ey0: float,
    s0: float,
    vx0: float,
    targets: tuple[TargetObservation, ...],
    N: int,
    Ts: float,
    road: RoadParams,
    vehicle: VehicleParams,
    safety: SafetyParams,
    idm: IDMParams,
) -> Bounds:
    """Bounds on the EV's e_y at prediction indices 0..N (10), generalised.

    The EV may always use its home lane (the lane its CoG is in at the solve, which is the
    paper's ego lane until a lane change is done), and a neighbouring lane where that lane
    exists and no safety box of a TV in it covers the EV's predicted s. With home lane 0
    and one lane to the left this is eq. (10) less ``safety.margin``. A TV's box closes
    every lane its body overlaps (its own lateral offset and width, held over the horizon;
    by default its lane's centre and the EV's width), and grows by half of how much longer
    it is than the EV. On a road profile the edges are those at the EV's predicted s, and a
    neighbouring lane narrower there than the car with its margins is not usable.

    Parameters
    ----------
    ey0 : float
        EV lateral offset at the solve [m], positive to the left; gives the home lane.
    s0 : float
        EV arc length at the solve [m].
    vx0 : float
        EV longitudinal speed at the solve [m/s], held constant over the horizon.
    targets : tuple of TargetObservation
        The TVs at the solve.
    N : int
        Prediction horizon [steps].
    Ts : float
        Prediction step [s].
    road : RoadParams
        The lanes that exist, their width [m] or, with a profile, their edges [m] and
        the curvature [1/m] along s.
    vehicle : VehicleParams
        EV width [m] and car length [m] (every TV's without its own size).
    safety : SafetyParams
        Safety box (9), margin [m], and whether TVs yield to the EV in the prediction.
    idm : IDMParams
        IDM of the TV prediction.

    Returns
    -------
    Bounds
        e_y bounds [m] at indices 0..N, the road's curvature [1/m] at the predicted s, and
        the predictions they come from.
    """
    w, wc, mg = road.lane_width, vehicle.width, safety.margin
    home = lane_of(road, ey0, s0)
    s_ev = s0 + Ts * vx0 * _arange(N + 1)  # constant speed (docs/equations.md section 9)
    # The paper's variant predicts the TVs with the EV (at constant speed) as a leader.
    ev = dict(ev_s=s0, ev_v=vx0, ev_lane=home) if safety.tv_yields_to_ev else {}
    s_tv, v_tv = predict_targets(
        targets, N, Ts, idm, vehicle.length, **ev,
    )
    if road.profile is None:
        return _constant_road_bounds(home, s_ev, s_tv, v_tv, vx0, targets, road, vehicle,
                                     safety)
    n = len(targets)
    # Each TV's body: its own size (default the EV's), its lateral position held over the
    # horizon (the lane centre at its predicted s where it has none).
    half = np.array([[0.5 * (wc if t.width is None else t.width)] for t in targets])
    extra = np.array([[0.0 if t.length is None else 0.5 * (t.length - vehicle.length)]
                      for t in targets]).reshape(n, 1)
    ey_tv = np.empty((n, N + 1))
    for k, t in enumerate(targets):
        ey_tv[k] = lane_centre(road, t.lane, s_tv[k]) if t.ey is None else t.ey
    d_rear, d_front = box_extent(v_tv, vx0, safety, extra if n else 0.0)
    covered = (s_ev >= s_tv - d_rear) & (s_ev <= s_tv + d_front)  # s_e,i in S_t,i (9)

    def usable(lane: int) -> np.ndarray:
        if not has_lane(road, lane):
            return np.zeros(N + 1, dtype=bool)
        free = np.ones(N + 1, dtype=bool)
        if road.profile is not None:  # the car fits in the lane where it is predicted
            lo, hi = lane_span(road, lane, s_ev)
            free = hi - lo >= wc + 2.0 * mg
        if n == 0:
            return free
        in_lane = _occupied(road, lane, s_tv, ey_tv, half.reshape(n, 1))
        return free & ~np.any(covered & in_lane, axis=0)

    kappa = curvature_at(road, s_ev)
    if road.profile is None:
        centre = home * w
        narrow = 0.5 * (w - wc) - mg  # (10a), (10b) first case, less the margin
        wide = 1.5 * w - 0.5 * wc - mg  # (10b) second case, less the margin
        ey_max = centre + np.where(usable(home + 1), wide, narrow)
        ey_min = centre - np.where(usable(home - 1), wide, narrow)
        return Bounds(ey_min, ey_max, s_ev, s_tv, v_tv, home, kappa)
    # Along s (10): the home lane's edges, or the far edge of a free neighbouring lane.
    r, left = lane_span(road, home, s_ev)
    rr, _ = lane_span(road, home - 1, s_ev)
    _, ll = lane_span(road, home + 1, s_ev)
    ey_max = np.where(usable(home + 1), ll, left) - 0.5 * wc - mg
    ey_min = np.where(usable(home - 1), rr, r) + 0.5 * wc + mg
    return Bounds(ey_min, ey_max, s_ev, s_tv, v_tv, home, kappa)


@functools.cache
def _arange(n: int) -> np.ndarray:
    """``np.arange(n)`` as floats, made once per ``n`` (read only)."""
    a = np.arange(n, dtype=float)
    a.flags.writeable = False
    return a


_FLOAT_ROWS = 3
"""Up to this many TVs in a lane, :func:`_constant_road_bounds` tests its boxes on Python
floats (NumPy's calls cost more for them)."""


def _constant_road_bounds(home: int, s_ev: np.ndarray, s_tv: np.ndarray, v_tv: np.ndarray,
                          vx0: float, targets: tuple[TargetObservation, ...],
                          road: RoadParams, vehicle: VehicleParams, safety: SafetyParams
                          ) -> Bounds:
    """:func:`lateral_bounds` on a constant road, the same bits, cheaper: every lane's edges
    and every TV's lateral position are constant, so whether a TV's body overlaps a lane
    (:func:`_occupied`) is one test per TV, and boxes (9) are built only for the TVs in
    the two neighbouring lanes.

    Parameters
    ----------
    home : int
        The EV's lane at the solve [-].
    s_ev : ndarray
        Predicted EV arc lengths [m], shape (N+1,).
    s_tv, v_tv : ndarray
        Predicted TV arc lengths [m] and speeds [m/s], shape (n_tv, N+1).
    vx0 : float
        EV speed [m/s], held constant.
    targets : tuple of TargetObservation
        The TVs at the solve.
    road, vehicle, safety : RoadParams, VehicleParams, SafetyParams
        As :func:`lateral_bounds`.

    Returns
    -------
    Bounds
        As :func:`lateral_bounds`.
    """
    w, wc, mg, L = road.lane_width, vehicle.width, safety.margin, vehicle.length
    d0, t_gap = safety.d0, safety.t_gap
    n1 = s_ev.size

    def usable(lane: int) -> bool | list | np.ndarray:
        """Whether the EV may use ``lane`` at each step: one bool for all, or per step."""
        if not has_lane(road, lane):
            return False
        c = lane * w
        lo, hi = c - 0.5 * w, c + 0.5 * w  # lane_span on a constant road
        rows, extra = [], []
        for k, t in enumerate(targets):
            ey = t.lane * w if t.ey is None else t.ey  # lane_centre, held
            half = 0.5 * (wc if t.width is None else t.width)
            if ey - half + 1e-12 < hi and ey + half - 1e-12 > lo and hi > lo:  # _occupied
                rows.append(k)
                extra.append(0.0 if t.length is None else 0.5 * (t.length - L))
        if not rows:
            return True
        if len(rows) <= _FLOAT_ROWS:  # Python floats: the same operations, fewer calls
            ev = s_ev.tolist()
            free = [True] * n1
            for k, ex in zip(rows, extra, strict=True):
                for i, (s, v) in enumerate(zip(s_tv[k].tolist(), v_tv[k].tolist(),
                                               strict=True)):
                    dv = v - vx0
                    # max(0, dv) and min(0, dv) as NumPy's: NaN stays NaN (never covered)
                    d_front = d0 + t_gap * (0.0 if dv <= 0.0 else dv) + ex  # (9a)
                    d_rear = d0 - t_gap * (0.0 if dv >= 0.0 else dv) + ex  # (9b)
                    if s - d_rear <= ev[i] <= s + d_front:
                        free[i] = False
            return free
        st = s_tv[rows]
        d_rear, d_front = box_extent(v_tv[rows], vx0, safety,
                                     np.array(extra)[:, None] if any(extra) else 0.0)
        covered = (s_ev >= st - d_rear) & (s_ev <= st + d_front)  # s_e,i in S_t,i (9)
        return ~covered.any(axis=0)

    centre = home * w
    narrow = 0.5 * (w - wc) - mg  # (10a), (10b) first case, less the margin
    wide = 1.5 * w - 0.5 * wc - mg  # (10b) second case, less the margin

    def edge(free, sign: float) -> np.ndarray:
        """``centre + sign * (wide where free, else narrow)`` [m], on floats where it can."""
        if free is True or free is False:
            return np.full(n1, centre + sign * (wide if free else narrow))
        if isinstance(free, list):
            return np.array([centre + sign * (wide if f else narrow) for f in free])
        return centre + sign * np.where(free, wide, narrow)

    ey_max = edge(usable(home + 1), 1.0)
    ey_min = edge(usable(home - 1), -1.0)
    return Bounds(ey_min, ey_max, s_ev, s_tv, v_tv, home, np.full(n1, road.curvature))


_FINISH_P = """s0 : float
    EV arc length at the solve [m].
vx0 : float
    EV longitudinal speed at the solve [m/s], held constant.
targets : tuple of TargetObservation
    The TVs at the solve.
lane : int
    The lane the EV would finish in, relative to its starting lane [-].
n_steps : int
    Steps of the check [-] (its horizon is ``n_steps * Ts``, may exceed the OCP's).
Ts : float
    Step [s].
vehicle : VehicleParams
    Car length [m] for the IDM gaps.
safety : SafetyParams
    Safety box (9): d0 [m], time gap [s].
idm : IDMParams
    IDM of the TV prediction."""


@fill_doc(finish_p=_FINISH_P)
def finish_check(
    s0: float,
    vx0: float,
    targets: tuple[TargetObservation, ...],
    lane: int,
    n_steps: int,
    Ts: float,
    vehicle: VehicleParams,
    safety: SafetyParams,
    idm: IDMParams,
) -> tuple[bool, float]:
    """The EV finishing its lane change into ``lane`` now, against that lane's TVs over
    ``n_steps`` steps of ``Ts``: whether a safety box (9) covers it, and how hard a TV
    brakes to follow it (the finish branch of the bounds, the target lane ahead of the TV).

    Once the EV is in ``lane`` a reacting TV behind it follows it, so the TVs are
    predicted by the IDM (8a) with the EV (at constant speed) as a leader in ``lane``
    (:func:`predict_targets` with ``ev_lane``); a box covers the EV if its predicted s is
    inside a box (9a), (9b) of a TV in ``lane`` at some step 0..n_steps.

    Parameters
    ----------
    {finish_p}

    Returns
    -------
    tuple of (bool, float)
        Whether a box of a TV in ``lane`` covers the EV's predicted s at some step, and the
        largest deceleration of a TV of ``lane`` over the steps [m/s^2] (0 when none
        brakes, or the lane has no TV).
    """
    if not any(t.lane == lane for t in targets):
        return False, 0.0
    s_tv, v_tv = predict_targets(targets, n_steps, Ts, idm, vehicle.length,
                                 ev_s=s0, ev_v=vx0, ev_lane=lane)
    s_ev = s0 + Ts * vx0 * np.arange(n_steps + 1)
    d_rear, d_front = box_extent(v_tv, vx0, safety)
    covered = (s_ev >= s_tv - d_rear) & (s_ev <= s_tv + d_front)
    in_lane = np.array([t.lane == lane for t in targets])
    brake = -np.diff(v_tv[in_lane], axis=1) / Ts
    return bool(np.any(covered[in_lane])), float(brake.max(initial=0.0))


@fill_doc(finish_p=_FINISH_P)
def finish_clear(
    s0: float,
    vx0: float,
    targets: tuple[TargetObservation, ...],
    lane: int,
    n_steps: int,
    Ts: float,
    vehicle: VehicleParams,
    safety: SafetyParams,
    idm: IDMParams,
    max_brake: float = float("inf"),
) -> bool:
    """Whether the EV, finishing its lane change into ``lane`` now, stays ahead of every
    safety box (9) of that lane's TVs over ``n_steps`` steps of ``Ts`` with none of them
    braking harder than ``max_brake`` [m/s^2] (default: any): :func:`finish_check`.

    Parameters
    ----------
    {finish_p}
    max_brake : float, optional
        Largest deceleration a TV of ``lane`` may need to follow the EV [m/s^2]; a
        prediction that brakes harder at any step is not clear (default: any).

    Returns
    -------
    bool
        True when no box of a TV in ``lane`` covers the EV's predicted s and none of its
        TVs brakes harder than ``max_brake``.
    """
    covered, brake = finish_check(s0, vx0, targets, lane, n_steps, Ts, vehicle, safety, idm)
    return not covered and not brake > max_brake
