"""CommonRoad import/export (extra ``commonroad``): a run exported and imported again gives
the same outcome; a scenario built with commonroad-io imports and runs; what cannot be
mapped is a clear error naming the file and the element id (CLI exit status 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("commonroad", reason="commonroad-io is not installed (pip install "
                                         "'steerguard[commonroad]')")
pytest.importorskip("tomli_w", reason="tomli-w is not installed (pip install "
                                      "'steerguard[commonroad]')")

from commonroad.common.file_reader import CommonRoadFileReader  # noqa: E402
from commonroad.common.file_writer import (  # noqa: E402
    CommonRoadFileWriter,
    OverwriteExistingFile,
)
from commonroad.common.util import FileFormat, Interval  # noqa: E402
from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import (  # noqa: E402
    RectObstacleShape,
)
from commonroad.planning.goal import GoalRegion  # noqa: E402
from commonroad.planning.planning_problem import (  # noqa: E402
    PlanningProblem,
    PlanningProblemSet,
)
from commonroad.prediction.prediction import TrajectoryPrediction  # noqa: E402
from commonroad.scenario.lanelet import Lanelet, LaneletType  # noqa: E402
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType  # noqa: E402
from commonroad.scenario.scenario import Scenario as CRScenario  # noqa: E402
from commonroad.scenario.state import CustomState, InitialState, KSState  # noqa: E402
from commonroad.scenario.trajectory import Trajectory  # noqa: E402

from steerguard import load_scenario, run_scenario  # noqa: E402
from steerguard.adapters.commonroad import (  # noqa: E402
    EV_OBSTACLE_ID,
    CommonRoadError,
    ImportOptions,
    export_run,
    import_commonroad,
    scenario_dict_from_commonroad,
)
from steerguard.analysis.metrics import summarize, write_summary  # noqa: E402
from steerguard.cli import main  # noqa: E402


# ------------------------------------------------------------------ hand-built files
def _lanelet(centre, width, lid, **adj) -> Lanelet:
    centre = np.asarray(centre, dtype=float)
    t = np.gradient(centre, axis=0)
    t /= np.hypot(*t.T)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    w = np.broadcast_to(np.asarray(width, dtype=float), (len(centre),))[:, None]
    return Lanelet(centre + 0.5 * w * n, centre, centre - 0.5 * w * n, lid,
                   lanelet_type={LaneletType.HIGHWAY}, **adj)


def _straight(origin, heading, offset, length=300.0, start=-100.0, n=61):
    """Points of a straight line ``offset`` [m] left of a line through ``origin``."""
    d = np.array([math.cos(heading), math.sin(heading)])
    nrm = np.array([-d[1], d[0]])
    s = np.linspace(start, start + length, n)
    return np.asarray(origin) + s[:, None] * d + offset * nrm


def _car(oid, pos, heading, v, steps=100, dt=0.1, kind=ObstacleType.CAR) -> DynamicObstacle:
    d = np.array([math.cos(heading), math.sin(heading)])
    shape = RectObstacleShape(width=1.8, length=4.5)
    states = [KSState(time_step=k, position=np.asarray(pos) + v * k * dt * d,
                      steering_angle=0.0, velocity=v, orientation=heading)
              for k in range(1, steps + 1)]
    init = InitialState(time_step=0, position=np.asarray(pos, dtype=float),
                        orientation=heading, velocity=v, acceleration=0.0, yaw_rate=0.0,
                        slip_angle=0.0)
    return DynamicObstacle(oid, kind, shape, init,
                           TrajectoryPrediction(Trajectory(1, states), shape))


def _write(path, lanelets, obstacles, ego=None, t_end=100):
    sc = CRScenario(dt=0.1)
    sc.add_objects(lanelets)
    for ob in obstacles:
        sc.add_objects(ob)
    problems = []
    if ego is not None:
        pos, heading, v = ego
        init = InitialState(time_step=0, position=np.asarray(pos, dtype=float),
                            orientation=heading, velocity=v, acceleration=0.0, yaw_rate=0.0,
                            slip_angle=0.0)
        problems = [PlanningProblem(1, init, GoalRegion(
            [CustomState(time_step=Interval(t_end, t_end))]))]
    CommonRoadFileWriter(sc, PlanningProblemSet(problems), author="test", affiliation="test",
                         source="hand-built", tags=set(),
                         file_format=FileFormat.XML).write_to_file(
        str(path), OverwriteExistingFile.ALWAYS)
    return path


HEADING = math.radians(30.0)  # the hand-built road runs at 30 deg, away from the origin
ORIGIN = np.array([50.0, -20.0])


def _two_lanes(width=3.5, left_same=True):
    right = _lanelet(_straight(ORIGIN, HEADING, 0.0), width, 10, adjacent_left=11,
                     adjacent_left_same_direction=left_same)
    centre = _straight(ORIGIN, HEADING, width)
    if not left_same:
        centre = centre[::-1]
    left = _lanelet(centre, width, 11, adjacent_right=10 if left_same else None,
                    adjacent_right_same_direction=True if left_same else None,
                    **({} if left_same else {"adjacent_left": 10,
                                             "adjacent_left_same_direction": False}))
    return [right, left]


def _ego():
    return ORIGIN, HEADING, 10.0


def _behind_left(gap=-30.0, v=15.0, **kw):
    d = np.array([math.cos(HEADING), math.sin(HEADING)])
    pos = ORIGIN + gap * d + 3.5 * np.array([-d[1], d[0]])
    return _car(7, pos, HEADING, v, **kw)


# -------------------------------------------------------------------------- round trip
@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """The paper case assisted, saved as a run folder and exported to CommonRoad."""
    root = tmp_path_factory.mktemp("paper")
    sc = load_scenario("paper")
    log = run_scenario(sc)
    log.save(root / "run")
    summary = write_summary(log, root / "run")
    xml = export_run(root / "run", root / "paper.xml", dt=0.1)
    return sc, log, summary, xml, root


def test_export_writes_lanelets_tvs_and_the_ev(paper_run):
    sc, log, _, xml, _ = paper_run
    cr, pps = CommonRoadFileReader(str(xml)).open()
    assert cr.dt == pytest.approx(0.1)
    lanes = sorted(cr.lanelet_network.lanelets, key=lambda ll: ll.lanelet_id)
    assert len(lanes) == 2 and lanes[0].adj_left == lanes[1].lanelet_id
    assert lanes[0].adj_left_same_direction
    widths = np.hypot(*(lanes[0].left_vertices - lanes[0].right_vertices).T)
    assert widths == pytest.approx(sc.road.lane_width, abs=1e-3)
    obs = {o.obstacle_id: o for o in cr.dynamic_obstacles}
    assert set(obs) == {1000, EV_OBSTACLE_ID}
    ev = obs[EV_OBSTACLE_ID].prediction.trajectory
    # One state every 0.1 s = 10 log steps; positions are the logged (s, e_y) on a straight road.
    k = 35
    st = ev.state_at_time_step(k)
    assert st.position == pytest.approx([log.column("s")[10 * k], log.column("ey")[10 * k]],
                                        abs=1e-3)
    assert ev.final_state.time_step == 120
    tv = obs[1000].prediction.trajectory.state_at_time_step(k)
    assert tv.position[0] == pytest.approx(log.tv_s[10 * k, 0], abs=1e-3)
    assert tv.velocity == pytest.approx(log.tv_v[10 * k, 0], abs=1e-3)
    init = pps.planning_problem_dict[1].initial_state
    assert init.position == pytest.approx([0.0, 0.0], abs=1e-6)
    assert init.velocity == pytest.approx(sc.ego_speed, abs=1e-3)


def _rec(d, i=0):
    return d["replay"]["vehicles"][i]


def test_round_trip_paper_assisted_same_outcome(paper_run):
    sc, log, before, xml, root = paper_run
    sc2 = import_commonroad(xml, root / "paper.toml", ImportOptions(driver=sc.driver))
    assert (sc2.road.lanes_left, sc2.road.lanes_right) == (sc.road.lanes_left,
                                                           sc.road.lanes_right)
    assert sc2.road.lane_width == pytest.approx(sc.road.lane_width, abs=1e-3)
    assert max(map(abs, sc2.road.profile.kappa)) < 1e-6
    assert sc2.ego_speed == pytest.approx(sc.ego_speed, abs=1e-3)
    assert sc2.duration == pytest.approx(sc.duration)
    (v,) = sc2.replay.vehicles  # the TV, replayed as it drove in the run
    assert v.s[0] == pytest.approx(sc.targets[0].gap, abs=1e-3)
    assert v.ey[0] == pytest.approx(sc.targets[0].lane * sc.road.lane_width, abs=1e-3)
    after = summarize(run_scenario(sc2))
    assert after["collision"] == before["collision"] is False
    assert after["lane_change_completed"] == before["lane_change_completed"]
    assert after["max_ey_m"] == pytest.approx(before["max_ey_m"], abs=0.05)
    assert before["intervention_start_s"] is not None
    assert abs(after["intervention_start_s"] - before["intervention_start_s"]) <= 0.2


def test_the_recorded_trajectory_is_the_logged_one(paper_run):
    _, log, _, xml, _ = paper_run
    d = scenario_dict_from_commonroad(xml)
    v = _rec(d)
    assert len(v["t"]) == 121 and v["t"][-1] == pytest.approx(12.0)
    for k in (0, 40, 120):
        assert v["s"][k] == pytest.approx(log.tv_s[10 * k, 0] - log.column("s")[0], abs=2e-3)
        assert v["v"][k] == pytest.approx(log.tv_v[10 * k, 0], abs=1e-3)
    assert d["driver"] == {"maneuver": "lane-change", "behaviour": "compliant",
                           "direction": "left", "start": 2.0, "duration": 5.0}


def test_round_trip_curved_road_geometry(tmp_path):
    sc = load_scenario("curved-road")
    log = run_scenario(sc, "none")
    xml = export_run(log, tmp_path / "curved.xml")
    cr, _ = CommonRoadFileReader(str(xml)).open()
    R = 1.0 / sc.road.curvature
    ev = next(o for o in cr.dynamic_obstacles if o.obstacle_id == EV_OBSTACLE_ID)
    k = 80
    st = ev.prediction.trajectory.state_at_time_step(k)
    # On the arc round (0, R): distance R - e_y from the centre, swept angle s / R.
    dx, dy = st.position - np.array([0.0, R])
    assert math.hypot(dx, dy) == pytest.approx(R - log.column("ey")[10 * k], abs=1e-3)
    assert math.atan2(dx, -dy) == pytest.approx(log.column("s")[10 * k] / R, abs=1e-5)
    d = scenario_dict_from_commonroad(xml)
    prof = d["road"]["profile"]
    inner = [k for s, k in zip(prof["s"], prof["kappa"], strict=True) if -20 < s < 100]
    assert np.allclose(inner, sc.road.curvature, rtol=0.02)
    assert d["road"]["lane_width"] == pytest.approx(sc.road.lane_width, abs=1e-3)
    v = _rec(d)
    assert v["s"][0] == pytest.approx(sc.targets[0].gap, abs=0.02)
    assert v["ey"][0] == pytest.approx(sc.targets[0].lane * sc.road.lane_width, abs=0.02)


# ------------------------------------------------------------------ hand-built scenario
def test_hand_built_two_lanes_one_obstacle_imports_and_runs(tmp_path):
    xml = _write(tmp_path / "two_lanes.xml", _two_lanes(), [_behind_left()], _ego())
    sc = import_commonroad(xml, tmp_path / "two_lanes.toml")
    assert (sc.road.lane_width, sc.road.lanes_left, sc.road.lanes_right) == (3.5, 1, 0)
    b = np.array(sc.road.profile.boundaries)
    assert np.allclose(b, np.array([[-1.75], [1.75], [5.25]]), atol=1e-3)
    assert max(map(abs, sc.road.profile.kappa)) < 1e-6
    assert sc.ego_speed == 10.0 and sc.duration == pytest.approx(10.0)
    (v,) = sc.replay.vehicles
    assert (v.id, v.length, v.width, v.static) == (7, 4.5, 1.8, False)
    assert v.s[0] == pytest.approx(-30.0, abs=1e-3) and v.ey[0] == pytest.approx(3.5, abs=1e-3)
    assert v.v[0] == pytest.approx(15.0) and v.heading[0] == pytest.approx(0.0, abs=1e-4)
    assert sc.driver.maneuver == "lane-change" and sc.driver.direction == "left"
    log = run_scenario(sc)
    s = summarize(log)
    assert s["n_targets"] == 1 and s["duration_s"] == pytest.approx(10.0)
    assert not s["collision"]
    assert s["intervention_start_s"] is not None  # the car closing in the target lane


def test_right_bend_has_negative_curvature(tmp_path):
    R, w = 400.0, 3.5
    phi = np.linspace(-0.3, 0.5, 81)
    # Clockwise round (0, -R): a right-hand bend through the origin heading +x.
    arc = lambda r: np.column_stack([r * np.sin(phi), -R + r * np.cos(phi)])  # noqa: E731
    lanes = [_lanelet(arc(R), w, 1, adjacent_right=2, adjacent_right_same_direction=True),
             _lanelet(arc(R - w), w, 2, adjacent_left=1, adjacent_left_same_direction=True)]
    # A car in the right (inner) lane 20 m (along the ego lane) ahead.
    th = 20.0 / R
    pos = np.array([(R - w) * math.sin(th), -R + (R - w) * math.cos(th)])
    xml = _write(tmp_path / "bend.xml", lanes, [_car(5, pos, -th, 12.0, steps=20)],
                 ((0.0, 0.0), 0.0, 10.0))
    d = scenario_dict_from_commonroad(xml)
    prof = d["road"]["profile"]
    inner = [k for s, k in zip(prof["s"], prof["kappa"], strict=True) if -50 < s < 100]
    assert np.allclose(inner, -1.0 / R, rtol=0.02)
    assert (d["road"]["lanes_left"], d["road"]["lanes_right"]) == (0, 1)
    assert d["driver"]["direction"] == "right"  # no lane on the left: the default goes right
    v = _rec(d)
    # The smoothing spline may leave the lane centre by its RMS allowance (0.05 m).
    assert v["ey"][0] == pytest.approx(-w, abs=0.06)
    assert v["s"][0] == pytest.approx(20.0, abs=0.06)


def test_varying_curvature_and_width_map_along_s(tmp_path):
    # An S-curve with a lane that widens from 3.0 to 4.0 m: the road is a function of s.
    s = np.linspace(-100, 200, 121)
    centre = np.column_stack([s, 10.0 * np.sin(s / 40.0)])
    width = np.linspace(3.0, 4.0, len(s))
    t = np.gradient(centre, axis=0)
    t /= np.hypot(*t.T)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    left_c = centre + 0.5 * (width + 3.5)[:, None] * n
    lanes = [_lanelet(centre, width, 10, adjacent_left=11, adjacent_left_same_direction=True),
             _lanelet(left_c, 3.5, 11, adjacent_right=10, adjacent_right_same_direction=True)]
    heading = math.atan2(10.0 / 40.0, 1.0)  # the curve's slope at s = 0
    xml = _write(tmp_path / "s.xml", lanes, [], ((0.0, 0.0), heading, 10.0))
    d = scenario_dict_from_commonroad(xml)
    prof = d["road"]["profile"]
    k = np.array(prof["kappa"])
    assert k.max() > 0.004 and k.min() < -0.004  # both ways round
    b = np.array(prof["boundaries"])
    w_ego = b[1] - b[0]
    assert w_ego.min() < 3.3 and w_ego.max() > 3.7  # the ego's lane widens along s
    inner = (np.array(prof["s"]) > -80) & (np.array(prof["s"]) < 150)
    assert np.all(np.abs(b[2] - b[1] - 3.5)[inner] < 0.1)


# ------------------------------------------------------------------------------ errors
ERRORS = {
    "opposite": (lambda: (_two_lanes(left_same=False), [], _ego()),
                 "lanelet 10 has no same-direction lane beside it \\(lanelet 11 on its left "
                 "runs the other way\\)"),
    "one-lane": (lambda: ([_lanelet(_straight(ORIGIN, HEADING, 0.0), 3.5, 10)], [], _ego()),
                 "lanelet 10 has no same-direction lane beside it: steerguard's lane change"),
    "no-ego": (lambda: (_two_lanes(), [_behind_left()], None),
               "no planning problem, so no ego.*--ego-obstacle"),
}


@pytest.mark.parametrize("case", sorted(ERRORS))
def test_unmappable_is_a_clear_error(case, tmp_path, capsys):
    build, pattern = ERRORS[case]
    xml = _write(tmp_path / f"{case}.xml", *build())
    with pytest.raises(CommonRoadError, match=f"^{xml}: .*{pattern}"):
        scenario_dict_from_commonroad(xml)
    assert main(["commonroad", "import", str(xml), "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"steerguard: error: {xml}: ") and "\n" not in err
    assert not (tmp_path / "x.toml").exists()


def test_off_road_and_oncoming_obstacles_are_dropped_and_named(tmp_path):
    d = np.array([math.cos(HEADING), math.sin(HEADING)])
    far = _car(8, ORIGIN + [-20.0, 40.0], HEADING, 10.0)  # 40 m off the road
    oncoming = _car(9, ORIGIN + 30.0 * d + 3.5 * np.array([-d[1], d[0]]), HEADING + math.pi,
                    10.0)
    xml = _write(tmp_path / "drop.xml", _two_lanes(), [_behind_left(), far, oncoming],
                 _ego())
    out = scenario_dict_from_commonroad(xml)
    assert [v["id"] for v in out["replay"]["vehicles"]] == [7]
    assert "8 (off the mapped road)" in out["description"]
    assert "9 (drives against the road)" in out["description"]


def test_ego_obstacle_option_stands_in_for_a_missing_planning_problem(tmp_path):
    ego = _car(3, ORIGIN, HEADING, 9.0)
    xml = _write(tmp_path / "noego.xml", _two_lanes(), [ego, _behind_left()])
    d = scenario_dict_from_commonroad(xml, ImportOptions(ego_obstacle=3))
    assert d["ego"]["speed"] == 9.0
    assert [v["s"][0] for v in d["replay"]["vehicles"]] == [pytest.approx(-30.0, abs=1e-3)]
    with pytest.raises(CommonRoadError, match="ego_obstacle = 8: no dynamic obstacle"):
        scenario_dict_from_commonroad(xml, ImportOptions(ego_obstacle=8))


def test_an_ego_outside_the_speed_range_is_refused(tmp_path, capsys):
    xml = _write(tmp_path / "slow.xml", _two_lanes(), [_behind_left()], (ORIGIN, HEADING, 3.0))
    assert main(["commonroad", "import", str(xml), "--out", str(tmp_path / "o.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ego.speed = 3.0: expected 5 to 60 m/s" in err[0]
    assert not (tmp_path / "o.toml").exists()


def test_cli_round_trip_and_export_errors(paper_run, tmp_path, capsys):
    _, _, _, _, root = paper_run
    out = tmp_path / "cli.xml"
    assert main(["commonroad", "export", str(root / "run"), "--out", str(out)]) == 0
    assert main(["commonroad", "import", str(out), "--out", str(tmp_path / "cli.toml"),
                 "--maneuver", "keep-lane", "--duration", "3"]) == 0
    sc = load_scenario(str(tmp_path / "cli.toml"))
    assert sc.driver.maneuver == "keep-lane" and sc.duration == 3.0
    capsys.readouterr()
    assert main(["commonroad", "export", str(root / "run"), "--out", str(out),
                 "--dt", "0.015"]) == 2
    assert "expected a whole multiple of the log's step" in capsys.readouterr().err
    assert main(["commonroad", "export", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert main(["commonroad", "import", str(tmp_path / "missing.xml"), "--out",
                 str(tmp_path / "m.toml")]) == 2
    assert "missing.xml: no such file" in capsys.readouterr().err


# ---------------------------------------------------- defects found with real scenes
def test_straight_road_keeps_its_centre_line_an_ego_off_it_is_refused(tmp_path):
    # The reference line stays the lane's centre line (it was moved onto the ego), so an
    # ego 1.5 m off it is refused as on a curve, and targets are measured from the centre.
    d = np.array([math.cos(HEADING), math.sin(HEADING)])
    n = np.array([-d[1], d[0]])
    off = (ORIGIN + 1.5 * n, HEADING, 10.0)
    xml = _write(tmp_path / "off.xml", _two_lanes(), [_behind_left()], off)
    with pytest.raises(CommonRoadError, match="1.50 m off the centre line of lanelet 10"):
        scenario_dict_from_commonroad(xml)
    near = (ORIGIN + 0.3 * n, HEADING, 10.0)  # within the 0.5 m allowed: accepted
    xml = _write(tmp_path / "near.xml", _two_lanes(), [_behind_left()], near)
    v = _rec(scenario_dict_from_commonroad(xml))
    assert v["ey"][0] == pytest.approx(3.5, abs=1e-3) and v["s"][0] == pytest.approx(
        -30.0, abs=1e-3)


def test_an_uncertain_ego_obstacle_is_a_one_line_refusal(tmp_path, capsys):
    # A recorded obstacle whose initial position is a region (uncertain), as in real scenes:
    # named as the ego, it is refused in one line (it was a TypeError traceback).
    import re

    xml = _write(tmp_path / "region.xml", _two_lanes(), [_car(3, ORIGIN, HEADING, 9.0),
                                                         _behind_left()])
    text = xml.read_text()
    i = text.index('<dynamicObstacle id="3">') if '<dynamicObstacle id="3">' in text else \
        text.index('id="3"')
    j = text.index("<initialState>", i)
    region = ("<position><rectangle><length>4.0</length><width>2.0</width><center><x>"
              f"{ORIGIN[0]}</x><y>{ORIGIN[1]}</y></center></rectangle></position>")
    head, tail = text[:j], text[j:]
    tail = re.sub(r"<position>\s*<point>.*?</point>\s*</position>", region, tail, count=1,
                  flags=re.S)
    xml.write_text(head + tail)
    with pytest.raises(CommonRoadError, match="dynamic obstacle 3 .*no exact position"):
        scenario_dict_from_commonroad(xml, ImportOptions(ego_obstacle=3))
    assert main(["commonroad", "import", str(xml), "--out", str(tmp_path / "r.toml"),
                 "--ego-obstacle", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no exact position" in err[0]  # commonroad-io's logging kept off
    assert not (tmp_path / "r.toml").exists()


def test_a_refused_import_leaves_no_file(tmp_path):
    xml = _write(tmp_path / "slow.xml", _two_lanes(), [_behind_left()], (ORIGIN, HEADING, 3.0))
    out = tmp_path / "sub" / "o.toml"
    from steerguard.scenario import ScenarioError

    with pytest.raises(ScenarioError):
        import_commonroad(xml, out)
    assert not out.exists() and not out.parent.exists()
