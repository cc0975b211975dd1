"""IntentEstimator's cheaper paths give its bits: set_steering keeps the discretisation of
an unchanged model (no matrix exponential per run) and drops it for a new one; the gain
comes from LAPACK directly, as np.linalg.solve would give it."""

import dataclasses

import numpy as np
import pytest

from steerguard.control import intent
from steerguard.control.intent import IntentEstimator
from steerguard.params import SteeringParams


def _feed(est: IntentEstimator) -> list[float]:
    out = []
    for k in range(60):
        t = 0.01 * k
        est.update(t, 0.02 * np.sin(3 * t), 0.06 * np.cos(3 * t), -0.5 * t, 0.1)
        out.append(est.driver_torque)
    return out


def test_an_unchanged_model_keeps_its_discretisation_and_its_bits():
    est = IntentEstimator()
    first = _feed(est)
    Ad = est._discrete(0.01)[0]
    est.set_steering(SteeringParams())  # what Adaptation.reset does before every run
    est.reset()
    assert est._discrete(0.01)[0] is Ad
    assert _feed(est) == first == _feed(IntentEstimator())


def test_a_new_model_is_discretised_anew():
    est = IntentEstimator()
    _feed(est)
    Ad = est._discrete(0.01)[0]
    stiff = dataclasses.replace(SteeringParams(), k_eq=2.0 * SteeringParams().k_eq)
    est.set_steering(stiff)
    assert est._discrete(0.01)[0] is not Ad
    assert not np.array_equal(est._discrete(0.01)[0], Ad)
    est.reset()
    assert _feed(est) == _feed(IntentEstimator(stiff))


def test_the_gain_from_lapack_equals_numpys_solve(monkeypatch):
    fast = _feed(IntentEstimator())
    fast_P = IntentEstimator()
    _feed(fast_P)
    monkeypatch.setattr(intent, "_dgesv", lambda S, B: (None, None, np.linalg.solve(S, B), 0))
    ref_P = IntentEstimator()
    assert _feed(ref_P) == fast
    assert np.array_equal(ref_P._P, fast_P._P) and np.array_equal(ref_P._x, fast_P._x)


def test_a_singular_innovation_raises_as_numpy_does(monkeypatch):
    est = IntentEstimator()
    est.update(0.0, 0.0, 0.0, 0.0)
    monkeypatch.setattr(intent, "_dgesv", lambda S, B: (None, None, B, 1))
    with pytest.raises(np.linalg.LinAlgError):
        est.update(0.01, 0.0, 0.0, 0.0)
