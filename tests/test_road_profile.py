"""The road as a function of arc length (a [road.profile]): the lookups, the bounds (10)
with the safety box (9) for a TV at any lateral position, closed loops on a road whose
curvature and lane widths vary, and bad [road.profile] input."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from steerguard.analysis.metrics import summarize
from steerguard.cli import main
from steerguard.control.constraints import lateral_bounds, predict_targets
from steerguard.experiment.run import run_scenario
from steerguard.params import (
    IDMParams,
    RoadParams,
    RoadProfile,
    SafetyParams,
    VehicleParams,
)
from steerguard.registry import RECOMMENDED
from steerguard.road import (
    body_lanes,
    body_span,
    curvature_at,
    lane_centre,
    lane_of,
    lane_span,
)
from steerguard.scenario.library import library_path
from steerguard.scenario.schema import read_scenario, scenario_from_dict, scenario_to_dict
from steerguard.state import TargetObservation

N, TS = 10, 0.1
VP, SP = VehicleParams(), SafetyParams()
WIDE, NARROW = 4.07, 0.67  # (10) with the paper's widths and the 0.1 m margin


def constant_profile(road: RoadParams, s=(-200.0, 2000.0)) -> RoadParams:
    """The same road as ``road`` (constant), written as a profile."""
    w = road.lane_width
    edges = (np.arange(-road.lanes_right, road.lanes_left + 2) - 0.5) * w
    return replace(road, curvature=0.0, profile=RoadProfile(
        s=tuple(s), kappa=(road.curvature,) * len(s),
        boundaries=tuple((float(e),) * len(s) for e in edges)))


def curvy_profile() -> RoadProfile:
    """Straight -> a left curve of 250 m radius -> straight; three lanes; the starting lane
    narrows from 3.5 to 3.1 m and the left lane from 3.5 to 3.3 m between s = 60 and
    100 m."""
    s = np.arange(-100.0, 405.0, 5.0)
    k = np.interp(s, [0, 30, 50, 90, 110, 400], [0, 0, 0.004, 0.004, 0, 0])
    w0 = np.interp(s, [0, 60, 100, 400], [3.5, 3.5, 3.1, 3.1])
    w1 = np.interp(s, [0, 60, 100, 400], [3.5, 3.5, 3.3, 3.3])
    rows = [-0.5 * w0 - 3.5, -0.5 * w0, 0.5 * w0, 0.5 * w0 + w1]
    return RoadProfile(s=tuple(s), kappa=tuple(k), boundaries=tuple(tuple(r) for r in rows))


CURVY = RoadParams(lane_width=3.5, lanes_left=1, lanes_right=1, profile=curvy_profile())


def _bounds(targets=(), road=RoadParams(), s0=0.0, vx0=10.0, ey0=0.0, safety=SP):
    return lateral_bounds(ey0, s0, vx0, tuple(targets), N, TS, road, VP, safety, IDMParams())


# ----------------------------------------------------------------------------- lookups

def test_a_constant_profile_looks_up_as_the_constant_road():
    road = RoadParams(lane_width=3.4, lanes_left=2, lanes_right=1, curvature=0.004)
    prof = constant_profile(road)
    for s in (-500.0, 0.0, 37.3, 5000.0):  # clamped beyond the ends
        assert curvature_at(prof, s) == pytest.approx(0.004, abs=1e-15)
        for lane in range(-3, 5):  # virtual lanes beyond the edges too
            np.testing.assert_allclose(lane_span(prof, lane, s), lane_span(road, lane),
                                       atol=1e-12)
            assert lane_centre(prof, lane, s) == pytest.approx(lane * 3.4, abs=1e-12)
        for ey in np.linspace(-9.0, 12.0, 43):
            assert lane_of(prof, ey, s) == lane_of(road, ey)
            assert body_lanes(prof, VP, ey, s) == body_lanes(road, VP, ey)


def test_profile_interpolates_in_s_and_skips_a_lane_of_width_zero():
    # Lane 1 ends: 3 m wide at s = 0, width 0 from s = 100 m on.
    prof = RoadProfile(s=(0.0, 100.0, 200.0), kappa=(0.0, 0.002, 0.0),
                       boundaries=((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5), (4.5, 1.5, 1.5)))
    road = RoadParams(lane_width=3.0, lanes_left=1, profile=prof)
    assert curvature_at(road, 50.0) == pytest.approx(0.001)
    np.testing.assert_allclose(curvature_at(road, np.array([-10.0, 150.0, 300.0])),
                               [0.0, 0.001, 0.0])
    assert lane_span(road, 1, 50.0) == pytest.approx((1.5, 3.0))
    assert lane_centre(road, 1, 50.0) == pytest.approx(2.25)
    assert lane_of(road, 2.0, 50.0) == 1
    # Where lane 1 has ended, a body just left of the edge is beyond the road, never in it.
    assert lane_of(road, 1.6, 150.0) == 2
    assert body_lanes(road, VP, 1.0, 150.0) == {0, 2}
    lo, hi = body_span(road, VP.width, [0.0, 3.0], [0.0, 0.0])
    np.testing.assert_allclose(lo, [-1.5, 1.5])
    np.testing.assert_allclose(hi, [1.5, 4.5])


@pytest.mark.parametrize("kw, word", [
    (dict(s=(0.0, 0.0)), "strictly increasing"),
    (dict(s=(1.0, 2.0)), "first sample <= 0"),
    (dict(kappa=(0.0,)), "one curvature per sample"),
    (dict(boundaries=((-1.7, -1.7), (1.7, -2.0))), "ordered right to left"),
    (dict(boundaries=((-1.7, -1.7), (1.7, 1.7, 1.7))), "len(s) = 2"),
    (dict(kappa=(0.0, float("nan"))), "finite"),
])
def test_bad_profiles_are_refused_naming_the_field(kw, word):
    base = dict(s=(0.0, 10.0), kappa=(0.0, 0.0), boundaries=((-1.7, -1.7), (1.7, 1.7)))
    with pytest.raises(ValueError, match="RoadProfile") as e:
        RoadProfile(**{**base, **kw})
    assert word in str(e.value)


def test_road_refuses_a_profile_of_the_wrong_shape_or_too_curved():
    prof = RoadProfile(s=(0.0, 10.0), kappa=(0.0, 0.0), boundaries=((-1.7, -1.7), (1.7, 1.7)))
    with pytest.raises(ValueError, match="3 boundary rows"):
        RoadParams(lanes_left=1, profile=prof)
    with pytest.raises(ValueError, match="curvature"):
        RoadParams(lanes_left=0, curvature=0.01, profile=prof)
    with pytest.raises(ValueError, match=r"RoadProfile.kappa.*\(1f\)"):
        replace(prof, kappa=(0.0, 0.4))


# ------------------------------------------------------------------ bounds (9), (10)

def test_bounds_on_a_constant_profile_equal_the_constant_road():
    road = RoadParams(lanes_left=1, lanes_right=1)
    tv = [TargetObservation(1, s=-20.5, v=20.0, lane=1),
          TargetObservation(2, s=5.0, v=8.0, lane=-1)]
    a, b = _bounds(tv, road), _bounds(tv, constant_profile(road))
    np.testing.assert_allclose(b.ey_max, a.ey_max, atol=1e-12)
    np.testing.assert_allclose(b.ey_min, a.ey_min, atol=1e-12)
    np.testing.assert_allclose(b.kappa, 0.0)


def test_tv_between_two_lanes_closes_both():
    road = RoadParams(lanes_left=2, lanes_right=1)
    # Its CoG on the line between lanes 0 and 1, beside the EV: the left lane is closed.
    b = _bounds([TargetObservation(1, s=0.0, v=10.0, lane=1, ey=1.7)], road)
    np.testing.assert_allclose(b.ey_max, NARROW, atol=1e-12)
    np.testing.assert_allclose(b.ey_min, -WIDE, atol=1e-12)
    # Between lanes 1 and 2: lane 1 is closed for an EV in lane 0 ...
    b = _bounds([TargetObservation(1, s=0.0, v=10.0, lane=2, ey=5.1)], road)
    np.testing.assert_allclose(b.ey_max, NARROW, atol=1e-12)
    # ... and for an EV in lane 1 both of its neighbours on that side are unaffected below.
    b = _bounds([TargetObservation(1, s=0.0, v=10.0, lane=2, ey=5.1)], road, ey0=3.4)
    np.testing.assert_allclose(b.ey_max, 3.4 + NARROW, atol=1e-12)
    np.testing.assert_allclose(b.ey_min, 3.4 - WIDE, atol=1e-12)
    # Its own width: a 2.6 m wide truck centred 1 m inside lane 2 reaches into lane 1.
    truck = TargetObservation(1, s=0.0, v=10.0, lane=2, ey=5.1 + 1.0, width=2.6)
    np.testing.assert_allclose(_bounds([truck], road).ey_max, NARROW, atol=1e-12)
    car = replace(truck, width=None)  # a car there (1.86 m) stays in lane 2
    np.testing.assert_allclose(_bounds([car], road).ey_max, WIDE, atol=1e-12)


def test_tv_changing_lanes_closes_the_lane_once_its_body_enters():
    road = RoadParams(lanes_left=2)
    half = 0.5 * VP.width
    for ey in np.linspace(6.8, 3.4, 35):  # from lane 2's centre to lane 1's
        tv = TargetObservation(1, s=0.0, v=10.0, lane=lane_of(road, ey), ey=float(ey))
        b = _bounds([tv], road)
        inside = ey - half < 5.1  # its body has crossed into lane 1
        np.testing.assert_allclose(b.ey_max, NARROW if inside else WIDE, atol=1e-12)


def test_static_obstacle_stays_and_its_box_tightens_the_steps_it_covers():
    # A stopped box 30 m ahead in lane 1, the EV at 10 m/s: the box's rear extent is
    # d0 + t_gap * 10 = 6 + 10 m, so s_e = i m enters it from step 14 m ... beyond N;
    # at 25 m ahead: 9 m -> step 9 on.
    obs = TargetObservation(1, s=25.0, v=0.0, lane=1, length=4.8, width=1.9)
    s, v = predict_targets((obs,), N, 1.0, IDMParams(), VP.length)
    np.testing.assert_allclose(s, 25.0)
    np.testing.assert_allclose(v, 0.0)
    b = lateral_bounds(0.0, 0.0, 1.0, (obs,), N, 1.0, RoadParams(), VP, SP, IDMParams())
    d_rear = SP.d0 + SP.t_gap * 1.0 + 0.5 * (4.8 - VP.length)
    first = int(np.ceil(25.0 - d_rear))
    np.testing.assert_allclose(b.ey_max[:first], WIDE, atol=1e-12)
    np.testing.assert_allclose(b.ey_max[first:], NARROW, atol=1e-12)


def test_a_long_tv_has_a_longer_box():
    # A 14.6 m truck's box reaches (14.6 - 4.8) / 2 = 4.9 m further each way than a car's.
    car = TargetObservation(1, s=-20.5, v=20.0, lane=1)
    truck = replace(car, length=14.6)
    b_car, b_truck = _bounds([car]), _bounds([truck])
    first_car = int(np.argmax(b_car.ey_max < 1.0))
    first_truck = int(np.argmax(b_truck.ey_max < 1.0))
    assert first_car == 5 and first_truck == 0  # 4.9 m = about five steps of 1 m sooner


def test_bounds_follow_the_lane_edges_and_a_lane_that_ends():
    # Lane 0 3.4 m wide; lane 1 narrows from 3.4 m to 0 between s = 0 and 10 m.
    prof = RoadProfile(s=(-10.0, 0.0, 10.0, 100.0), kappa=(0.0, 0.0, 0.003, 0.003),
                       boundaries=((-1.7,) * 4, (1.7,) * 4, (5.1, 5.1, 1.7, 1.7)))
    road = RoadParams(lanes_left=1, profile=prof)
    b = _bounds(road=road, vx0=10.0)  # s_e = i m
    ll = 5.1 - 0.34 * np.arange(N + 1)  # lane 1's left edge at s_e
    fits = ll - 1.7 >= VP.width + 2 * SP.margin
    want = np.where(fits, ll, 1.7) - 0.5 * VP.width - SP.margin
    np.testing.assert_allclose(b.ey_max, want, atol=1e-12)
    np.testing.assert_allclose(b.ey_min, -NARROW, atol=1e-12)
    np.testing.assert_allclose(b.kappa, 0.0003 * np.arange(N + 1), atol=1e-15)
    assert not fits[-1] and fits[0]


# ------------------------------------------------------------------ closed loops

def _same_log(a, b, tol=1e-9):
    np.testing.assert_allclose(b.x, a.x, atol=tol, rtol=0)
    np.testing.assert_allclose(b.tau_c, a.tau_c, atol=tol, rtol=0)
    np.testing.assert_allclose(b.tv_s, a.tv_s, atol=tol, rtol=0)
    np.testing.assert_allclose(b.tv_ey, a.tv_ey, atol=tol, rtol=0)


@pytest.mark.parametrize("curvature, kind", [(0.0, "rti"), (0.004, RECOMMENDED)])
def test_a_profile_equal_to_the_constant_road_gives_the_same_log(curvature, kind):
    sc = read_scenario(library_path("paper"))
    sc = replace(sc, road=replace(sc.road, curvature=curvature))
    prof = replace(sc, road=constant_profile(sc.road))
    a, b = run_scenario(sc, kind), run_scenario(prof, kind)
    assert np.max(np.abs(a.tau_c)) > 0.5  # the assistance acted
    _same_log(a, b)
    ra, rb = summarize(a), summarize(b)
    for k in ("collision", "final_lane", "box_intrusion_s", "lane_change_completed"):
        assert ra[k] == rb[k], k


def _curvy(maneuver="lane-change"):
    sc = read_scenario(library_path("paper"))
    drv = replace(sc.driver, maneuver=maneuver)
    return replace(sc, road=CURVY, driver=drv, duration=14.0)


def _edges_kept(log, road):
    """Whether the EV's body stayed between the road's outer edges."""
    s, ey = log.column("s"), log.column("ey")
    lo, _ = lane_span(road, -road.lanes_right, s)
    _, hi = lane_span(road, road.lanes_left, s)
    half = 0.5 * VP.width
    return bool(np.all(ey - half > lo) and np.all(ey + half < hi))


def test_unassisted_driver_keeps_his_lane_on_the_curvy_narrowing_road():
    sc = replace(_curvy("keep-lane"), targets=())
    log = run_scenario(sc, "none")
    s, ey = log.column("s"), log.column("ey")
    assert s[-1] > 140.0  # through the curve and the narrowing
    off = ey - lane_centre(CURVY, 0, s)
    assert np.max(np.abs(off)) < 0.1
    assert summarize(log)["final_lane"] == 0 and _edges_kept(log, CURVY)


def test_unassisted_driver_changes_lanes_on_the_curvy_narrowing_road():
    sc = replace(_curvy(), targets=())
    log = run_scenario(sc, "none")
    r = summarize(log)
    s, ey = log.column("s"), log.column("ey")
    assert r["final_lane"] == 1 and r["lane_change_completed"]
    assert abs(ey[-1] - lane_centre(CURVY, 1, s[-1])) < 0.1
    assert _edges_kept(log, CURVY)


def test_assisted_paper_like_case_on_the_curvy_road_avoids_the_tv():
    sc = _curvy()
    none, ours = run_scenario(sc, "none"), run_scenario(sc, RECOMMENDED)
    r0, r = summarize(none), summarize(ours)
    assert r0["box_entry"] and r0["final_lane"] == 1  # unassisted: into the TV's box
    assert not r["collision"] and not r["box_entry"] and r["box_intrusion_s"] == 0.0
    assert r["limit_violations"] == 0 and r["final_lane"] == 0
    assert r["max_abs_torque_nm"] > 1.0 and _edges_kept(ours, CURVY)
    # The TV is at its lane's centre along the road (it narrows), recorded per step.
    s_tv = ours.tv_s[:, 0]
    np.testing.assert_allclose(ours.tv_ey[:, 0], lane_centre(CURVY, 1, s_tv), atol=1e-9)
    assert np.ptp(ours.tv_ey[:, 0]) > 0.1


# ------------------------------------------------------------------ the TOML schema

PROFILE_TOML = """
[road]
lane_width = 3.4
lanes_left = 1
[road.profile]
s = {s}
kappa = {kappa}
boundaries = {b}
"""


def _toml(tmp_path: Path, s="[-10.0, 0.0, 100.0]", kappa="[0.0, 0.0, 0.01]",
          b="[[-1.7, -1.7, -1.7], [1.7, 1.7, 1.7], [5.1, 5.1, 4.0]]") -> Path:
    text = Path(__file__).with_name("data").joinpath("paper_template.toml").read_text()
    text = text.format(duration=12.0, speed=10.6, drv=5.0, gap=-48.2)
    p = tmp_path / "prof.toml"
    p.write_text(text + PROFILE_TOML.format(s=s, kappa=kappa, b=b))
    return p


def test_profile_reads_and_round_trips(tmp_path):
    sc = read_scenario(_toml(tmp_path))
    assert sc.road.profile.kappa == (0.0, 0.0, 0.01)
    back = scenario_from_dict(scenario_to_dict(sc), "x")
    assert back.road == sc.road


@pytest.mark.parametrize("kw, words", [
    (dict(s="[-10.0, 0.0, -1.0]"), ("road.profile.s", "strictly increasing")),
    (dict(s="[5.0, 6.0, 100.0]"), ("road.profile.s", "<= 0")),
    (dict(kappa="[0.0, 0.0]"), ("road.profile.kappa", "one curvature per sample")),
    (dict(kappa="[0.0, 0.0, 0.3]"), ("road.profile", "(1f)")),
    (dict(b="[[-1.7, -1.7, -1.7], [1.7, 1.7, 1.7]]"), ("road.profile", "3 boundary rows")),
    (dict(b="[[-1.7, -1.7, -1.7], [1.7, 1.7, 1.7], [5.1, 1.0, 4.0]]"),
     ("road.profile.boundaries", "right to left")),
    (dict(b="[[-1.7, -1.7, -1.7], [1.7, 1.7, 1.7], [5.1, 5.1]]"),
     ("road.profile.boundaries", "len(s) = 3")),
    (dict(b='[[-1.7, -1.7, -1.7], [1.7, 1.7, 1.7], [5.1, 5.1, "a"]]'),
     ("road.profile.boundaries", "numbers")),
    (dict(b="[[-0.5, -0.5, -0.5], [1.7, 1.7, 1.7], [5.1, 5.1, 5.1]]"),
     ("road.profile.boundaries", "starting lane")),
    (dict(s='"far"'), ("road.profile.s", "array of numbers")),
])
def test_bad_profile_input_is_one_line_and_exit_2(tmp_path, capsys, kw, words):
    p = _toml(tmp_path, **kw)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert "prof.toml" in lines[0] and "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not (tmp_path / "out").exists()


def test_profile_table_must_have_its_keys(tmp_path, capsys):
    p = _toml(tmp_path)
    p.write_text(p.read_text().replace("kappa = [0.0, 0.0, 0.01]\n", "kapa = [0.0]\n"))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "road.profile" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("speed", [0.6, 3.0, 61.0])
def test_ego_speed_range_still_holds_on_a_profile(tmp_path, capsys, speed):
    p = _toml(tmp_path)
    p.write_text(p.read_text().replace("speed = 10.6", f"speed = {speed}", 1))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "ego.speed" in err and "5 to 60 m/s" in err and len(err.splitlines()) == 1


# ------------------------------------------ a TV's position and size reach the controller

def test_validator_keeps_a_tvs_position_and_size_and_drops_bad_ones():
    from steerguard.control.validation import MeasurementValidator
    from steerguard.state import NX, Observation, X

    x = np.zeros(NX)
    x[X.VX] = 10.6
    good = TargetObservation(1, 20.0, 12.0, 1, ey=2.9, length=14.6, width=2.5)
    res = MeasurementValidator().check(Observation(0.0, x, targets=(good,)))
    assert res.obs.targets == (good,)
    for bad in (replace(good, ey=float("nan")), replace(good, width=0.0),
                replace(good, length=-1.0)):
        res = MeasurementValidator().check(Observation(0.0, x, targets=(bad,)))
        assert res.obs.targets == () and res.diagnostics[0].action == "ignore-tv"


class _Beside:
    """One TV driving beside the EV at its speed, at a fixed lateral offset, of its own
    width (the traffic interface the World takes)."""

    n = 1

    def __init__(self, ey: float, width: float, road: RoadParams) -> None:
        self.ey, self.width = np.array([ey]), np.array([width])
        self.length = np.array([VP.length])
        self.lane = np.array([lane_of(road, ey)])
        self.reset()

    def reset(self) -> None:
        self.s, self.v = np.array([2.0]), np.array([10.6])

    def step(self, dt, ev_s, ev_ey, ev_v) -> None:
        self.s = self.s + dt * self.v


@pytest.mark.parametrize("width, closed", [(VP.width, False), (4.0, True)])
def test_a_tvs_own_width_reaches_the_bounds_in_closed_loop(width, closed):
    from steerguard.experiment.run import build_controller
    from steerguard.sim.loop import simulate

    sc = read_scenario(library_path("paper"))
    road = replace(sc.road, lanes_left=2)
    sc = replace(sc, road=road, targets=(), duration=1.0,
                 driver=replace(sc.driver, maneuver="keep-lane"))
    # In lane 2's centre: a car stays in lane 2, a 4 m wide load reaches into lane 1.
    log = simulate(sc, build_controller(sc, "rti"), traffic=lambda s, s0: _Beside(6.8, width,
                                                                                 road))
    want = NARROW if closed else WIDE
    np.testing.assert_allclose(log.plan_ey_max[:, 1:], want, atol=1e-9)
    assert log.record.tv_width == (() if not closed else (4.0,))
