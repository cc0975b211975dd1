"""Lanes and lane membership on a road of constant curvature (SPEC section 9)."""

from __future__ import annotations

import math

from .params import RoadParams, VehicleParams

__all__ = ["lane_of", "lane_span", "body_lanes", "has_lane"]


def lane_of(road: RoadParams, ey: float) -> int:
    """Lane index of a lateral offset ``ey`` [m] from the EV's starting lane centre."""
    return int(math.floor(ey / road.lane_width + 0.5))


def lane_span(road: RoadParams, lane: int) -> tuple[float, float]:
    """Right and left edge [m] of lane ``lane``, as lateral offsets."""
    c = lane * road.lane_width
    return c - 0.5 * road.lane_width, c + 0.5 * road.lane_width


def body_lanes(road: RoadParams, vehicle: VehicleParams, ey: float) -> set[int]:
    """Lanes that a car body of width ``vehicle.width`` centred at ``ey`` [m] touches."""
    half = 0.5 * vehicle.width
    return set(range(lane_of(road, ey - half + 1e-12), lane_of(road, ey + half - 1e-12) + 1))


def has_lane(road: RoadParams, lane: int) -> bool:
    """Whether lane ``lane`` (relative index) exists on ``road``."""
    return -road.lanes_right <= lane <= road.lanes_left
