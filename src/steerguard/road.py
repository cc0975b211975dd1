"""Lanes, lane membership and curvature of the road as a function of the arc length s
along the reference line (the EV's starting-lane centre line), (1f) and section 9 of
docs/equations.md.

Without a :class:`~steerguard.params.RoadProfile` the road is the constant one: lanes of
width ``lane_width`` centred at ``lane * lane_width`` and curvature ``curvature``; every
lookup then ignores ``s``. With a profile the curvature and the lane boundaries are
interpolated linearly in s and clamped at the profile's ends. Lanes are numbered relative
to the starting lane (+1 left, -1 right); a lateral offset beyond the road's edges falls
in virtual lanes of the nominal width beyond them (they never exist, :func:`has_lane`).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from .params import RoadParams, VehicleParams

__all__ = ["curvature_at", "boundaries_at", "lane_of", "lanes_of", "lane_span", "lane_centre",
           "body_lanes", "body_span", "has_lane"]


def _interp_rows(road: RoadParams, s):
    """Boundary rows [m] at ``s`` [m]: shape (rows,) for a scalar, (rows, m) for m values."""
    ss, _, b = road.profile.arrays()
    x = np.clip(np.asarray(s, dtype=float), ss[0], ss[-1])
    i = np.minimum(np.searchsorted(ss, x, side="right") - 1, ss.size - 2)
    w = (x - ss[i]) / (ss[i + 1] - ss[i])
    return b[:, i] * (1.0 - w) + b[:, i + 1] * w


def curvature_at(road: RoadParams, s):
    """Curvature of the reference line [1/m] at arc length ``s`` [m].

    Parameters
    ----------
    road : RoadParams
        The road (constant curvature, or its profile).
    s : float or array_like
        Arc length along the reference line [m].

    Returns
    -------
    float or ndarray
        kappa(s) [1/m], positive turning left; the shape of ``s``.
    """
    if road.profile is None:
        return road.curvature if np.ndim(s) == 0 else np.full(np.shape(s), road.curvature)
    if np.ndim(s) == 0:
        pr = road.profile
        i, w = pr.at(s)
        return (1.0 - w) * pr.kappa[i] + w * pr.kappa[i + 1]
    ss, kk, _ = road.profile.arrays()
    return np.interp(s, ss, kk)


def boundaries_at(road: RoadParams, s=0.0) -> np.ndarray:
    """Lateral offsets [m] of the lane boundaries at ``s`` [m], right to left.

    Parameters
    ----------
    road : RoadParams
        The road.
    s : float or array_like, optional
        Arc length [m].

    Returns
    -------
    ndarray
        Shape ``(lanes_right + lanes_left + 2,)`` for a scalar ``s``, with a trailing axis
        for an array.
    """
    if road.profile is None:
        k = np.arange(-road.lanes_right, road.lanes_left + 2) - 0.5
        edges = k * road.lane_width
        return edges if np.ndim(s) == 0 else np.repeat(edges[:, None], np.size(s), axis=1)
    return _interp_rows(road, s)


def lane_of(road: RoadParams, ey: float, s: float = 0.0) -> int:
    """Lane index of a lateral offset ``ey`` [m] from the reference line at ``s`` [m].

    Parameters
    ----------
    road : RoadParams
        The road.
    ey : float
        Lateral offset from the starting lane's centre line [m], positive to the left.
    s : float, optional
        Arc length [m] (ignored on a constant road).

    Returns
    -------
    int
        Lane, relative to the starting lane (+1 left, -1 right) [-]; a lane of width 0
        there is never the answer.
    """
    if road.profile is None:
        return int(math.floor(ey / road.lane_width + 0.5))
    i, f = road.profile.at(s)
    b = [(1.0 - f) * r[i] + f * r[i + 1] for r in road.profile.boundaries]
    w = road.lane_width
    # Beyond the edges, virtual lanes of the nominal width; a line belongs to the lane on
    # its left, as on the constant road (1e-9: the rounding of the division).
    if ey < b[0]:
        return -road.lanes_right - int(math.ceil((b[0] - ey) / w - 1e-9))
    if ey >= b[-1]:
        return road.lanes_left + 1 + int(math.floor((ey - b[-1]) / w + 1e-9))
    return bisect.bisect_right(b, ey) - 1 - road.lanes_right


def lanes_of(road: RoadParams, ey, s) -> np.ndarray:
    """:func:`lane_of` of many offsets at once: the same lanes, element by element.

    Parameters
    ----------
    road : RoadParams
        The road.
    ey : array_like
        Lateral offsets from the starting lane's centre line [m], positive to the left.
    s : array_like
        Arc lengths [m], the shape of ``ey`` (ignored on a constant road).

    Returns
    -------
    ndarray
        Lanes (int), relative to the starting lane (+1 left, -1 right) [-], the shape of
        ``ey``.
    """
    ey = np.asarray(ey, dtype=float)
    if road.profile is None:
        return np.floor(ey / road.lane_width + 0.5).astype(int)
    shape = ey.shape
    e = ey.ravel()
    b = _interp_rows(road, np.broadcast_to(np.asarray(s, dtype=float), shape).ravel())
    w, lo, hi = road.lane_width, b[0], b[-1]
    inside = (b <= e).sum(axis=0) - 1 - road.lanes_right  # bisect_right on ordered rows
    right = -road.lanes_right - np.ceil((lo - e) / w - 1e-9).astype(int)
    left = road.lanes_left + 1 + np.floor((e - hi) / w + 1e-9).astype(int)
    out = np.where(e < lo, right, np.where(e >= hi, left, inside))
    return out.reshape(shape)


def lane_span(road: RoadParams, lane: int, s=0.0):
    """Right and left edge [m] of lane ``lane`` at ``s`` [m], as lateral offsets.

    Parameters
    ----------
    road : RoadParams
        The road.
    lane : int
        Lane, relative to the starting lane (+1 left, -1 right) [-].
    s : float or array_like, optional
        Arc length [m] (ignored on a constant road).

    Returns
    -------
    tuple
        Right and left edge [m] (floats, or arrays of the shape of ``s``).
    """
    w = road.lane_width
    if road.profile is None:
        c = lane * w
        lo, hi = c - 0.5 * w, c + 0.5 * w
        if np.ndim(s) == 0:
            return lo, hi
        return np.full(np.shape(s), lo), np.full(np.shape(s), hi)
    j = lane + road.lanes_right
    if np.ndim(s) == 0:  # plain floats from the rows it needs (fast at every step)
        rows = road.profile.boundaries
        i, f = road.profile.at(s)
        last = len(rows) - 1

        def edge(r: int) -> float:
            return (1.0 - f) * rows[r][i] + f * rows[r][i + 1]
    else:
        b = _interp_rows(road, s)
        last = b.shape[0] - 1

        def edge(r: int) -> np.ndarray:
            return b[r]
    # Beyond the outermost boundaries: virtual lanes of the nominal width.
    if j < 0:
        return edge(0) + j * w, edge(0) + (j + 1) * w
    if j >= last:
        return edge(last) + (j - last) * w, edge(last) + (j - last + 1) * w
    return edge(j), edge(j + 1)


def lane_centre(road: RoadParams, lane: int, s=0.0):
    """Centre line [m] of lane ``lane`` at ``s`` [m], as a lateral offset.

    Parameters
    ----------
    road : RoadParams
        The road.
    lane : int
        Lane, relative to the starting lane (+1 left, -1 right) [-].
    s : float or array_like, optional
        Arc length [m] (ignored on a constant road).

    Returns
    -------
    float or ndarray
        Lateral offset of the lane's centre [m], positive to the left.
    """
    if road.profile is None:
        c = lane * road.lane_width
        return c if np.ndim(s) == 0 else np.full(np.shape(s), c)
    lo, hi = lane_span(road, lane, s)
    return 0.5 * (lo + hi)


def body_lanes(road: RoadParams, vehicle: VehicleParams, ey: float, s: float = 0.0,
               width: float | None = None) -> set[int]:
    """Lanes that a car body of width ``vehicle.width`` centred at ``ey`` [m] touches.

    Parameters
    ----------
    road : RoadParams
        The road.
    vehicle : VehicleParams
        Car width [m] (the body is taken road-aligned).
    ey : float
        Lateral offset of the body's centre [m], positive to the left.
    s : float, optional
        Arc length [m] (ignored on a constant road).
    width : float, optional
        The body's own width [m], instead of ``vehicle.width``.

    Returns
    -------
    set of int
        Relative lane indices [-] (lanes of width 0 at ``s`` excluded).
    """
    half = 0.5 * (vehicle.width if width is None else width)
    lo = lane_of(road, ey - half + 1e-12, s)
    hi = lane_of(road, ey + half - 1e-12, s)
    if road.profile is None:
        return set(range(lo, hi + 1))
    out = set()
    for j in range(lo, hi + 1):
        r, left = lane_span(road, j, s)
        if left > r:
            out.add(j)
    return out


def body_span(road: RoadParams, width: float, ey, s_body, s_at=None):
    """The lateral extent [m] of the lanes a road-aligned body touches, step by step: the
    right edge of its rightmost and the left edge of its leftmost lane.

    Parameters
    ----------
    road : RoadParams
        The road.
    width : float
        The body's width [m].
    ey : array_like
        Lateral offset of the body's centre per step [m].
    s_body : array_like
        Its arc length per step [m] (which lanes it touches there).
    s_at : array_like, optional
        Arc length per step where the edges are read [m] (e.g. another car's, beside it);
        default ``s_body``.

    Returns
    -------
    lo, hi : ndarray
        Right and left edge [m], the broadcast shape of the inputs.
    """
    ey, s_body = np.broadcast_arrays(np.asarray(ey, dtype=float),
                                     np.asarray(s_body, dtype=float))
    s_at = s_body if s_at is None else np.broadcast_to(np.asarray(s_at, dtype=float), ey.shape)
    lo, hi = np.empty(ey.shape), np.empty(ey.shape)
    vp = _BODY
    if road.profile is None:  # the edges do not depend on s
        cache: dict[float, tuple[float, float]] = {}
        for k in np.ndindex(ey.shape):
            e = float(ey[k])
            if e not in cache:
                lanes = body_lanes(road, vp, e, width=width)
                cache[e] = (lane_span(road, min(lanes))[0], lane_span(road, max(lanes))[1])
            lo[k], hi[k] = cache[e]
        return lo, hi
    for k in np.ndindex(ey.shape):
        lanes = body_lanes(road, vp, float(ey[k]), float(s_body[k]), width=width)
        if not lanes:  # only on lanes of width 0: the lane of its centre
            lanes = {lane_of(road, float(ey[k]), float(s_body[k]))}
        lo[k] = lane_span(road, min(lanes), float(s_at[k]))[0]
        hi[k] = lane_span(road, max(lanes), float(s_at[k]))[1]
    return lo, hi


_BODY = VehicleParams()  # body_lanes' default width, replaced by body_span's own


def has_lane(road: RoadParams, lane: int) -> bool:
    """Whether lane ``lane`` (relative index) exists on ``road`` (somewhere along it: a
    lane of a profile may narrow to width 0, see :func:`lane_span`).

    Parameters
    ----------
    road : RoadParams
        Lanes to the left and right of the starting lane [-].
    lane : int
        Lane, relative to the starting lane (+1 left, -1 right) [-].

    Returns
    -------
    bool
    """
    return -road.lanes_right <= lane <= road.lanes_left
