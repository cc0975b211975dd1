"""Lateral bounds (10) with the safety box (9): known answers and which steps tighten."""

import numpy as np
import pytest

from steerguard.control.constraints import lateral_bounds
from steerguard.params import IDMParams, RoadParams, SafetyParams, VehicleParams
from steerguard.state import TargetObservation

N, TS = 10, 0.1
WIDE, NARROW = 4.07, 0.67  # Table 3 (paper widths, 0.1 m margin)


def _bounds(targets=(), road=RoadParams(), s0=0.0, vx0=10.0, ey0=0.0):
    return lateral_bounds(ey0, s0, vx0, tuple(targets), N, TS, road, VehicleParams(),
                          SafetyParams(), IDMParams())


def test_paper_values_without_targets():
    b = _bounds()
    np.testing.assert_allclose(b.ey_min, -NARROW, atol=1e-12)
    np.testing.assert_allclose(b.ey_max, WIDE, atol=1e-12)
    assert b.ey_min.shape == b.ey_max.shape == (N + 1,)


def test_tv_alongside_in_left_lane_closes_it():
    b = _bounds([TargetObservation(1, s=0.0, v=10.0, lane=1)])
    np.testing.assert_allclose(b.ey_max, NARROW, atol=1e-12)
    np.testing.assert_allclose(b.ey_min, -NARROW, atol=1e-12)


def test_box_reaching_the_ev_later_tightens_only_those_steps():
    # TV 20.5 m behind at 20 m/s, EV at 10 m/s: d_front = 6 + 10 = 16 m, so the box front
    # s_t + 16 = -4.5 + 1.0 i reaches s_e = 1.0 i from step i = 5 on (and d_rear keeps it).
    b = _bounds([TargetObservation(1, s=-20.5, v=20.0, lane=1)])
    np.testing.assert_allclose(b.ey_max[:5], WIDE, atol=1e-12)
    np.testing.assert_allclose(b.ey_max[5:], NARROW, atol=1e-12)
    np.testing.assert_allclose(b.ey_min, -NARROW, atol=1e-12)


def test_tv_far_ahead_and_faster_is_no_constraint():
    b = _bounds([TargetObservation(1, s=40.0, v=15.0, lane=1)])
    np.testing.assert_allclose(b.ey_max, WIDE, atol=1e-12)


def test_tv_in_right_lane_tightens_only_the_lower_bound():
    road = RoadParams(lanes_left=1, lanes_right=1)
    free = _bounds(road=road)
    np.testing.assert_allclose(free.ey_min, -WIDE, atol=1e-12)
    b = _bounds([TargetObservation(1, s=2.0, v=10.0, lane=-1)], road=road)
    np.testing.assert_allclose(b.ey_min, -NARROW, atol=1e-12)
    np.testing.assert_allclose(b.ey_max, free.ey_max, atol=1e-12)


@pytest.mark.parametrize("lane", [1, -1])
def test_mirror_symmetry_of_the_bounds(lane):
    road = RoadParams(lanes_left=1, lanes_right=1)
    tv = TargetObservation(1, s=-20.5, v=20.0, lane=lane)
    mirrored = TargetObservation(1, s=-20.5, v=20.0, lane=-lane)
    a, b = _bounds([tv], road=road), _bounds([mirrored], road=road)
    np.testing.assert_allclose(a.ey_max, -b.ey_min, atol=1e-12)
    np.testing.assert_allclose(a.ey_min, -b.ey_max, atol=1e-12)
