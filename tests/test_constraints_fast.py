"""The cheap paths of control/constraints.py give the bits of the plain ones: the TV
prediction (lone TVs in closed form) against its NumPy loop, and the bounds on a constant
road against a step-by-step evaluation of (9) and (10)."""

import math
import random
import types

import numpy as np
import pytest

from steerguard.control import constraints as C
from steerguard.params import IDMParams, RoadParams, SafetyParams, VehicleParams
from steerguard.state import TargetObservation

N, TS = 10, 0.1
VP = VehicleParams()


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit (the sign of zero included)."""
    return (a.shape == b.shape and np.array_equal(a, b)
            and np.array_equal(np.signbit(a), np.signbit(b)))


def _scene(rng: random.Random, n: int) -> tuple[TargetObservation, ...]:
    own = rng.random() < 0.4
    speed = [lambda: 0.0, lambda: rng.uniform(0.0, 0.12), lambda: 0.1,
             lambda: rng.uniform(0.0, 30.0)]
    tg = tuple(TargetObservation(
        i, rng.uniform(-80.0, 80.0), rng.choice(speed)(), rng.choice([-1, 0, 1, 2]),
        length=rng.uniform(3.5, 15.0) if own else None,
        width=rng.uniform(1.0, 3.0) if rng.random() < 0.3 else None,
        ey=rng.uniform(-4.0, 7.0) if rng.random() < 0.3 else None)
        for i in range(n))
    if n and rng.random() < 0.3:  # a tie in arc length
        tg = (*tg, TargetObservation(n, tg[0].s, 10.0, tg[0].lane))
    return tg


def _numpy_loop(monkeypatch, *args, **kw):
    """predict_targets through its NumPy loop (the path for non-finite data)."""
    monkeypatch.setattr(C, "math", types.SimpleNamespace(isfinite=lambda x: False))
    try:
        return C.predict_targets(*args, **kw)
    finally:
        monkeypatch.setattr(C, "math", math)


def test_prediction_of_lone_and_following_tvs_gives_the_numpy_bits(monkeypatch):
    rng = random.Random(11)
    lone = 0
    for _ in range(400):
        tg = _scene(rng, rng.choice([1, 1, 2, 3, 6]))
        ev = (dict(ev_s=rng.uniform(-20, 20), ev_v=rng.uniform(5, 20),
                   ev_lane=rng.choice([0, 1])) if rng.random() < 0.4 else {})
        fast = C.predict_targets(tg, N, TS, IDMParams(), VP.length, **ev)
        ref = _numpy_loop(monkeypatch, tg, N, TS, IDMParams(), VP.length, **ev)
        assert _same(fast[0], ref[0]) and _same(fast[1], ref[1])
        lanes = [t.lane for t in tg]
        lone += sum(lanes.count(t.lane) == 1 for t in tg)
    assert lone > 300  # the closed form was exercised


def test_a_lone_tv_keeps_its_speed_and_drives_on():
    tg = (TargetObservation(0, -48.2, 20.0, 1),)
    s, v = C.predict_targets(tg, N, TS, IDMParams(), VP.length)
    assert np.all(v == 20.0)
    np.testing.assert_allclose(s[0], -48.2 + 2.0 * np.arange(N + 1), atol=1e-12)


def _reference_bounds(ey0, s0, vx0, targets, road, sp):
    """(9), (10) step by step and TV by TV on a constant road, with the formulas' order."""
    w, wc, mg = road.lane_width, VP.width, sp.margin
    home = math.floor(ey0 / w + 0.5)
    s_ev = s0 + TS * vx0 * np.arange(N + 1)
    s_tv, v_tv = C.predict_targets(targets, N, TS, IDMParams(), VP.length)

    def usable(lane, i):
        if not -road.lanes_right <= lane <= road.lanes_left:
            return False
        lo, hi = lane * w - 0.5 * w, lane * w + 0.5 * w
        for k, t in enumerate(targets):
            ey = t.lane * w if t.ey is None else t.ey
            half = 0.5 * (wc if t.width is None else t.width)
            if not (ey - half + 1e-12 < hi and ey + half - 1e-12 > lo):
                continue
            extra = 0.0 if t.length is None else 0.5 * (t.length - VP.length)
            dv = v_tv[k, i] - vx0
            front = sp.d0 + sp.t_gap * max(0.0, dv) + extra  # (9a)
            rear = sp.d0 - sp.t_gap * min(0.0, dv) + extra  # (9b)
            if s_tv[k, i] - rear <= s_ev[i] <= s_tv[k, i] + front:
                return False
        return True

    narrow, wide = 0.5 * (w - wc) - mg, 1.5 * w - 0.5 * wc - mg
    up = [home * w + (wide if usable(home + 1, i) else narrow) for i in range(N + 1)]
    down = [home * w - (wide if usable(home - 1, i) else narrow) for i in range(N + 1)]
    return np.array(down), np.array(up), home


@pytest.mark.parametrize("seed", range(3))
def test_constant_road_bounds_follow_9_and_10_step_by_step(seed):
    rng = random.Random(seed)
    for _ in range(150):
        road = RoadParams(lanes_left=rng.randint(0, 2), lanes_right=rng.randint(0, 2),
                          lane_width=rng.choice([3.4, 3.75]))
        sp = SafetyParams()
        tg = _scene(rng, rng.choice([0, 1, 2, 4, 9]))  # 9: more than _FLOAT_ROWS in a lane
        ey0, s0, vx0 = rng.uniform(-2.0, 4.0), rng.uniform(-10, 10), rng.uniform(5, 25)
        b = C.lateral_bounds(ey0, s0, vx0, tg, N, TS, road, VP, sp, IDMParams())
        lo, hi, home = _reference_bounds(ey0, s0, vx0, tg, road, sp)
        assert b.home_lane == home
        assert _same(np.abs(b.ey_min), np.abs(lo)) and np.array_equal(b.ey_min, lo)
        assert np.array_equal(b.ey_max, hi)
        assert np.array_equal(b.kappa, np.full(N + 1, road.curvature))
