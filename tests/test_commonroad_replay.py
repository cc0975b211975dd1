"""Recorded traffic ([replay], sim.replay.ReplayTraffic): the schema's one-line errors, the
replay between and beyond the samples, static boxes, and the opt-in reactive mode (replay
until the EV's body enters a vehicle's lane ahead of it, then the IDM)."""

from __future__ import annotations

import pytest

from steerguard import run_scenario
from steerguard.analysis.metrics import summarize
from steerguard.cli import main
from steerguard.params import IDMParams, RecordedVehicle, ReplayParams, RoadParams, VehicleParams
from steerguard.scenario import ScenarioError
from steerguard.scenario.schema import scenario_from_dict, scenario_to_dict
from steerguard.sim.replay import ReplayTraffic

T = [0.0, 1.0, 2.0, 3.0]


def _vehicle(**kw):
    d = {"id": 31, "length": 4.8, "width": 1.9, "t": T, "s": [-30.0, -10.0, 10.0, 30.0],
         "ey": [3.4, 3.4, 3.4, 3.4], "v": [20.0, 20.0, 20.0, 20.0]}
    d.update(kw)
    return d


def _scenario(vehicles, reactive=False, **kw):
    d = {"name": "rec", "duration": 8.0, "ego": {"speed": 10.6},
         "road": {"lane_width": 3.4, "lanes_left": 1, "lanes_right": 0},
         "driver": {"maneuver": "lane-change", "direction": "left", "start": 2.0,
                    "duration": 5.0, "behaviour": "compliant"},
         "replay": {"reactive": reactive, "vehicles": vehicles}}
    d.update(kw)
    return d


def test_replay_table_round_trips():
    sc = scenario_from_dict(_scenario([_vehicle(heading=[0.0] * 4)]))
    (v,) = sc.replay.vehicles
    assert v.id == 31 and v.s == (-30.0, -10.0, 10.0, 30.0) and v.heading == (0.0,) * 4
    again = scenario_from_dict(scenario_to_dict(sc))
    assert again.replay == sc.replay


@pytest.mark.parametrize("change, message", [
    ({"t": [0.0, 2.0, 1.0, 3.0]}, "replay.vehicles.0: RecordedVehicle 31: t: expected "
                                  "strictly increasing times"),
    ({"s": [0.0, 1.0]}, "replay.vehicles.0: RecordedVehicle 31: s: 2 samples, expected 4"),
    ({"length": 0.1}, "length = 0.1: expected 0.5 to 30 m"),
    ({"v": [20.0, -1.0, 20.0, 20.0]}, "v: expected speeds from 0 to 70 m/s"),
    ({"ey": "left"}, "replay.vehicles.0.ey: expected an array of numbers"),
    ({"colour": "red"}, "replay.vehicles.0.colour: unknown key"),
    ({"static": True}, "a static obstacle has exactly one"),
])
def test_bad_recorded_vehicle_is_one_clear_line(change, message):
    with pytest.raises(ScenarioError, match="^<dict>: ") as e:
        scenario_from_dict(_scenario([_vehicle(**change)]))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_recorded_vehicles_and_idm_targets_do_not_mix(tmp_path, capsys):
    d = _scenario([_vehicle()], targets=[{"lane": 1, "gap": -40.0, "speed": 20.0}])
    with pytest.raises(ScenarioError, match="replay.vehicles: with \\[\\[targets\\]\\]"):
        scenario_from_dict(d)
    import tomli_w

    p = tmp_path / "both.toml"
    p.write_text(tomli_w.dumps(d))
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not both" in err[0]


def _traffic(vehicles, reactive=False):
    rp = ReplayParams(vehicles=tuple(vehicles), reactive=reactive)
    return ReplayTraffic(rp, RoadParams(lane_width=3.4, lanes_left=1), VehicleParams(),
                         IDMParams())


def _rv(**kw):
    d = _vehicle(**kw)
    return RecordedVehicle(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def test_between_and_beyond_the_samples():
    tr = _traffic([_rv(s=[-30.0, -10.0, 12.0, 30.0], v=[20.0, 20.0, 22.0, 18.0]),
                   _rv(id=5, static=True, t=[0.0], s=[40.0], ey=[0.2], v=[0.0])])
    assert tr.s.tolist() == [-30.0, 40.0] and tr.lane.tolist() == [1, 0]
    for _ in range(150):  # 1.5 s
        tr.step(0.01, 0.0, 0.0, 10.0)
    assert tr.s[0] == pytest.approx(1.0) and tr.v[0] == pytest.approx(21.0)  # halfway
    assert tr.s[1] == 40.0 and tr.v[1] == 0.0  # a static box stands
    for _ in range(250):  # to 4.0 s: one second past the last sample, at its last speed
        tr.step(0.01, 0.0, 0.0, 10.0)
    assert tr.s[0] == pytest.approx(30.0 + 18.0) and tr.v[0] == pytest.approx(18.0)
    assert (tr.length.tolist(), tr.width.tolist()) == ([4.8, 4.8], [1.9, 1.9])
    tr.reset()
    assert tr.s.tolist() == [-30.0, 40.0]


def test_reactive_vehicle_brakes_for_the_ev_once_its_body_enters_the_lane():
    # A car 12 m behind, closing at 20 m/s on the EV at 10 m/s: the recording drives through
    # the EV; once the EV's body is in its lane, the reactive replay brakes by the IDM.
    s = [-12.0 + 20.0 * t for t in T]
    fixed, react = _traffic([_rv(s=s)]), _traffic([_rv(s=s)], reactive=True)
    ev_s = 0.0
    for k in range(100):
        ev_ey = 0.0 if k < 10 else 2.0  # the EV's body touches lane 1 from 0.1 s on
        for tr in (fixed, react):
            tr.step(0.01, ev_s, ev_ey, 10.0)
        ev_s += 0.1
    assert fixed.s[0] == pytest.approx(-12.0 + 20.0)  # still the recording
    assert react.idm_driven.tolist() == [True]
    assert react.v[0] < 15.0  # braking hard for the slower EV ahead
    assert ev_s - react.s[0] > 0.5 * (4.8 + VehicleParams().length)  # no overlap


def test_reactive_replay_runs_without_collision_where_the_recording_hits_the_ev():
    # The recording drives straight through where the EV changes lanes.
    s = [-40.0 + 16.0 * t for t in T]
    base = _scenario([_vehicle(s=s, v=[16.0] * 4)], duration=10.0)
    hit = summarize(run_scenario(scenario_from_dict(base), "none"))
    soft = summarize(run_scenario(scenario_from_dict(
        _scenario([_vehicle(s=s, v=[16.0] * 4)], reactive=True, duration=10.0)), "none"))
    assert hit["collision"] and not soft["collision"]
    assert soft["min_distance_m"] > 5.0
