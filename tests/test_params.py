"""Parameter validation: bad values raise ValueError naming the class and the field."""

import dataclasses

import pytest

from steerguard.params import (
    IDMParams,
    MPCParams,
    RoadParams,
    SafetyParams,
    SteeringParams,
    VehicleParams,
)


def test_defaults_are_the_papers():
    v, s, m = VehicleParams(), SteeringParams(), MPCParams()
    assert (v.m, v.I, v.lf, v.lr, v.Cf, v.Cr) == (1830.0, 3477.0, 1.152, 1.693, 40703.0, 64495.0)
    assert (s.J_eq, s.b_eq, s.k_eq) == (0.5, 2.5, 6.25)
    assert (m.Ts, m.T_mpc, m.N, m.Q, m.R, m.M) == (0.1, 0.2, 10, 10.0, 10.0, 10000.0)
    assert m.moves_per_solve == 2


@pytest.mark.parametrize(
    "cls, field, value",
    [
        (VehicleParams, "m", -1830.0),
        (VehicleParams, "Cf", 0.0),
        (SteeringParams, "J_eq", 0.0),
        (IDMParams, "T", -1.0),
        (SafetyParams, "d0", -6.0),
        (MPCParams, "N", 0),
        (MPCParams, "Ts", 0.0),
        (MPCParams, "T_mpc", 0.15),
        (RoadParams, "lane_width", -3.4),
        (VehicleParams, "m", float("nan")),
    ],
)
def test_invalid_value_names_the_field(cls, field, value):
    with pytest.raises(ValueError, match=rf"{cls.__name__}\.{field}\b"):
        cls(**{field: value})


def test_zero_horizon_and_negative_mass_messages():
    with pytest.raises(ValueError, match=r"MPCParams\.N = 0"):
        MPCParams(N=0)
    with pytest.raises(ValueError, match=r"VehicleParams\.m = -1"):
        VehicleParams(m=-1.0)


def test_frozen_and_replace_validates():
    v = VehicleParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        v.m = 1.0  # type: ignore[misc]
    assert dataclasses.replace(v, m=1500.0).m == 1500.0
    with pytest.raises(ValueError, match="VehicleParams.m"):
        dataclasses.replace(v, m=-1.0)
