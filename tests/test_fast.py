"""The compiled closed loop (steerguard.sim.fast) gives today's loop's log."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from steerguard.experiment import build_controller, with_preset
from steerguard.params import (
    DriverParams,
    MonitorParams,
    RecordedVehicle,
    ReplayParams,
    RoadParams,
    RoadProfile,
    TargetSpec,
)
from steerguard.scenario import load_scenario
from steerguard.sim import fast
from steerguard.sim.loop import simulate

pytestmark = pytest.mark.skipif(fast.find_compiler() is None,
                                reason="the compiled loop needs a C compiler (cc, gcc, clang)")

_ARRAYS = ("t", "x", "tau_c", "tau_cmd", "tau_d", "override", "tv_s", "tv_v", "tv_ey", "delta",
           "plan_t", "plan_u", "plan_x", "plan_ey_min", "plan_ey_max")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("STEERGUARD_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def _both(sc, kind: str | None = "rti"):
    """The logs of the reference loop and of the compiled loop (a fresh controller each)."""
    if kind is not None:
        sc, kind = with_preset(sc, kind)
    ref = simulate(sc, None if kind is None else build_controller(sc, kind), fast=False)
    new = simulate(sc, None if kind is None else build_controller(sc, kind), fast=True)
    return ref, new


def _assert_same(ref, new, tol: float = 1e-9) -> None:
    for name in _ARRAYS:
        a, b = getattr(ref, name, None), getattr(new, name, None)
        assert (a is None) == (b is None), name
        if a is None:
            continue
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        assert a.shape == b.shape, name
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        if a.size:
            err = np.nanmax(np.abs(a - b)) if np.isfinite(a).any() else 0.0
            assert err <= tol, f"{name}: {err}"
    assert ref.solve_status == new.solve_status
    assert ref.solve_validation == new.solve_validation
    r, n = ref.record, new.record
    assert r.monitor == n.monitor
    assert r.driver == n.driver
    assert (r.final_lane, r.tv_lanes, r.sensors_dropped) == (n.final_lane, n.tv_lanes,
                                                            n.sensors_dropped)
    assert r.report == n.report
    assert r.controller == n.controller


def _paper(**changes):
    return dataclasses.replace(load_scenario("paper"), **changes)


def test_paper_case_rti_gives_the_same_log():
    """The paper case with rti: every array within 1e-9 (in fact bit for bit)."""
    ref, new = _both(_paper())
    _assert_same(ref, new)
    assert np.array_equal(ref.x, new.x) and np.array_equal(ref.tau_cmd, new.tau_cmd)
    assert ref.record.monitor["rate_limited"] > 0  # the monitor acted
    assert ref.record.driver.yield_s is not None  # and the driver yielded


def test_without_controller_gives_the_same_log():
    """No assistance: the unassisted twin of a sweep case."""
    _assert_same(*_both(_paper(), None))


def test_rti_intent_observes_the_same_measurements():
    """rti-intent estimates from the EPS measurements of every fine step (observe)."""
    ref, new = _both(_paper(), "rti-intent")
    _assert_same(ref, new)


def test_several_tvs_on_a_curved_road():
    """Five TVs in three lanes (followers, a tie, a non-reacting one), constant curvature."""
    tvs = (TargetSpec(lane=1, gap=-48.2, speed=20.0, desired_speed=20.0),
           TargetSpec(lane=1, gap=-70.0, speed=22.0, desired_speed=24.0),
           TargetSpec(lane=1, gap=30.0, speed=9.0, desired_speed=12.0, reacts=False),
           TargetSpec(lane=0, gap=25.0, speed=10.0, desired_speed=10.0),
           TargetSpec(lane=-1, gap=-10.0, speed=12.0, desired_speed=14.0))
    sc = _paper(targets=tvs, road=RoadParams(lane_width=3.4, lanes_left=1, lanes_right=1,
                                             curvature=0.004))
    _assert_same(*_both(sc))


def test_stiff_driver_lag_thresholds_and_a_weak_eps():
    """A stiff driver with a perception lag and dead bands; the motor at 80 %."""
    drv = dataclasses.replace(load_scenario("paper").driver, behaviour="stiff", lk_lag=0.1,
                              lk_threshold_ey=0.02, lk_threshold_rate=0.02)
    sc = _paper(driver=drv)
    sc = dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, eps_gain=0.8))
    _assert_same(*_both(sc))


def test_keep_lane_and_tight_monitor_limits():
    """Lane keeping; a monitor with tight limits (absolute, rate and window acting)."""
    mon = dataclasses.replace(MonitorParams(), tau_max=1.0, rate_up=20.0, window_delta=0.3)
    ref, new = _both(_paper(monitor=mon))
    _assert_same(ref, new)
    counters = ref.record.monitor
    assert counters["abs_clips"] > 0 and counters["window_limited"] > 0
    _assert_same(*_both(_paper(driver=DriverParams(), duration=4.0)))


def test_what_is_not_compiled_says_why():
    """unsupported() names the reason; simulate falls back and says so once."""
    sc = _paper()
    assert fast.unsupported(sc) is None
    two = dataclasses.replace(sc, driver=dataclasses.replace(sc.driver, model="two-point"))
    assert "two-point" in fast.unsupported(two)
    faulty = dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, delay=0.05))
    assert "sensor faults" in fast.unsupported(faulty)
    mqb = _paper(monitor=dataclasses.replace(MonitorParams(), frame_period=0.02))
    assert "frame_period" in fast.unsupported(mqb)
    assert "external traffic" in fast.unsupported(sc, traffic=lambda s, s0: None)
    reactive = dataclasses.replace(_replay_scene(), replay=dataclasses.replace(
        _replay_scene().replay, reactive=True))
    assert "reactive" in fast.unsupported(reactive)
    assert fast.unsupported(_replay_scene()) is None
    with pytest.raises(ValueError, match="frame_period"):
        simulate(mqb, fast=True)
    short = dataclasses.replace(mqb, duration=1.0)
    fast._NOTED.clear()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        simulate(short)
        simulate(short)
    said = [w for w in seen if "compiled closed loop" in str(w.message)]
    assert len(said) == 1 and "frame_period" in str(said[0].message)


def test_without_a_compiler_the_reference_loop_runs(monkeypatch):
    """No compiler: today's loop, the same log, and one warning naming why."""
    sc = _paper(duration=3.0)
    ref = simulate(sc, build_controller(sc, "rti"), fast=False)
    monkeypatch.setattr(fast, "find_compiler", lambda: None)
    fast._NOTED.clear()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        log = simulate(sc, build_controller(sc, "rti"))
    assert any("no C compiler" in str(w.message) for w in seen)
    _assert_same(ref, log, tol=0.0)


def test_cache_is_keyed_by_the_model(tmp_path, monkeypatch):
    """Built once into STEERGUARD_CACHE; another model gets its own build."""
    monkeypatch.setenv("STEERGUARD_CACHE", str(tmp_path))
    fast._BY_PLANT.clear()
    fast._LIBS.clear()
    sc = _paper(duration=0.5)
    simulate(sc, fast=True)
    built = sorted((tmp_path / "fastloop").glob("*.so"))
    assert len(built) == 1
    fast._BY_PLANT.clear()
    fast._LIBS.clear()
    simulate(sc, fast=True)  # found in the cache: no new build
    assert sorted((tmp_path / "fastloop").glob("*.so")) == built
    heavy = _paper(duration=0.5, vehicle=dataclasses.replace(sc.vehicle, m=1500.0))
    simulate(heavy, fast=True)
    assert len(list((tmp_path / "fastloop").glob("*.so"))) == 2
    assert not list((tmp_path / "fastloop").glob("build-*"))  # no temporary left over


def test_compiled_calibration_gives_the_same_amplitude(monkeypatch):
    """The driver's calibration on the compiled steps: the same amplitude, bit for bit."""
    from steerguard.sim.driver import calibrate_amplitude

    sc = load_scenario("paper")
    drv = dataclasses.replace(sc.driver, duration=4.5)
    road = dataclasses.replace(sc.road, curvature=0.003)
    got = []
    for mode in ("1", "0"):
        monkeypatch.setenv("STEERGUARD_FAST_LOOP", mode)
        calibrate_amplitude.cache_clear()
        got.append(calibrate_amplitude(drv, sc.vehicle, sc.steering, sc.plant, road, 12.0))
    calibrate_amplitude.cache_clear()
    assert got[0] == got[1]


def test_sweep_with_reused_controllers_gives_the_same_rows(tmp_path):
    """A worker's controllers are built once and reset per run: the rows of new ones."""
    import csv

    from steerguard.experiment.sweep import run_sweep
    from steerguard.scenario.sweepfile import sweep_from_dict

    sweep = sweep_from_dict({
        "name": "reuse", "base": "paper", "controllers": ["rti", "rti-intent"], "samples": 3,
        "seed": 5, "random": {"ego.speed": [8.0, 14.0], "driver.duration": [4.0, 6.0]},
    }, "<test>")
    rows = []
    for reuse in (False, True):
        out = tmp_path / f"reuse{reuse}"
        res = run_sweep(sweep, out, workers=1, progress=False, reuse_controllers=reuse)
        assert res.errors == 0 and res.ran == 9
        with (out / "results.csv").open() as fh:
            rows.append(sorted(csv.DictReader(fh), key=lambda r: (r["case"], r["controller"])))
    timing = {"solve_ms_median", "solve_ms_p99"}
    for a, b in zip(*rows, strict=True):
        assert {k: v for k, v in a.items() if k not in timing} == {
            k: v for k, v in b.items() if k not in timing}


def test_override_latch_and_release_counted_alike():
    """A low override torque: the driver's opposition latches and releases the override."""
    mon = dataclasses.replace(MonitorParams(), override_torque=0.4, release_torque=0.3,
                              release_time=0.2)
    ref, new = _both(_paper(monitor=mon))
    _assert_same(ref, new)
    assert ref.record.monitor["overrides"] > 0 and ref.record.monitor["override_s"] > 0


def test_the_recommended_controller_with_the_torque_time_rule_gives_the_same_log():
    """rti-robust (the torque-time override rule, rti-branch) on the paper case: the
    compiled loop runs it (no fallback) and gives today's log."""
    sc, kind = with_preset(_paper(), "rti-robust")
    assert sc.monitor.override_rule == "torque-time" and fast.unsupported(sc) is None
    ref, new = _both(_paper(), "rti-robust")
    _assert_same(ref, new)


@pytest.mark.parametrize("peak", [9.25, 0.9])
def test_torque_time_latch_and_release_counted_alike(peak):
    """The torque-time rule with a low allowance: the held opposition latches by its
    impulse (or at once by a low peak) and releases, alike in both loops."""
    mon = dataclasses.replace(MonitorParams(), override_rule="torque-time",
                              override_torque=0.4, override_impulse=0.1, override_peak=peak,
                              release_torque=0.3, release_time=0.2)
    ref, new = _both(_paper(monitor=mon))
    _assert_same(ref, new)
    assert ref.record.monitor["overrides"] > 0 and ref.record.monitor["override_s"] > 0


def test_divergence_raises_the_same_error(monkeypatch):
    """A state beyond 1e6: both loops end the run with the same SimulationError."""
    import steerguard.sim.world as world
    from steerguard.sim.loop import SimulationError

    real = world.initial_state

    def far(plant, speed, kappa):
        x, tau = real(plant, speed, kappa)
        x = x.copy()
        x[5] = 2.0e6  # s [m]
        return x, tau

    monkeypatch.setattr(world, "initial_state", far)
    sc = _paper(duration=1.0, targets=())
    messages = []
    for mode in (False, True):
        with pytest.raises(SimulationError) as e:
            simulate(sc, fast=mode)
        messages.append(str(e.value))
    assert messages[0] == messages[1] and "diverged at t = 0.01 s" in messages[0]


def _build_in(cache: str) -> str:
    import os

    os.environ["STEERGUARD_CACHE"] = cache
    from steerguard.params import MonitorParams as MP
    from steerguard.params import PlantParams, SteeringParams, VehicleParams
    from steerguard.sim.fast import compiled_library
    from steerguard.sim.plant import Plant

    compiled_library(Plant(VehicleParams(), SteeringParams(), PlantParams()), MP())
    return "ok"


def test_two_processes_build_at_once(tmp_path):
    """Two workers building the same library into an empty cache: both load it."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        assert pool.map(_build_in, [str(tmp_path)] * 2) == ["ok", "ok"]
    assert len(list((tmp_path / "fastloop").glob("*.so"))) == 1
    assert not list((tmp_path / "fastloop").glob("build-*"))


def test_unwritable_cache_falls_back(tmp_path, monkeypatch):
    """A cache folder that cannot be made: today's loop, saying why."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("STEERGUARD_CACHE", str(blocker / "cache"))
    fast._BY_PLANT.clear()
    fast._LIBS.clear()
    fast._NOTED.clear()
    sc = _paper(duration=0.5)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        log = simulate(sc)
    assert any("compiled loop in" in str(w.message) for w in seen)
    _assert_same(simulate(sc, fast=False), log, tol=0.0)
    with pytest.raises(fast.FastLoopError):
        simulate(sc, fast=True)


def test_a_last_interval_shorter_than_the_others():
    """A duration that is not a whole number of solve intervals (705 fine steps)."""
    _assert_same(*_both(_paper(duration=7.05)))


def test_scalar_tv_prediction_gives_the_numpy_bits(monkeypatch):
    """models.idm.predict equals predict_targets' NumPy code bit for bit (random scenes with
    followers, ties, the EV as a leader, TVs standing still and TVs of their own length)."""
    import math
    import random
    import types

    from steerguard.control import constraints as C
    from steerguard.params import IDMParams
    from steerguard.state import TargetObservation

    rng = random.Random(3)
    numpy_path = types.SimpleNamespace(isfinite=lambda x: False)  # forces the NumPy code
    for _ in range(300):
        n = rng.randint(1, 5)
        own = rng.random() < 0.4  # TVs of their own length (trucks, recorded cars)
        tg = tuple(TargetObservation(
            i, rng.uniform(-80, 80), 0.0 if rng.random() < 0.15 else rng.uniform(0, 30),
            rng.choice([0, 1, -1]), length=rng.uniform(3.5, 15.0) if own else None)
            for i in range(n))
        if rng.random() < 0.3:  # a tie in arc length
            tg = (*tg, TargetObservation(n, tg[0].s, 10.0, tg[0].lane))
        ev = (dict(ev_s=rng.uniform(-20, 20), ev_v=rng.uniform(5, 20),
                   ev_lane=rng.choice([0, 1])) if rng.random() < 0.5 else {})
        fast_s, fast_v = C.predict_targets(tg, 10, 0.1, IDMParams(), 4.5, **ev)
        monkeypatch.setattr(C, "math", numpy_path)
        ref_s, ref_v = C.predict_targets(tg, 10, 0.1, IDMParams(), 4.5, **ev)
        monkeypatch.setattr(C, "math", math)
        assert np.array_equal(fast_s, ref_s) and np.array_equal(fast_v, ref_v)


# --------------------------------------------------- road profiles and recorded traffic

_SCENES = Path(__file__).resolve().parents[1] / "sweeps" / "commonroad-scenes"


def _profile(lane_ends: bool = True) -> RoadParams:
    """Three lanes along s: straight, a left curve of 250 m radius, a right one of 400 m,
    straight; the starting lane narrows from 3.5 to 3.1 m and the left lane ends (from 3.5 m
    at s = 30 m to width 0 at s = 60 m, where the EV's lane change is) when ``lane_ends``."""
    s = np.arange(-100.0, 405.0, 5.0)
    k = np.interp(s, [0, 30, 50, 90, 110, 130, 170, 190, 400],
                  [0, 0, 0.004, 0.004, 0, 0, -0.0025, 0, 0])
    w0 = np.interp(s, [0, 60, 100, 400], [3.5, 3.5, 3.1, 3.1])
    end = 0.0 if lane_ends else 3.5
    w1 = np.interp(s, [0, 30, 60, 400], [3.5, 3.5, end, end])
    rows = [-0.5 * w0 - 3.5, -0.5 * w0, 0.5 * w0, 0.5 * w0 + w1]
    return RoadParams(lane_width=3.5, lanes_left=1, lanes_right=1, profile=RoadProfile(
        s=tuple(s), kappa=tuple(k), boundaries=tuple(tuple(r) for r in rows)))


@pytest.mark.parametrize("kind", ["rti", None])
def test_a_road_profile_with_idm_traffic_gives_the_same_log(kind):
    """Curvature, lane widths and a lane that ends along s: the plant's curvature, the
    driver's lane centres and hold, the TVs' lane centres and (1f) factors, the EV's body
    lanes (a lane of width 0 is not touched) all read along s in the C."""
    tvs = (TargetSpec(lane=1, gap=-48.2, speed=20.0, desired_speed=20.0),
           TargetSpec(lane=1, gap=-75.0, speed=21.0, desired_speed=23.0),
           TargetSpec(lane=0, gap=30.0, speed=9.0, desired_speed=12.0),
           TargetSpec(lane=-1, gap=-10.0, speed=12.0, desired_speed=14.0, reacts=False))
    sc = _paper(targets=tvs, road=_profile(), duration=14.0)
    assert fast.unsupported(sc) is None
    ref, new = _both(sc, kind)
    _assert_same(ref, new)
    assert np.ptp(ref.tv_ey[:, 0]) > 1.0  # the TVs follow their lane's centre along s
    if kind is not None:
        assert ref.record.driver.yield_s is not None  # he yields: his lane read along s
        assert np.abs(ref.tau_cmd).max() > 1.0


def _replay_scene(road: RoadParams | None = None) -> object:
    """Recorded traffic on a profile road: a car that changes from the left lane into the
    EV's, a truck of its own size whose recording ends early, a car that enters late, a
    static box and a car in the right lane."""
    T = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    vs = (RecordedVehicle(id=1, length=4.5, width=1.8, t=T,
                          s=(-40.0, -20.0, 0.5, 21.0, 41.0, 61.0, 81.0),
                          ey=(3.5, 3.5, 3.2, 2.0, 0.6, 0.1, 0.0),
                          v=(20.0, 20.5, 20.5, 20.2, 20.0, 20.0, 20.0),
                          heading=(0.0, 0.0, -0.05, -0.12, -0.08, -0.02, 0.0)),
          RecordedVehicle(id=2, length=14.6, width=2.6, t=(0.0, 1.0, 2.0),
                          s=(-70.0, -52.0, -34.5), ey=(3.5, 3.5, 3.45), v=(18.0, 17.5, 17.5)),
          RecordedVehicle(id=3, length=4.2, width=1.7, t=(2.5, 3.5, 4.5),
                          s=(60.0, 72.0, 84.5), ey=(0.05, 0.0, -0.1), v=(12.0, 12.5, 12.5)),
          RecordedVehicle(id=4, length=2.0, width=1.0, t=(0.0,), s=(150.0,), ey=(-3.6,),
                          v=(0.0,), static=True),
          RecordedVehicle(id=5, length=4.8, width=1.9, t=T,
                          s=(-5.0, 8.0, 21.0, 34.0, 47.0, 60.0, 73.0), ey=(-3.5,) * 7,
                          v=(13.0,) * 7))
    return _paper(road=road or _profile(lane_ends=False), targets=(), duration=10.0,
                  replay=ReplayParams(vehicles=vs))


@pytest.mark.parametrize("kind", ["rti", "rti-robust", None])
def test_a_replay_with_a_lane_changing_vehicle_gives_the_same_log(kind):
    """A recorded car that changes lanes (its lane at each solve read along s), vehicles
    before, beyond and without samples, a static box, on a profile road."""
    sc = _replay_scene()
    ref, new = _both(sc, kind)
    _assert_same(ref, new)
    assert np.ptp(ref.tv_ey[:, 0]) > 3.0  # vehicle 1 changes lanes
    assert ref.record.tv_length[1] == 14.6  # sizes of their own


@pytest.mark.parametrize("scene", ["USA_US101-3_3_T-1", "USA_US101-10_2_T-1",
                                   "USA_US101-29_1_T-1"])
@pytest.mark.parametrize("kind", ["rti", None])
def test_a_replayed_us101_scene_gives_the_same_log(scene, kind):
    """The imported NGSIM scenes: recorded vehicles of their own sizes on a profile road."""
    sc = load_scenario(str(_SCENES / f"{scene}.toml"))
    assert fast.unsupported(sc) is None
    ref, new = _both(sc, kind)
    _assert_same(ref, new)
    assert ref.tv_s.shape[1] >= 11


@pytest.mark.parametrize("lane_ends", [True, False])
def test_lanes_of_gives_lane_of_element_by_element(lane_ends):
    """The replay's lanes at every step in one pass (road.lanes_of) are road.lane_of's, on
    the boundaries, beyond the edges and where a lane has width 0, and on a constant road."""
    from steerguard.road import boundaries_at, lane_of, lanes_of

    rng = np.random.default_rng(14)
    for road in (_profile(lane_ends), RoadParams(lane_width=3.4, lanes_left=1, lanes_right=1)):
        s, ey = rng.uniform(-150.0, 450.0, 4000), rng.uniform(-20.0, 20.0, 4000)
        if road.profile is not None:  # exactly on a boundary, and at the samples
            b = boundaries_at(road, s[:400])
            ey[:400] = b[rng.integers(0, b.shape[0], 400), np.arange(400)]
            s[400:500] = rng.choice(road.profile.s, 100)
        want = [lane_of(road, float(e), float(x)) for e, x in zip(ey, s, strict=True)]
        assert lanes_of(road, ey, s).tolist() == want
