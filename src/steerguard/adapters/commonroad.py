"""CommonRoad scenarios in and out (extra ``commonroad``: commonroad-io 2026.x,
commonroad-clcs, tomli-w).

Import
    :func:`import_commonroad` turns a CommonRoad XML scenario into a steerguard scenario
    TOML (a road along the arc length and the recorded traffic, replayed) and validates it
    with steerguard's own loader. What cannot be mapped is a :class:`CommonRoadError`
    naming the file and the element id.

    Mapping (road frame: s along the reference line, e_y to the left, (1f)):

    - **Reference line**: the centre line of the ego's lanelet, its predecessors (up to
      :data:`BACK` m behind the ego) and its successors (at a fork the one toward the
      planning problem's goal lanelets, else the straightest), smoothed by a cubic
      smoothing spline and resampled every metre by commonroad-clcs's reference-path
      processing; its curvilinear coordinate system (commonroad-clcs) projects every point
      to (s, e_y). s = 0 is the ego's projection; the ego must lie within
      ``ego_lateral_tol`` of the line (steerguard starts the EV on it).
    - ``[road.profile]``: ``s`` every ``step`` m over the reference line (to the end the
      run can reach, plus a margin); ``kappa`` the smoothed line's curvature there;
      ``boundaries`` the lateral offsets of the same-direction lanes' bounds, found by
      adjacency (``adj_left``/``adj_right`` with the same direction) from every lanelet of
      the reference line and projected. A lane that is missing at some s (it ends, merges
      or has not begun) has width 0 there; an adjacent lanelet running the other way is
      beyond the road edge (the outermost rows). ``lanes_left``/``lanes_right``: the most
      lanes on each side along the line; ``lane_width``: the ego lanelet's mean width.
    - ``[ego]`` speed: the initial state's velocity (5 to 60 m/s, the schema's range).
    - ``[replay]``: every dynamic obstacle's states from the ego's initial time step on,
      each position (the centre of its shape) projected to (s, e_y), v the recorded speed
      times cos(heading), heading its orientation minus the reference line's, its shape's
      length and width; static obstacles as boxes (``static = true``). Dropped (named in
      the description): an obstacle whose first state after t = 0 is off the mapped road
      (outside the reference line's s range, the projection domain or more than
      :data:`OFF_ROAD` m beyond a road edge), one that drives against the road, one without
      an exact position; a trajectory is cut at its first state off the mapped road.
    - ``duration``: the option, else the end of the goal's time interval (else the longest
      trajectory), at least the lane change and 2 s more, at most the time the ego needs at
      its speed to reach the end of the mapped road less 20 m. A recorded vehicle whose
      recording ends before the run keeps its last speed and lateral position
      (:mod:`steerguard.sim.replay`).
    - The driver's manoeuvre is not part of CommonRoad: it comes from ``driver``; default
      a compliant lane change at 2 s over 5 s to the left, or to the right where the ego
      has no lane on its left.

    A scene whose ego has no same-direction lane beside it is refused: the inattentive
    lane change needs a lane to change into.

Export
    :func:`export_run` writes a run folder (:meth:`RunLog.load`) as a CommonRoad XML
    scenario: one lanelet per lane along the road (straight or arc) covering every car's
    path with a margin, each TV as a car with its logged trajectory (a
    ``TrajectoryPrediction``) sampled every ``dt`` (a whole multiple of the log's step), and
    the EV twice: as the planning problem's initial state (so :func:`import_commonroad`
    finds the ego) and as a car obstacle with id :data:`EV_OBSTACLE_ID` carrying its
    trajectory. On import, an obstacle that starts where the ego starts is the ego's own
    record and is skipped. Cartesian positions come from (s, e_y) via the centre line of
    the EV's starting lane, which starts at the origin heading along +x.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..params import DriverParams, RoadParams
from ..record.log import RunLog, write_atomic
from ..registry import controller_kinds
from ..scenario.schema import Scenario, ScenarioError, read_scenario, scenario_from_dict
from ..state import X

try:  # the optional dependencies of the extra
    import tomli_w
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import FileFormat, Interval
    from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.lanelet import Lanelet, LaneletType, LineMarking
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.scenario import Scenario as CRScenario
    from commonroad.scenario.scenario import ScenarioID
    from commonroad.scenario.state import CustomState, InitialState, KSState
    from commonroad.scenario.trajectory import Trajectory
    from commonroad_clcs.clcs import CurvilinearCoordinateSystem
    from commonroad_clcs.config import CLCSParams, ProcessingOption
    from commonroad_clcs.util import resample_polyline
except ImportError as _e:  # pragma: no cover - exercised only without the extra
    _IMPORT_ERROR: ImportError | None = _e
else:
    _IMPORT_ERROR = None

__all__ = ["CommonRoadError", "ImportOptions", "DEFAULT_DRIVER", "EV_OBSTACLE_ID",
           "RoadFrame", "road_frame", "scenario_dict_from_commonroad", "import_commonroad",
           "export_run", "BACK", "OFF_ROAD"]

EV_OBSTACLE_ID = 9000
"""Id of the EV's own trajectory record among the exported dynamic obstacles."""
_TV_ID0 = 1000  # exported TV i has id 1000 + i
_LANELET_ID0 = 100  # exported lane i (relative) has id 100 + lanes_right + i
_PLANNING_PROBLEM_ID = 1

DEFAULT_DRIVER = DriverParams(maneuver="lane-change", direction="left", start=2.0,
                              duration=5.0, behaviour="compliant")
"""The driver of an imported scenario unless told otherwise: the paper case's lane change
(to the right instead where the ego has no lane on its left)."""

BACK = 150.0
"""How far behind the ego the reference line reaches, through predecessors [m]: the
recorded vehicles the sensors see behind the EV."""
OFF_ROAD = 2.0
"""How far beyond a road edge [m] a recorded vehicle's centre may be and still be on the
mapped road (a car on the shoulder)."""
_END_MARGIN = 20.0  # m: the EV's run ends this far before the mapped road does
_SETTLE = 2.0  # s: the default run goes on this long after the lane change
_VIEW = 60.0  # m: the profile reaches this far beyond the EV's last position
_EGO_SAME_AS_OBSTACLE = 0.5  # m: an obstacle starting this close to the ego is the ego
_MIN_LANE = 2.0  # m: a lane narrower than this cannot take a car (RoadParams.lane_width)


class CommonRoadError(ValueError):
    """A CommonRoad file, or a part of it, that cannot be mapped; the message names the file
    and the element id."""


def _need_extra() -> None:
    if _IMPORT_ERROR is not None:
        raise ImportError(f"the CommonRoad adapter needs the 'commonroad' extra (pip install "
                          f"'steerguard[commonroad]'): {_IMPORT_ERROR}") from _IMPORT_ERROR


@dataclass(frozen=True)
class ImportOptions:
    """How to fill in what a CommonRoad file does not say.

    Attributes are validated on construction (``ValueError`` naming the field).
    """

    driver: DriverParams = DEFAULT_DRIVER
    """The simulated driver and his manoeuvre (CommonRoad has none) [-]."""
    auto_direction: bool = True
    """Whether a lane change toward a side where the ego has no same-direction lane goes
    to the other side instead [-] (False: the scenario is refused there)."""
    duration: float | None = None
    """Simulated time [s]; None: the goal's time interval end, else the longest prediction
    (at most what the mapped road allows at the ego's speed)."""
    reactive: bool = False
    """Replay each vehicle until the EV's body enters its lane ahead of it, then drive it
    by the IDM ([replay] reactive) [-]."""
    ego_obstacle: int | None = None
    """Id of a dynamic obstacle to use as the ego when the file has no planning problem
    (that obstacle is then not replayed)."""
    planning_problem: int | None = None
    """Id of the planning problem whose initial state is the ego; None: the only one."""
    controller: str = "rti"
    """Controller kind written to the scenario (one of the registry's kinds)."""
    step: float = 2.0
    """Spacing of the road profile's samples along s [m], 0.5 to 10."""
    smoothing: float = 0.05
    """RMS lateral deviation [m] the smoothing spline allows from the reference lanelets'
    centre line (its smoothing factor is the number of points times its square)."""
    ego_lateral_tol: float = 0.5
    """Largest distance [m] of the ego from the reference line (steerguard starts the EV
    on it)."""

    def __post_init__(self) -> None:
        if self.duration is not None and not (math.isfinite(self.duration)
                                              and self.duration > 0):
            raise ValueError(f"ImportOptions.duration = {self.duration!r}: expected a "
                             "positive time in s")
        if self.controller not in controller_kinds():
            raise ValueError(f"ImportOptions.controller = {self.controller!r}: expected one "
                             f"of {', '.join(controller_kinds())}")
        if not (math.isfinite(self.step) and 0.5 <= self.step <= 10.0):
            raise ValueError(f"ImportOptions.step = {self.step!r}: expected 0.5 to 10 m")
        for n in ("smoothing", "ego_lateral_tol"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ImportOptions.{n} = {v!r}: expected a positive length in m")


# ----------------------------------------------------------------------------- geometry
class RoadFrame:
    """The reference line of an imported scene and its curvilinear frame: (x, y) <-> (s, e_y)
    with s = 0 at the ego's projection (commonroad-clcs's coordinate system, shifted).

    Parameters
    ----------
    centre : ndarray
        The reference lanelets' centre line, (n, 2) [m], in driving order.
    smoothing : float
        RMS deviation [m] allowed to the smoothing spline.
    what : str
        Names the lanelets, for an error message.
    """

    def __init__(self, centre: np.ndarray, smoothing: float, what: str) -> None:
        pts = resample_polyline(np.asarray(centre, dtype=float), step=1.0)
        params = CLCSParams(processing_option=ProcessingOption.SPLINE_SMOOTHING)
        params.spline.smoothing_factor = len(pts) * smoothing ** 2
        params.resampling.fixed_step = 1.0
        try:
            with warnings.catch_warnings():  # scipy's quadrature warns on long lines
                warnings.simplefilter("ignore")
                self._cs = CurvilinearCoordinateSystem(pts, params)
        except Exception as e:  # the C++ backend and its checks raise anything
            raise CommonRoadError(f"{what}: no curvilinear frame along the centre line: "
                                  f"{type(e).__name__}: {e}") from None
        self.s0 = 0.0
        """The frame's own s of the ego [m]; :meth:`at` sets it."""
        self._pos = np.asarray(self._cs.ref_pos, dtype=float)
        self._theta = np.asarray(self._cs.ref_theta, dtype=float)
        self._kappa = np.asarray(self._cs.ref_curv, dtype=float)

    @property
    def s_range(self) -> tuple[float, float]:
        """First and last s of the reference line [m], from the ego."""
        return float(self._pos[0] - self.s0), float(self._pos[-1] - self.s0)

    def at(self, p) -> tuple[float, float]:
        """Put s = 0 at the projection of point ``p``; returns its (s = 0, e_y) [m] (NaN
        when it is outside the projection domain).

        Parameters
        ----------
        p : array_like
            The point (x, y) [m], the ego's position.
        """
        s, ey = self.project(np.asarray(p, dtype=float)[None, :])
        if math.isfinite(s[0]):
            self.s0 += float(s[0])
        return 0.0, float(ey[0])

    def project(self, pts) -> tuple[np.ndarray, np.ndarray]:
        """(s, e_y) [m] of points; NaN where a point is outside the frame's projection
        domain.

        Parameters
        ----------
        pts : array_like
            Points (x, y) [m], shape (n, 2).
        """
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        s, ey = np.full(len(pts), np.nan), np.full(len(pts), np.nan)
        for i, (x, y) in enumerate(pts):
            if self._cs.cartesian_point_inside_projection_domain(x, y):
                try:
                    s[i], ey[i] = self._cs.convert_to_curvilinear_coords(x, y)
                except Exception:  # on the domain's border the backend may still refuse
                    continue
        return s - self.s0, ey

    def cartesian(self, s, ey) -> np.ndarray:
        """(x, y) [m] of road-frame points, shape (n, 2); NaN outside the frame's
        projection domain.

        Parameters
        ----------
        s : array_like
            Arc lengths from the ego along the reference line [m].
        ey : array_like
            Lateral offsets from the reference line [m], positive to the left.
        """
        s, ey = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(ey, dtype=float))
        out = np.full((s.size, 2), np.nan)
        for i, (a, b) in enumerate(zip(s.ravel(), ey.ravel(), strict=True)):
            try:
                out[i] = self._cs.convert_to_cartesian_coords(a + self.s0, b)
            except Exception:  # outside the projection domain: NaN
                continue
        return out

    def heading(self, s) -> np.ndarray:
        """The reference line's heading [rad] at arc lengths ``s``.

        Parameters
        ----------
        s : array_like
            Arc lengths from the ego [m].
        """
        return np.interp(np.asarray(s, dtype=float) + self.s0, self._pos, self._theta)

    def curvature(self, s) -> np.ndarray:
        """The reference line's curvature [1/m] at arc lengths ``s``, positive to the left.

        Parameters
        ----------
        s : array_like
            Arc lengths from the ego [m].
        """
        return np.interp(np.asarray(s, dtype=float) + self.s0, self._pos, self._kappa)


def _point(position) -> np.ndarray:
    """A state's exact position as an array (2,); an uncertain one (a region: a shape) or
    none gives an empty array, which the callers refuse naming the obstacle."""
    try:
        p = np.asarray(position, dtype=float)
    except (TypeError, ValueError):
        return np.zeros(0)
    return p if p.shape == (2,) and np.all(np.isfinite(p)) else np.zeros(0)


def _number(v) -> float | None:
    """A state's exact scalar as a float; an interval (uncertain) or none gives None."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _cartesian(road: RoadParams, s: np.ndarray, ey: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, road heading) [m, m, rad] of road-frame points on a constant-curvature road;
    the EV's starting-lane centre starts at the origin heading along +x."""
    s, ey = np.asarray(s, dtype=float), np.asarray(ey, dtype=float)
    k = road.curvature
    if k == 0.0:
        return s, ey.copy(), np.zeros_like(s)
    R = 1.0 / k  # signed: the centre is at (0, R)
    phi = k * s
    return (R - ey) * np.sin(phi), R - (R - ey) * np.cos(phi), phi


def _wrap(a):
    return (np.asarray(a, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


# ------------------------------------------------------------------------------ import
def _read(path: Path):
    _need_extra()
    if not path.is_file():
        raise CommonRoadError(f"{path}: no such file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return CommonRoadFileReader(str(path)).open()
    except Exception as e:  # the reader raises anything from ParseError to AssertionError
        raise CommonRoadError(f"{path}: not a readable CommonRoad XML scenario: "
                              f"{type(e).__name__}: {e}") from None


def _ego_state(scenario, pps, opts: ImportOptions, src: str):
    """(initial state, id of the obstacle that is the ego or None, goal lanelet ids)."""
    problems = pps.planning_problem_dict if pps is not None else {}
    if opts.ego_obstacle is not None:
        ob = next((o for o in scenario.dynamic_obstacles
                   if o.obstacle_id == opts.ego_obstacle), None)
        if ob is None:
            raise CommonRoadError(f"{src}: ego_obstacle = {opts.ego_obstacle}: no dynamic "
                                  "obstacle with that id")
        return ob.initial_state, ob.obstacle_id, set()
    if not problems:
        raise CommonRoadError(f"{src}: no planning problem, so no ego: expected a "
                              "planningProblem with an initial state, or name a dynamic "
                              "obstacle as the ego (--ego-obstacle ID)")
    if opts.planning_problem is not None:
        if opts.planning_problem not in problems:
            raise CommonRoadError(f"{src}: planning_problem = {opts.planning_problem}: no "
                                  f"such planning problem (have {sorted(problems)})")
        pp = problems[opts.planning_problem]
    elif len(problems) > 1:
        raise CommonRoadError(f"{src}: {len(problems)} planning problems "
                              f"{sorted(problems)}: name one (--planning-problem ID)")
    else:
        pp = next(iter(problems.values()))
    goal = getattr(pp.goal, "lanelets_of_goal_position", None) or {}
    return pp.initial_state, None, {i for ids in goal.values() for i in ids}


def _duration(scenario, pps, opts: ImportOptions, src: str) -> float:
    if opts.duration is not None:
        return float(opts.duration)
    ends = []
    for pp in (pps.planning_problem_dict.values() if pps is not None else ()):
        for st in pp.goal.state_list:
            ts = getattr(st, "time_step", None)
            if isinstance(ts, Interval):
                ends.append(ts.end)
    if not ends:
        ends = [ob.prediction.final_time_step for ob in scenario.dynamic_obstacles
                if isinstance(ob.prediction, TrajectoryPrediction)]
    if not ends or max(ends) <= 0:
        raise CommonRoadError(f"{src}: no goal time interval and no predicted trajectory to "
                              "take the duration from: give it (--duration SECONDS)")
    return float(max(ends) * scenario.dt)


def _heading_of(ll, at_end: bool) -> float:
    c = ll.center_vertices
    d = c[-1] - c[-2] if at_end else c[1] - c[0]
    return math.atan2(d[1], d[0])


def _pick(net, cur, ids, forward: bool, goal: set[int], seen: set[int]):
    """The next lanelet of the reference line among ``ids``: toward the goal, else the
    straightest continuation of ``cur``."""
    cands = [net.find_lanelet_by_id(i) for i in ids if i not in seen]
    cands = [c for c in cands if c is not None]
    if not cands:
        return None
    for c in cands:
        if c.lanelet_id in goal:
            return c
    h = _heading_of(cur, at_end=forward)
    return min(cands, key=lambda c: abs(float(_wrap(_heading_of(c, at_end=not forward) - h))))


def _reference_chain(net, ego_ll, goal: set[int]) -> list:
    """The ego's lanelet with predecessors (up to :data:`BACK` m) and successors, in
    driving order."""
    chain, seen = [ego_ll], {ego_ll.lanelet_id}
    back, cur = 0.0, ego_ll
    while back < BACK and cur.predecessor:
        nxt = _pick(net, cur, cur.predecessor, False, goal, seen)
        if nxt is None:
            break
        seen.add(nxt.lanelet_id)
        chain.insert(0, nxt)
        back += float(nxt.distance[-1])
        cur = nxt
    cur = ego_ll
    while cur.successor:
        nxt = _pick(net, cur, cur.successor, True, goal, seen)
        if nxt is None:
            break
        seen.add(nxt.lanelet_id)
        chain.append(nxt)
        cur = nxt
    return chain


def _beside(net, ll, side: str) -> list:
    """The same-direction lanelets beside ``ll`` on ``side`` ("left"/"right"), nearest
    first, up to the first one running the other way (the road edge)."""
    out, cur, seen = [], ll, {ll.lanelet_id}
    while True:
        adj = getattr(cur, f"adj_{side}")
        if adj is None or not getattr(cur, f"adj_{side}_same_direction") or adj in seen:
            return out
        nxt = net.find_lanelet_by_id(adj)
        if nxt is None:
            return out
        seen.add(adj)
        out.append(nxt)
        cur = nxt


def _bounds_along(frame: RoadFrame, lanelets: list, s: np.ndarray):
    """(right, left, present) of one lane at ``s`` [m]: its bounds' e_y [m] interpolated
    from its lanelets' projected bound vertices, and where a lanelet of it covers s."""
    present = np.zeros(len(s), dtype=bool)
    rs, rd, ls, ld = [], [], [], []
    for ll in lanelets:
        for verts, S, D in ((ll.right_vertices, rs, rd), (ll.left_vertices, ls, ld)):
            ss, dd = frame.project(resample_polyline(np.asarray(verts, float), step=1.0))
            ok = np.isfinite(ss)
            S.append(ss[ok])
            D.append(dd[ok])
        cs, _ = frame.project(ll.center_vertices)
        cs = cs[np.isfinite(cs)]
        if cs.size:
            present |= (s >= cs.min() - 0.5) & (s <= cs.max() + 0.5)  # 0.5 m: rounding
    out = []
    for S, D in ((rs, rd), (ls, ld)):
        S, D = np.concatenate(S), np.concatenate(D)
        if S.size < 2:
            return np.zeros(len(s)), np.zeros(len(s)), np.zeros(len(s), dtype=bool)
        o = np.argsort(S)
        out.append(np.interp(s, S[o], D[o]))
    return out[0], out[1], present


def _profile(net, frame: RoadFrame, chain: list, s: np.ndarray, src: str):
    """(boundaries rows right to left, lanes_left, lanes_right, lanelets per lane)."""
    lanes: dict[int, list] = {0: list(chain)}
    for ll in chain:
        for sign, side in ((1, "left"), (-1, "right")):
            for k, adj in enumerate(_beside(net, ll, side), start=1):
                lanes.setdefault(sign * k, [])
                if adj not in lanes[sign * k]:
                    lanes[sign * k].append(adj)
    n_left = max(j for j in lanes)
    n_right = -min(j for j in lanes)
    geo = {j: _bounds_along(frame, lls, s) for j, lls in lanes.items()}
    rows = np.zeros((n_right + n_left + 2, len(s)))
    r0, l0, _ = geo[0]
    rows[n_right], rows[n_right + 1] = r0, l0
    for j in range(1, n_left + 1):  # leftward: a missing lane collapses onto its right bound
        _, left, present = geo[j]
        inner = rows[n_right + j]
        rows[n_right + j + 1] = np.where(present, np.maximum(left, inner), inner)
    for j in range(1, n_right + 1):
        right, _, present = geo[-j]
        inner = rows[n_right - j + 1]
        rows[n_right - j] = np.where(present, np.minimum(right, inner), inner)
    return rows, n_left, n_right, lanes


def _shape_size(shape) -> tuple[float, float]:
    """(length, width) [m] of an obstacle's shape: a rectangle's, a circle's diameter,
    else the extents of its vertices."""
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width)
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius)
    v = np.asarray(getattr(shape, "vertices", np.zeros((1, 2))), dtype=float)
    ext = v.max(axis=0) - v.min(axis=0)
    return float(ext[0]), float(ext[1])


def _centre(shape, position: np.ndarray, orientation: float) -> np.ndarray:
    """The centre of an obstacle's box from its reference position [m]."""
    shift = float(getattr(shape, "origin_x_shift", 0.0) or 0.0)
    return position - shift * np.array([math.cos(orientation), math.sin(orientation)])


def _states_of(ob) -> list:
    st = [ob.initial_state]
    pred = getattr(ob, "prediction", None)
    if isinstance(pred, TrajectoryPrediction):
        st += list(pred.trajectory.state_list)
    return st


def _recorded(ob, frame: RoadFrame, edges, t0: int, dt: float, t_end: float,
              static: bool) -> tuple[dict | None, str]:
    """The ``[[replay.vehicles]]`` table of obstacle ``ob`` (None: dropped) and why."""
    length, width = _shape_size(ob.obstacle_shape)
    length, width = min(max(length, 0.5), 30.0), min(max(width, 0.3), 4.0)
    s_lo, s_hi = frame.s_range
    t, pts, vel, ori = [], [], [], []
    for st in _states_of(ob):
        ts = getattr(st, "time_step", None)
        p = _point(getattr(st, "position", None))
        o = _number(getattr(st, "orientation", None))
        if not isinstance(ts, int) or p.shape != (2,):
            return None, "no exact position"
        tk = (ts - t0) * dt
        if (tk < -1e-9 and not static) or tk > t_end + 1e-9:
            continue
        o = 0.0 if o is None else o
        t.append(0.0 if static else tk)
        pts.append(_centre(ob.obstacle_shape, p, o))
        vel.append(_number(getattr(st, "velocity", None)))
        ori.append(o)
        if static:
            break
    if not t:
        return None, "no state in the run"
    s, ey = frame.project(np.array(pts))
    on = np.isfinite(s) & (s >= s_lo) & (s <= s_hi)
    on[on] &= ((ey[on] >= np.interp(s[on], edges[0], edges[1]) - OFF_ROAD)
               & (ey[on] <= np.interp(s[on], edges[0], edges[2]) + OFF_ROAD))
    if not on[0]:
        return None, "off the mapped road"
    n = len(on) if on.all() else int(np.argmin(on))  # cut at the first state off the road
    s, ey = s[:n], ey[:n]
    heading = _wrap(np.array(ori[:n]) - frame.heading(s))
    if static:
        heading = heading * 0.0 + float(heading[0])
    elif np.median(np.cos(heading)) < 0:
        return None, "drives against the road"
    v = np.array([np.nan if x is None else x for x in vel[:n]], dtype=float)
    if static:
        v = np.zeros(n)
    elif np.isnan(v).any():
        v = np.abs(np.gradient(s, np.array(t[:n]))) if n > 1 else np.zeros(n)
    else:
        v = v * np.cos(heading)
    v = np.clip(v, 0.0, 70.0)
    rec = {"id": int(ob.obstacle_id), "length": round(length, 4), "width": round(width, 4)}
    if static:
        rec["static"] = True
    rec.update(t=[round(x, 6) for x in t[:n]], s=[round(float(x), 4) for x in s],
               ey=[round(float(x), 4) for x in ey], v=[round(float(x), 4) for x in v],
               heading=[round(float(x), 5) for x in heading])
    return rec, ""


def scenario_dict_from_commonroad(path: str | Path, options: ImportOptions | None = None
                                  ) -> dict:
    """The steerguard scenario (a TOML-shaped dict, see ``steerguard.scenario.schema``) of
    the CommonRoad XML file ``path``.

    Parameters
    ----------
    path : str or Path
        CommonRoad XML scenario file.
    options : ImportOptions, optional
        How to fill in what the file does not say (driver, duration, reactive replay, ego
        choice, profile step and smoothing); default ``ImportOptions()``.

    Returns
    -------
    dict
        The scenario as the TOML file would hold it (SI units).

    Raises
    ------
    CommonRoadError
        Naming the file and the element id for what cannot be mapped.
    ImportError
        Without the ``commonroad`` extra.
    """
    return _convert(path, options)[0]


def road_frame(path: str | Path, options: ImportOptions | None = None) -> RoadFrame:
    """The reference line and curvilinear frame the import of ``path`` maps onto (s = 0 at
    the ego), to map an imported scene's (s, e_y) back to the file's (x, y).

    Parameters
    ----------
    path : str or Path
        CommonRoad XML scenario file.
    options : ImportOptions, optional
        As for :func:`import_commonroad`.
    """
    return _convert(path, options)[1]


def _convert(path: str | Path, options: ImportOptions | None) -> tuple[dict, RoadFrame]:
    """The scenario dict and the road frame."""
    opts = options or ImportOptions()
    path = Path(path)
    src = str(path)
    scenario, pps = _read(path)
    net = scenario.lanelet_network
    ego0, ego_ob_id, goal = _ego_state(scenario, pps, opts, src)
    pos = _point(getattr(ego0, "position", None))
    v_ego = _number(getattr(ego0, "velocity", None))
    if pos.shape != (2,) or v_ego is None:
        who = "the ego" if ego_ob_id is None else f"dynamic obstacle {ego_ob_id} (the ego)"
        raise CommonRoadError(f"{src}: {who}: its initial state has no exact position and "
                              "velocity (an uncertain region or interval cannot be an ego)")
    ori = _number(getattr(ego0, "orientation", None))

    # The ego's lanelet: the one containing its position whose direction matches its heading.
    ids = net.find_lanelet_by_position([pos])[0]
    if not ids:
        raise CommonRoadError(f"{src}: the ego at ({pos[0]:.2f}, {pos[1]:.2f}) m is on no "
                              "lanelet")
    cands = [net.find_lanelet_by_id(i) for i in ids]

    def _misfit(ll):
        k = int(np.argmin(np.hypot(*(ll.center_vertices - pos).T)))
        k = min(k, len(ll.center_vertices) - 2)
        d = ll.center_vertices[k + 1] - ll.center_vertices[k]
        against = ori is not None and math.cos(math.atan2(d[1], d[0]) - ori) < 0
        return (against, float(np.min(np.hypot(*(ll.center_vertices - pos).T))))
    ego_ll = min(cands, key=_misfit)
    if _misfit(ego_ll)[0]:
        raise CommonRoadError(f"{src}: the ego drives against lanelet {ego_ll.lanelet_id}")

    chain = _reference_chain(net, ego_ll, goal)
    names = ", ".join(str(ll.lanelet_id) for ll in chain)
    where = f"{src}: lanelets {names}" if len(chain) > 1 else f"{src}: lanelet {names}"
    centre = np.vstack([chain[0].center_vertices]
                       + [ll.center_vertices[1:] for ll in chain[1:]])
    frame = RoadFrame(centre, opts.smoothing, where)
    _, ey_ego = frame.at(pos)
    if not (math.isfinite(ey_ego) and abs(ey_ego) <= opts.ego_lateral_tol):
        raise CommonRoadError(f"{src}: the ego is {ey_ego:.2f} m off the centre line of "
                              f"lanelet {ego_ll.lanelet_id}: expected it within "
                              f"{opts.ego_lateral_tol} m (steerguard starts the EV on its "
                              "lane centre)")

    drv = opts.driver
    s_lo, s_hi = frame.s_range
    s_lo = max(s_lo, -BACK)
    duration = _duration(scenario, pps, opts, src)
    if opts.duration is None:  # the manoeuvre and a settling time, on the mapped road
        if drv.maneuver == "lane-change":
            duration = max(duration, drv.start + drv.duration + _SETTLE)
        cap = max((s_hi - _END_MARGIN) / max(v_ego, 1e-6), 0.0)
        duration = min(duration, math.floor(cap * 10.0) / 10.0)  # whole 0.1 s steps
    reach = v_ego * duration + _END_MARGIN + _VIEW  # the EV's run, the sensors' view ahead
    s_end = min(s_hi, reach)
    n = max(2, int(math.floor((s_end - s_lo) / opts.step)) + 1)
    s_grid = s_lo + opts.step * np.arange(n)
    rows, n_left, n_right, lanes = _profile(net, frame, chain, s_grid, src)
    kappa = frame.curvature(s_grid)

    # The lane change needs a same-direction lane beside the ego.
    j0 = int(np.argmin(np.abs(s_grid)))
    width = rows[1:, j0] - rows[:-1, j0]
    has_left = n_left >= 1 and width[n_right + 1] >= _MIN_LANE
    has_right = n_right >= 1 and width[n_right - 1] >= _MIN_LANE
    if not (has_left or has_right):
        why = []
        for side in ("left", "right"):
            adj = getattr(ego_ll, f"adj_{side}")
            if adj is not None and not getattr(ego_ll, f"adj_{side}_same_direction"):
                why.append(f"lanelet {adj} on its {side} runs the other way")
        raise CommonRoadError(f"{src}: the ego's lanelet {ego_ll.lanelet_id} has no "
                              "same-direction lane beside it"
                              + (f" ({'; '.join(why)})" if why else "")
                              + ": steerguard's lane change needs a lane to change into")
    ego_w = ego_ll.left_vertices - ego_ll.right_vertices
    lane_width = float(np.mean(np.hypot(*ego_w.T)))

    # Recorded traffic.
    edges = (s_grid, rows[0], rows[-1])
    t0 = int(getattr(ego0, "time_step", 0) or 0)
    vehicles, dropped = [], []
    obstacles = [(ob, False) for ob in scenario.dynamic_obstacles] + \
                [(ob, True) for ob in scenario.static_obstacles]
    for ob, static in sorted(obstacles, key=lambda o: o[0].obstacle_id):
        if ob.obstacle_id == ego_ob_id:
            continue
        st = ob.initial_state
        p = _point(getattr(st, "position", None))
        if (not static and ego_ob_id is None and p.shape == (2,)
                and getattr(st, "time_step", None) == t0
                and np.hypot(*(p - pos)) < _EGO_SAME_AS_OBSTACLE):
            continue  # the ego's own trajectory record (as export_run writes it)
        rec, why = _recorded(ob, frame, edges, t0, scenario.dt, duration, static)
        if rec is None:
            dropped.append(f"{ob.obstacle_id} ({why})")
        else:
            vehicles.append(rec)

    if opts.auto_direction and drv.maneuver == "lane-change" and not (
            has_left if drv.direction == "left" else has_right):
        drv = replace(drv, direction="right" if drv.direction == "left" else "left")
    driver = {"maneuver": drv.maneuver, "behaviour": drv.behaviour}
    if drv.maneuver == "lane-change":
        driver.update(direction=drv.direction, start=drv.start, duration=drv.duration)
    d = {
        "name": path.stem,
        "description": (f"Imported from CommonRoad {path.name} ({scenario.scenario_id}): "
                        f"{len(vehicles)} recorded vehicles replayed"
                        + (f"; dropped: {', '.join(dropped)}" if dropped else "")
                        + "; driver manoeuvre from the import options"),
        "duration": round(duration, 4),
        "road": {"lane_width": round(lane_width, 4), "lanes_left": n_left,
                 "lanes_right": n_right, "curvature": 0.0,
                 "profile": {"s": [round(float(x), 4) for x in s_grid],
                             "kappa": [float(f"{k:.6g}") for k in kappa],
                             "boundaries": [[round(float(x), 4) for x in r] for r in rows]}},
        "ego": {"speed": round(v_ego, 4)},
        "driver": driver,
        "replay": {"reactive": opts.reactive, "vehicles": vehicles},
        "controller": {"kind": opts.controller},
    }
    return d, frame


def import_commonroad(path: str | Path, out: str | Path,
                      options: ImportOptions | None = None) -> Scenario:
    """Write the steerguard scenario TOML ``out`` for the CommonRoad file ``path`` and return
    it as loaded back by steerguard's loader (so what was written is what validates).

    Parameters
    ----------
    path : str or Path
        CommonRoad XML scenario file.
    out : str or Path
        Scenario TOML file to write (its folder is created; written atomically).
    options : ImportOptions, optional
        How to fill in what the file does not say; default ``ImportOptions()``.

    Returns
    -------
    Scenario
        The written file, as read back by :func:`~steerguard.scenario.schema.read_scenario`.

    Raises
    ------
    CommonRoadError
        For what cannot be mapped (naming the file and the element id).
    ScenarioError
        When the mapped scenario breaks steerguard's schema (e.g. the ego's speed); the
        message names the TOML key.
    """
    opts = options or ImportOptions()
    d, _ = _convert(path, opts)
    out = Path(out)
    header = (f"# Imported by `steerguard commonroad import` from {Path(path).name}.\n"
              "# CommonRoad has no driver manoeuvre: [driver] comes from the import options.\n"
              "# [replay]: the recorded vehicles along the reference line, replayed.\n")
    try:  # validate before anything is written: a refused import leaves no file
        scenario_from_dict(d, str(out))
    except ScenarioError as e:
        raise ScenarioError(f"{e} (from {path})") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, header + tomli_w.dumps(d))
    return read_scenario(out)


# ------------------------------------------------------------------------------ export
def _bound(road: RoadParams, s: np.ndarray, ey: float) -> np.ndarray:
    x, y, _ = _cartesian(road, s, np.full_like(s, ey))
    return np.column_stack([x, y])


def _states(road, s, ey, heading_err, v, steer, steps) -> list:
    x, y, phi = _cartesian(road, s, ey)
    return [KSState(time_step=int(k), position=np.array([x[i], y[i]]),
                    steering_angle=float(steer[i]), velocity=float(v[i]),
                    orientation=float(phi[i] + heading_err[i]))
            for i, k in enumerate(steps)]


def _obstacle(ob_id, shape, states) -> DynamicObstacle:
    s0 = states[0]
    init = InitialState(time_step=0, position=s0.position, orientation=s0.orientation,
                        velocity=s0.velocity, acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
    pred = TrajectoryPrediction(Trajectory(1, states[1:]), shape) if len(states) > 1 else None
    return DynamicObstacle(ob_id, ObstacleType.CAR, shape, init, pred)


def export_run(run: str | Path | RunLog, out: str | Path, dt: float = 0.1) -> Path:
    """Write a run as a CommonRoad XML scenario (see the module's docstring).

    Parameters
    ----------
    run : str, Path or RunLog
        A run folder (log.csv, meta.json) or a :class:`RunLog`.
    out : str or Path
        The XML file to write (overwritten).
    dt : float, optional
        CommonRoad time step [s]; a whole multiple of the log's step.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    CommonRoadError
        When the run's meta lacks the road or ``dt`` is not a multiple of its step.
    """
    _need_extra()
    log = run if isinstance(run, RunLog) else RunLog.load(run)
    src = "<RunLog>" if isinstance(run, RunLog) else str(Path(run) / "meta.json")
    if "road" not in log.meta.get("params", {}):
        raise CommonRoadError(f"{src}: params.road missing: expected the meta of a "
                              "steerguard run")
    sc = log.record.scenario
    road, vp, steering_ratio, dt_log = sc.road, sc.vehicle, sc.steering.ratio, sc.plant.dt
    m = round(dt / dt_log)
    if not (math.isfinite(dt) and m >= 1 and abs(m * dt_log - dt) < 1e-9):
        raise CommonRoadError(f"dt = {dt!r}: expected a whole multiple of the log's step "
                              f"{dt_log} s")
    idx = np.arange(0, log.t.size, m)
    steps = np.rint(log.t[idx] / dt).astype(int)

    s_ev, ey_ev, epsi = log.column("s"), log.column("ey"), log.column("epsi")
    all_s = np.concatenate([s_ev, log.tv_s.ravel()])
    margin = 2.0 * vp.length + 20.0
    s0, s1 = float(all_s.min() - margin), float(all_s.max() + margin)
    s_pts = np.linspace(s0, s1, max(2, int(math.ceil((s1 - s0) / 2.0)) + 1))  # every <= 2 m

    name = "".join(ch for ch in sc.name if ch.isalnum())
    cr = CRScenario(dt=dt, scenario_id=ScenarioID(country_id="ZAM", map_name=name or "run",
                                                  map_id=1))
    w = road.lane_width
    lanes = range(-road.lanes_right, road.lanes_left + 1)
    lanelets = []
    for i in lanes:
        lid = _LANELET_ID0 + road.lanes_right + i
        left_ok, right_ok = i < road.lanes_left, i > -road.lanes_right
        lanelets.append(Lanelet(
            _bound(road, s_pts, (i + 0.5) * w), _bound(road, s_pts, i * w),
            _bound(road, s_pts, (i - 0.5) * w), lid,
            adjacent_left=lid + 1 if left_ok else None,
            adjacent_left_same_direction=True if left_ok else None,
            adjacent_right=lid - 1 if right_ok else None,
            adjacent_right_same_direction=True if right_ok else None,
            line_marking_left_vertices=LineMarking.DASHED if left_ok else LineMarking.SOLID,
            line_marking_right_vertices=LineMarking.DASHED if right_ok else LineMarking.SOLID,
            lanelet_type={LaneletType.HIGHWAY}))
    cr.add_objects(lanelets)

    shape = RectObstacleShape(width=vp.width, length=vp.length)
    zeros = np.zeros(idx.size)
    for j in range(log.n_tv):
        st = _states(road, log.tv_s[idx, j], log.tv_ey[idx, j], zeros, log.tv_v[idx, j],
                     zeros, steps)
        cr.add_objects(_obstacle(_TV_ID0 + j, shape, st))
    ev = _states(road, s_ev[idx], ey_ev[idx], epsi[idx], log.column("vx")[idx],
                 log.column("theta")[idx] / steering_ratio, steps)
    cr.add_objects(_obstacle(EV_OBSTACLE_ID, shape, ev))

    x0 = log.x[0]
    init = InitialState(time_step=0, position=ev[0].position, orientation=ev[0].orientation,
                        velocity=float(x0[X.VX]), acceleration=0.0, yaw_rate=float(x0[X.R]),
                        slip_angle=float(math.atan2(x0[X.VY], x0[X.VX])))
    goal = GoalRegion([CustomState(time_step=Interval(int(steps[-1]), int(steps[-1])))])
    pps = PlanningProblemSet([PlanningProblem(_PLANNING_PROBLEM_ID, init, goal)])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = CommonRoadFileWriter(cr, pps, author="steerguard", affiliation="steerguard",
                                  source=f"steerguard run {sc.name} "
                                         f"({log.record.controller})",
                                  tags=set(), decimal_precision=4, file_format=FileFormat.XML)
    # Through a fresh temporary file: the writer prints a line when it replaces a file, and
    # a crash must not leave half a file where a result was.
    tmp = out.with_name(out.name + ".tmp")
    tmp.unlink(missing_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer.write_to_file(str(tmp), OverwriteExistingFile.ALWAYS)
    os.replace(tmp, out)
    return out

