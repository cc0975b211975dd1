"""The torque-time override rule of the safety monitor and the recommended controller that
chooses between abort and finish (steerguard.control.robust)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from steerguard import registry
from steerguard.cli import main
from steerguard.control.constraints import finish_clear
from steerguard.control.guard import R171_OVERRIDE_TORQUE, MonitorParams, SafetyMonitor
from steerguard.params import IDMParams, SafetyParams, VehicleParams
from steerguard.state import TargetObservation

TT = MonitorParams(override_rule="torque-time", override_torque=3.5, override_impulse=0.6)
DT = 0.01


def _ramped(p: MonitorParams, c: float = -4.0) -> tuple[SafetyMonitor, float]:
    """A monitor whose output has ramped to ``c`` [Nm] with the driver's hands off."""
    m = SafetyMonitor(p)
    t = 0.0
    for _ in range(300):
        t += DT
        m.filter(t, c, 0.0, 20.0, True)
    assert m.last_output == pytest.approx(c)
    return m, t


def _push(m: SafetyMonitor, t: float, tau_d: float, seconds: float, c: float = -4.0):
    """Hold ``tau_d`` [Nm] for ``seconds``; the time [s] of the latch (None) and the end."""
    latched = None
    for _ in range(round(seconds / DT)):
        t += DT
        o = m.filter(t, c, tau_d, 20.0, True)
        if o.overridden and latched is None:
            latched = t
    return latched, t


def test_a_reflex_spike_latches_the_level_rule_but_not_the_torque_time_rule():
    """6 Nm against the assistance for 0.15 s (an arm's reflex): panda's level rule hands the
    wheel back at once; the torque-time rule (2.5 Nm excess x 0.15 s = 0.375 < 0.6 Nm s)
    keeps the assistance."""
    for p, latches in ((MonitorParams(), True), (TT, False)):
        m, t = _ramped(p)
        latched, t = _push(m, t, 6.0, 0.15)
        assert (latched is not None) == latches
        _, t = _push(m, t, 1.5, 1.0)  # he holds the wheel below the level: the CUSUM drains
        assert m.overridden == latches
        if not latches:
            assert m._effort == 0.0


@settings(max_examples=60, deadline=None)
@given(excess=st.floats(0.2, 5.0))
def test_an_insisting_driver_gets_his_way_within_impulse_over_excess(excess):
    """A driver who holds override_torque + d against the assistance latches the override
    within override_impulse / d (one step of slack), and the torque then fades at
    rate_down, never faster."""
    m, t0 = _ramped(TT)
    tau_d = TT.override_torque + excess
    latched, t = _push(m, t0, min(tau_d, R171_OVERRIDE_TORQUE - 1e-6), 4.0)
    assert latched is not None
    assert latched - t0 <= TT.override_impulse / excess + 2 * DT
    # after the latch the output faded at exactly rate_down per step
    m2, t2 = _ramped(TT)
    prev = m2.last_output
    for _ in range(400):
        t2 += DT
        o = m2.filter(t2, -4.0, min(tau_d, R171_OVERRIDE_TORQUE - 1e-6), 20.0, True)
        assert abs(prev) - abs(o.torque) <= TT.rate_down * DT + 1e-9
        prev = o.torque
    assert prev == 0.0


def test_the_r171_effort_latches_at_once():
    """Overriding never needs more than 50 N at the rim: override_peak latches at once."""
    m, t = _ramped(TT)
    latched, _ = _push(m, t, TT.override_peak, DT)
    assert latched is not None


def test_a_driver_steering_with_the_assistance_never_latches():
    m, t = _ramped(TT)
    latched, _ = _push(m, t, -8.0, 3.0)  # same sign as the -4 Nm command
    assert latched is None


@pytest.mark.parametrize("kw, what", [
    (dict(override_rule="sometimes"), "override_rule"),
    (dict(override_impulse=0.0), "override_impulse"),
    (dict(override_peak=9.5), "override_peak"),
    (dict(override_peak=3.0), "override_peak"),
])
def test_bad_override_settings_are_refused(kw, what):
    with pytest.raises(ValueError, match=f"MonitorParams.{what}"):
        MonitorParams(**kw)


def test_a_bad_override_rule_in_a_scenario_exits_2(tmp_path, capsys):
    import steerguard.scenario.library as lib

    f = tmp_path / "bad.toml"
    paper = (Path(lib.__file__).parent / "library" / "paper.toml").read_text()
    f.write_text(paper + '\n[monitor]\noverride_rule = "often"\n')
    assert main(["run", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "monitor" in err[0] and "override_rule" in err[0]


def _tv(s: float, v: float, lane: int = 1) -> TargetObservation:
    return TargetObservation(id=0, s=s, v=v, lane=lane)


@pytest.mark.parametrize("tv, clear", [
    ((), True),                                # nobody in the lane
    ((_tv(-60.0, 11.0),), True),               # far behind at about the EV's speed
    ((_tv(-12.0, 22.0),), False),              # close behind and fast: its box reaches the EV
    ((_tv(-25.0, 20.0),), False),              # it could follow only braking hard
    ((_tv(-12.0, 22.0, lane=-1),), True),      # in the other lane
])
def test_finish_clear(tv, clear):
    got = finish_clear(0.0, 11.0, tv, 1, 30, 0.1, VehicleParams(), SafetyParams(),
                       IDMParams(), max_brake=2.0)
    assert got is clear


def test_finish_clear_with_any_braking_accepts_a_tv_that_can_follow():
    tv = (_tv(-25.0, 20.0),)
    assert finish_clear(0.0, 11.0, tv, 1, 30, 0.1, VehicleParams(), SafetyParams(),
                        IDMParams())


def test_rti_robust_is_recommended_and_the_default_of_run(tmp_path, capsys):
    assert registry.RECOMMENDED == "rti-robust"
    out = tmp_path / "run"
    assert main(["run", "paper", "--out", str(out)]) == 0
    assert "paper (rti-robust)" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    meta = json.loads((out / "meta.json").read_text())
    assert summary["controller"] == "rti-robust" and meta["controller_kind"] == "rti-branch"
    assert meta["params"]["monitor"]["override_rule"] == "torque-time"
    assert not summary["collision"] and not summary["box_entry"]
    assert summary["limit_violations"] == 0 and summary["max_ey_m"] < 0.77


def test_the_held_prediction_keeps_the_largest_recent_driver_torque():
    from steerguard.control.intent import IntentEstimator
    from steerguard.control.robust import HoldingAdaptation
    from steerguard.params import SteeringParams
    from steerguard.state import NX, Observation

    a = HoldingAdaptation(intent=IntentEstimator(), hold_time=1.0)
    a.reset(SteeringParams())
    peaks = []
    for k in range(300):  # the driver's intent ramps up to 0.3 rad, then back to 0
        t = k * 0.01
        th = 0.3 * math.sin(math.pi * min(t, 2.0) / 2.0)
        a.observe(t, th, 0.0, 0.0)
        if k % 20 == 0:
            obs = Observation(t=t, state=np.zeros(NX))
            _, w = a.model(obs, 0.0, 10, 0.1)
            peaks.append((t, float(w[0])))
    w_at_1 = dict(peaks)[1.0]
    assert w_at_1 > 1.0
    assert all(w >= w_at_1 - 1e-9 for t, w in peaks if 1.0 <= t <= 2.0)


def _partial_case():
    """A two-point driver who yields in proportion to the felt torque: draw 302 of
    sweeps/driver-models.toml's grid with the tuning seed 1301 (EV 10.6 m/s, the TV 35 m
    behind at 18.1 m/s, lane change 5.4 s from 2.2 s)."""
    import dataclasses

    from steerguard.scenario.schema import scenario_from_dict
    from steerguard.scenario.sweepfile import read_sweep

    path = Path(__file__).parents[1] / "sweeps" / "driver-models.toml"
    sw = dataclasses.replace(read_sweep(path), seed=1301)
    case = sw.case(302)
    assert case.values["driver.model"] == "two-point"
    assert case.values["driver.reaction"] == "partial"
    return scenario_from_dict(case.scenario, "x")


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_the_held_abort_keeps_a_partial_driver_out_where_the_line_bound_does_not():
    from steerguard.analysis.classes import is_unsafe
    from steerguard.analysis.metrics import summarize
    from steerguard.experiment import build_controller, run_scenario, with_preset

    sc, kind = with_preset(_partial_case(), "rti-robust")
    runs = {}
    for hold in (True, False):
        ctrl = build_controller(sc, kind)
        ctrl.controller.hold = hold
        runs[hold] = (summarize(run_scenario(sc, kind, controller=ctrl, name="x")),
                      ctrl.controller.held_solves)
    (held, n_held), (line, n_line) = runs[True], runs[False]
    assert is_unsafe(summarize(run_scenario(sc, "none")))  # he needs help
    assert is_unsafe(line) and n_line == 0  # the least torque at the line: he gets in
    assert not is_unsafe(held) and n_held > 0  # held at the centre: he stays out
    assert held["limit_violations"] == 0 and held["min_ey_m"] > -0.77  # not across his lane


def test_the_hold_ends_when_the_driver_steers_back_himself_the_paper_case_unchanged():
    from steerguard.experiment import build_controller, run_scenario, with_preset
    from steerguard.scenario.library import load_scenario

    sc, kind = with_preset(load_scenario("paper"), "rti-robust")  # the compliant driver
    out = {}
    for hold in (True, False):
        ctrl = build_controller(sc, kind)
        ctrl.controller.hold = hold
        log = run_scenario(sc, kind, controller=ctrl, name="x")
        out[hold] = (np.asarray(log.column("tau_c")), ctrl.controller.held_solves)
    assert 0 < out[True][1] <= 5  # held for a few solves, until he steered back
    np.testing.assert_allclose(out[True][0], out[False][0], rtol=0, atol=1e-9)  # unchanged


def test_a_bad_hold_abort_is_refused():
    from steerguard.control.robust import rti_branch

    with pytest.raises(ValueError, match="hold_abort"):
        rti_branch(hold_abort=-1.0)
