"""Measurement validation: one test per rule, its defined behaviour and its diagnostic."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from steerguard.control.validation import (
    ACTIONS,
    Diagnostic,
    MeasurementValidator,
    ValidationResult,
    state_bounds,
)
from steerguard.params import ValidationParams
from steerguard.state import NX, Observation, TargetObservation, X

NAN, INF = math.nan, math.inf


def good_state(**kw) -> np.ndarray:
    x = np.zeros(NX)
    x[X.VX], x[X.S] = 10.6, 100.0
    for k, v in kw.items():
        x[X[k.upper()]] = v
    return x


def obs(t=0.0, **kw) -> Observation:
    kw.setdefault("state", good_state())
    return Observation(t, **kw)


def tv(id=1, s=60.0, v=20.0, lane=1, age=0.0):
    return TargetObservation(id, s, v, lane, age)


def codes(res: ValidationResult) -> set[tuple[str, str, str]]:
    return {(d.code, d.field, d.action) for d in res.diagnostics}


# --- parameters --------------------------------------------------------------------------


@pytest.mark.parametrize("field, value", [
    ("time_jump_max", 0.0), ("resync_samples", 0), ("resync_samples", 1.5),
    ("vx_min", -1.0), ("vx_max", 0.0), ("epsi_max", 0.0), ("kappa_max", NAN),
    ("tv_max_age", -0.1), ("hold_time", -1.0), ("tv_lane_max", -1), ("tv_lane_max", 1.5),
    ("tv_lane_max", True), ("tv_range", INF),
])
def test_params_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=rf"ValidationParams\.{field} ="):
        ValidationParams(**{field: value})


def test_state_bounds_follow_the_layout():
    lo, hi = state_bounds(ValidationParams())
    assert (lo[X.VX], hi[X.VX]) == (0.0, 70.0)
    assert hi[X.EPSI] == -lo[X.EPSI] == 0.5 and hi[X.THETA] == 10.0
    assert lo[X.S] == -INF and hi[X.S] == INF


# --- a clean observation -----------------------------------------------------------------


def test_a_valid_observation_passes_unchanged():
    v = MeasurementValidator()
    o = obs(0.1, kappa=0.01, tau_d=1.0, targets=(tv(2), tv(1, age=0.2)), tau_applied=-1.0)
    res = v.check(o)
    assert res.ok and res.action == "ok" and res.diagnostics == ()
    c = res.obs
    assert c.t == 0.1 and c.kappa == 0.01 and c.tau_d == 1.0 and c.tau_applied == -1.0
    np.testing.assert_array_equal(c.state, o.state)
    assert c.state is not o.state  # a copy: the caller may reuse its buffer
    assert [x.id for x in c.targets] == [1, 2]
    assert c.active is True


def test_numpy_scalars_and_lists_are_accepted():
    v = MeasurementValidator()
    t = TargetObservation(np.int64(3), np.float64(60.0), 20.0, np.int32(1), 0.0)
    res = v.check(Observation(np.float64(1.0), list(good_state()), targets=[t],
                              active=np.bool_(True)))
    assert res.ok and res.obs.targets[0].id == 3 and type(res.obs.targets[0].id) is int


# --- time ----------------------------------------------------------------------------------


@pytest.mark.parametrize("t, code", [(NAN, "time-nonfinite"), (INF, "time-nonfinite"),
                                     ("soon", "time-nonfinite"), (0.5, "time-backwards"),
                                     (1.0, "time-repeat")])
def test_time_faults_reject_and_leave_the_memory_untouched(t, code):
    v = MeasurementValidator()
    assert v.check(obs(1.0, targets=(tv(),))).ok
    res = v.check(obs(t, state=good_state(ey=NAN)))
    assert res.obs is None and res.action == "reject"
    assert codes(res) == {(code, "t", "reject")}
    # Nothing was remembered: the next sample is judged against t = 1.0 and is clean.
    assert v.check(obs(1.1, targets=(tv(s=62.0),))).ok


def test_one_time_stamp_far_in_the_future_costs_one_sample():
    # A measurement clock must not lock the assistance out: before the fix the stamp
    # became the reference and every later sample was rejected as "from the past".
    v = MeasurementValidator()
    assert v.check(obs(1.0)).ok
    res = v.check(obs(1.0e6))
    assert res.obs is None and codes(res) == {("time-jump", "t", "reject")}
    for k in range(2, 30):
        assert v.check(obs(1.0 + 0.1 * k)).ok


@pytest.mark.parametrize("jump", [-100.0, 1.0e6])
def test_a_clock_that_really_jumped_is_taken_as_the_new_time_base(jump):
    v = MeasurementValidator(ValidationParams(resync_samples=3))
    assert v.check(obs(200.0, targets=(tv(),))).ok
    t = [200.0 + jump + 0.1 * k for k in range(3)]
    assert v.check(obs(t[0])).action == "reject"
    assert v.check(obs(t[1])).action == "reject"
    res = v.check(obs(t[2]))  # the third in a row: the clock moved
    assert res.obs is not None and ("time-resync", "t", "hold") in codes(res)
    assert res.obs.targets == ()  # tracks of the old time base are forgotten
    assert v.check(obs(t[2] + 0.1)).ok


def test_rejected_stamps_that_disagree_do_not_resync():
    v = MeasurementValidator(ValidationParams(resync_samples=2))
    assert v.check(obs(100.0)).ok
    for t in (1.0e6, 50.0, 2.0e6, 10.0):  # each far from the one before
        assert v.check(obs(t)).action == "reject"
    assert v.check(obs(100.1)).ok


def test_first_observation_may_have_any_finite_time():
    assert MeasurementValidator().check(obs(-5.0)).ok


# --- EV state --------------------------------------------------------------------------------


@pytest.mark.parametrize("field, value, code", [
    ("vx", NAN, "nonfinite"), ("vx", -1.0, "out-of-range"), ("vx", 80.0, "out-of-range"),
    ("vy", INF, "nonfinite"), ("vy", 11.0, "out-of-range"), ("r", -3.0, "out-of-range"),
    ("epsi", 0.6, "out-of-range"), ("ey", -11.0, "out-of-range"), ("s", -INF, "nonfinite"),
    ("theta", 10.5, "out-of-range"), ("theta_dot", NAN, "nonfinite"),
])
def test_bad_ev_state_holds_the_last_valid_one_then_fades_out(field, value, code):
    v = MeasurementValidator()
    good = good_state(ey=0.3)
    v.check(obs(0.0, state=good, kappa=0.002))
    bad = good_state(**{field: value})
    res = v.check(obs(0.2, state=bad, tau_d=0.5, targets=(tv(),)))
    assert res.action == "hold"
    assert codes(res) == {(code, f"state.{field}", "hold")}
    # Held: the old state, s advanced at constant speed; fresh driver torque and TVs.
    expected = good.copy()
    expected[X.S] += 10.6 * 0.2
    np.testing.assert_allclose(res.obs.state, expected)
    assert res.obs.kappa == 0.002 and res.obs.t == 0.2 and res.obs.tau_d == 0.5
    assert res.obs.targets == (tv(),)
    # Still bad after hold_time: fade out.
    res = v.check(obs(0.31, state=bad))
    assert res.obs is None and res.action == "fade-out"
    assert ("hold-expired", "state", "fade-out") in codes(res)
    assert next(d for d in res.diagnostics if d.code == "hold-expired").value == \
        pytest.approx(0.31)
    # Valid again: passes at once.
    assert v.check(obs(0.4, targets=(tv(),))).ok


@pytest.mark.parametrize("kappa, code", [(NAN, "nonfinite"), (0.06, "out-of-range"),
                                         (None, "nonfinite")])
def test_bad_curvature_holds_like_the_state(kappa, code):
    v = MeasurementValidator()
    v.check(obs(0.0, kappa=0.01))
    res = v.check(obs(0.1, kappa=kappa))
    assert res.action == "hold" and res.obs.kappa == 0.01
    assert codes(res) == {(code, "kappa", "hold")}


@pytest.mark.parametrize("state", [np.zeros(6), np.zeros((2, 8)), "abc", None, [1, "x"]])
def test_state_of_the_wrong_shape_or_type_holds(state):
    v = MeasurementValidator()
    v.check(obs(0.0))
    res = v.check(obs(0.1, state=state))
    assert res.action == "hold"
    assert {d.code for d in res.diagnostics} == {"state-shape"}


def test_invalid_first_state_fades_out_at_once():
    res = MeasurementValidator().check(obs(0.0, state=good_state(vx=NAN)))
    assert res.obs is None and res.action == "fade-out"
    d = next(d for d in res.diagnostics if d.code == "hold-expired")
    assert d.value == INF


def test_zero_hold_time_fades_out_at_once():
    v = MeasurementValidator(ValidationParams(hold_time=0.0))
    v.check(obs(0.0))
    assert v.check(obs(0.1, state=good_state(ey=NAN))).action == "fade-out"


# --- driver torque, activity, applied torque -----------------------------------------------


@pytest.mark.parametrize("tau_d, code", [(NAN, "nonfinite"), (-INF, "nonfinite"),
                                         (25.0, "out-of-range"), ("x", "nonfinite")])
def test_bad_driver_torque_fades_out(tau_d, code):
    res = MeasurementValidator().check(obs(0.0, tau_d=tau_d))
    assert res.obs is None and res.action == "fade-out"
    assert codes(res) == {(code, "tau_d", "fade-out")}


@pytest.mark.parametrize("active", [None, 1, "yes", np.array([True])])
def test_activity_flag_of_the_wrong_type_fades_out(active):
    res = MeasurementValidator().check(obs(0.0, active=active))
    assert res.obs is None and res.action == "fade-out"
    assert {(d.code, d.field) for d in res.diagnostics} == {("bad-type", "active")}


def test_inactive_is_a_valid_observation():
    res = MeasurementValidator().check(obs(0.0, active=False))
    assert res.ok and res.obs.active is False


@pytest.mark.parametrize("tau_applied, code", [(INF, "nonfinite"), (-12.0, "out-of-range")])
def test_bad_applied_torque_is_ignored(tau_applied, code):
    res = MeasurementValidator().check(obs(0.0, tau_applied=tau_applied))
    assert res.action == "ignore-field" and math.isnan(res.obs.tau_applied)
    assert codes(res) == {(code, "tau_applied", "ignore-field")}


def test_unknown_applied_torque_is_fine():
    res = MeasurementValidator().check(obs(0.0))
    assert res.ok and math.isnan(res.obs.tau_applied)


# --- target vehicles -------------------------------------------------------------------------


@pytest.mark.parametrize("bad, code, field", [
    (tv(s=NAN), "nonfinite", "targets[1].s"), (tv(v=INF), "nonfinite", "targets[1].v"),
    (tv(v=-1.0), "out-of-range", "targets[1].v"), (tv(v=71.0), "out-of-range", "targets[1].v"),
    (tv(age=NAN), "nonfinite", "targets[1].age"),
    (tv(age=-0.1), "out-of-range", "targets[1].age"),
    (tv(age=0.6), "tv-stale", "targets[1].age"),
    (tv(s=400.0), "out-of-range", "targets[1].s"),
    (tv(lane=6), "out-of-range", "targets[1].lane"),
    (tv(lane=1.0), "bad-type", "targets[1].lane"),
    (tv(id=1.5), "bad-type", "targets[0].id"), (tv(id=True), "bad-type", "targets[0].id"),
    (object(), "bad-type", "targets[0].id"),
])
def test_bad_tv_is_dropped_with_a_diagnostic(bad, code, field):
    res = MeasurementValidator().check(obs(0.0, targets=(bad, tv(id=7))))
    assert res.action == "ignore-tv"
    assert [x.id for x in res.obs.targets] == [7]
    assert codes(res) == {(code, field, "ignore-tv")}


def test_duplicate_tv_ids_keep_the_first():
    res = MeasurementValidator().check(obs(0.0, targets=(tv(s=60.0), tv(s=70.0))))
    assert res.obs.targets == (tv(s=60.0),)
    assert codes(res) == {("tv-duplicate", "targets[1].id", "ignore-tv")}


def test_targets_that_are_not_iterable_are_ignored():
    res = MeasurementValidator().check(obs(0.0, targets=5))
    assert res.action == "ignore-tv" and res.obs.targets == ()
    assert codes(res) == {("bad-type", "targets", "ignore-tv")}


def test_a_missing_tv_is_coasted_until_it_is_too_old_then_lost():
    v = MeasurementValidator()
    v.check(obs(0.0, targets=(tv(s=60.0, v=20.0, age=0.1),)))
    res = v.check(obs(0.2))  # missing
    assert res.action == "coast-tv"
    (c,) = res.obs.targets
    assert c.s == pytest.approx(64.0) and c.age == pytest.approx(0.3) and c.v == 20.0
    assert codes(res) == {("tv-missing", "targets[1]", "coast-tv")}
    res = v.check(obs(0.3, targets=(tv(s=NAN),)))  # reported but bad: coasted as well
    assert [x.age for x in res.obs.targets] == pytest.approx([0.4])
    assert {d.code for d in res.diagnostics} == {"nonfinite", "tv-missing"}
    res = v.check(obs(0.45))  # age 0.55 > 0.5: lost
    assert res.obs.targets == () and res.action == "ignore-tv"
    assert codes(res) == {("tv-lost", "targets[1]", "ignore-tv")}
    assert v.check(obs(0.5)).ok  # forgotten for good


def test_a_tv_seen_again_replaces_the_coasted_track():
    v = MeasurementValidator()
    v.check(obs(0.0, targets=(tv(s=60.0),)))
    v.check(obs(0.1))
    res = v.check(obs(0.2, targets=(tv(s=65.0),)))
    assert res.ok and res.obs.targets == (tv(s=65.0),)


def test_tv_range_check_is_skipped_without_an_ev_position():
    v = MeasurementValidator()
    res = v.check(obs(0.0, state=good_state(vx=NAN), targets=(tv(s=1e6),)))
    assert res.action == "fade-out"
    assert {d.code for d in res.diagnostics} == {"nonfinite", "hold-expired"}


# --- never raises ------------------------------------------------------------------------------


def test_anything_at_all_gives_a_defined_answer():
    v = MeasurementValidator()
    for thing in (None, 3, "obs", object()):
        res = v.check(thing)
        assert res.obs is None and res.action == "reject"


def test_an_internal_error_fades_out(monkeypatch):
    v = MeasurementValidator()
    monkeypatch.setattr(v, "_ego_check", lambda *a: 1 / 0)
    res = v.check(obs(0.0))
    assert res.obs is None and res.action == "fade-out"
    assert res.diagnostics == (Diagnostic("internal-error", "", "ZeroDivisionError("
                                          "'division by zero')", "fade-out"),)


def test_reset_forgets_time_state_and_tracks():
    v = MeasurementValidator()
    v.check(obs(5.0, targets=(tv(),)))
    v.reset()
    res = v.check(obs(0.0))
    assert res.ok and res.obs.targets == ()
    assert v.check(obs(0.1, state=good_state(vx=NAN))).action == "hold"


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-20, 20))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.3), st.lists(floats, min_size=NX, max_size=NX),
                          floats, floats, st.lists(st.tuples(st.integers(0, 3), floats, floats,
                                                             st.integers(-6, 6), floats),
                                                   max_size=3)),
                min_size=1, max_size=15))
def test_random_observations_never_raise_and_clean_ones_are_valid(seq):
    p = ValidationParams()
    lo, hi = state_bounds(p)
    v = MeasurementValidator(p)
    t = 0.0
    for dt, x, kappa, tau_d, tvs in seq:
        t += dt
        targets = tuple(TargetObservation(i, s, sp, lane, age) for i, s, sp, lane, age in tvs)
        res = v.check(Observation(t, np.array(x), kappa, tau_d, targets))
        assert res.action in ACTIONS
        if res.obs is None:
            assert res.action in ("fade-out", "reject")
            continue
        c = res.obs
        assert np.all(np.isfinite(c.state)) and np.all((lo <= c.state) & (c.state <= hi))
        assert abs(c.kappa) <= p.kappa_max and abs(c.tau_d) <= p.tau_d_max
        for g in c.targets:
            assert math.isfinite(g.s) and 0.0 <= g.v <= p.tv_v_max
            assert 0.0 <= g.age <= p.tv_max_age and abs(g.lane) <= p.tv_lane_max
        assert len({g.id for g in c.targets}) == len(c.targets)
        assert (res.action == "ok") == (res.diagnostics == ())
        assert res.action in ("ok", "ignore-field", "coast-tv", "ignore-tv", "hold")


def test_a_tvs_lateral_position_and_size_pass_and_bad_ones_drop_the_tv():
    good = TargetObservation(1, 60.0, 20.0, 1, ey=2.9, length=14.6, width=2.5)
    res = MeasurementValidator().check(obs(targets=(good,)))
    assert res.obs.targets == (good,) and res.diagnostics == ()
    for field, value, code in (("ey", NAN, "nonfinite"), ("width", 0.0, "out-of-range"),
                               ("length", -1.0, "out-of-range"), ("length", INF, "nonfinite")):
        bad = dataclasses.replace(good, **{field: value})
        res = MeasurementValidator().check(obs(targets=(bad,)))
        assert res.obs.targets == ()
        assert (code, f"targets[1].{field}", "ignore-tv") in codes(res)
