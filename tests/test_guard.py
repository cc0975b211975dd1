"""The safety monitor: limits that hold whatever the input, fade-out, driver override."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from steerguard.control.guard import MonitorCounters, SafetyMonitor
from steerguard.params import R171_OVERRIDE_TORQUE, MonitorParams, MPCParams

TOL = 1e-9  # Nm: float rounding only
NAN, INF = math.nan, math.inf


def ramp(m: SafetyMonitor, target: float, t0: float = 0.0, dt: float = 0.1,
         tau_d: float = 0.0, vx: float = 20.0, max_steps: int = 1000) -> float:
    """Step until the output reaches ``target``; return the time of the last step."""
    t = t0
    for _ in range(max_steps):
        if m.filter(t, target, tau_d, vx, True).torque == target:
            return t
        t += dt
    raise AssertionError("target not reached")


# --- parameters --------------------------------------------------------------------------


def test_defaults_are_the_ocp_limits():
    p, mpc = MonitorParams(), MPCParams()
    assert p.tau_max == mpc.tau_max == -mpc.tau_min
    assert p.rate_up == p.rate_down == mpc.dtau_max == -mpc.dtau_min
    assert p.window_delta == pytest.approx(max(p.rate_up, p.rate_down) * p.window)
    # 3.5 Nm: above the paper case's compliant driver (3.14 Nm, see MonitorParams)
    assert p.override_torque == 3.5 < R171_OVERRIDE_TORQUE


@pytest.mark.parametrize("field, value", [
    ("tau_max", 0.0), ("tau_max", 10.0), ("tau_max", NAN), ("rate_up", -1.0),
    ("rate_down", 0.0), ("window", 0.0), ("window_delta", INF), ("v_min", -1.0),
    ("override_torque", 0.0), ("override_torque", 9.5), ("release_torque", 3.5),
    ("release_torque", 0.0), ("release_time", -0.1), ("dt_max", 0.0),
])
def test_params_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=rf"MonitorParams\.{field} ="):
        MonitorParams(**{field: value})


# --- deterministic behaviour ---------------------------------------------------------------


def test_first_call_starts_from_zero_then_ramps_at_the_rate_limit():
    m = SafetyMonitor()
    outs = [m.filter(0.1 * k, 5.0, 0.0, 20.0, True) for k in range(12)]
    assert [o.torque for o in outs] == pytest.approx([0.5 * k for k in range(11)] + [5.0])
    assert outs[0].reason == "rate-limit" and outs[0].limited
    assert outs[-1].reason == "ok" and not outs[-1].limited
    assert m.counters.rate_limited == 10


def test_absolute_limit_clips_a_huge_request():
    m = SafetyMonitor()
    t = ramp(m, 5.0)
    o = m.filter(t + 0.1, 1e6, 0.0, 20.0, True)
    assert o.torque == 5.0 and o.reason == "abs-limit" and o.limited and not o.inactive
    assert m.counters.abs_clips == 1


def test_separate_up_and_down_rates():
    m = SafetyMonitor(MonitorParams(rate_up=2.0, rate_down=5.0, window_delta=1.25))
    up = [m.filter(0.1 * k, 5.0, 0.0, 20.0, True).torque for k in range(3)]
    assert up == pytest.approx([0.0, 0.2, 0.4])
    down = [m.filter(0.3, -5.0, 0.0, 20.0, True).torque]
    # 0.4 Nm to zero at 5 Nm/s takes 0.08 s; the remaining 0.02 s grows at 2 Nm/s.
    assert down == pytest.approx([-0.04])


def test_zero_crossing_uses_down_then_up_rate():
    m = SafetyMonitor()
    ramp(m, 0.2, dt=0.04)  # 0, 0.2
    o = m.filter(10.0, -5.0, 0.0, 20.0, True)  # long gap: credited dt_max = 0.1 s
    assert o.torque == pytest.approx(-(0.1 - 0.2 / 5.0) * 5.0)  # -0.3


def test_a_gap_in_time_credits_at_most_dt_max():
    m = SafetyMonitor(MonitorParams(dt_max=0.05))
    m.filter(0.0, 5.0, 0.0, 20.0, True)
    assert m.filter(100.0, 5.0, 0.0, 20.0, True).torque == pytest.approx(0.25)


def test_window_limits_sustained_slew_when_set_tighter_than_the_rate():
    m = SafetyMonitor(MonitorParams(window_delta=0.3))
    outs = [m.filter(0.05 * k, 5.0, 0.0, 20.0, True) for k in range(12)]
    torques = np.array([o.torque for o in outs])
    assert outs[7].reason == "window-limit" and outs[7].limited
    for k in range(len(outs)):
        for j in range(k):
            if 0.05 * (k - j) <= 0.25 - 1e-12:  # ramping away from zero
                assert abs(torques[k] - torques[j]) <= 0.3 + TOL
    assert m.counters.window_limited > 0


# VW MQB limits (opendbc's TestVolkswagenMqbSafety) at its 50 Hz HCA_01 rate.
MQB = MonitorParams(tau_max=3.0, rate_up=2.0, rate_down=5.0, window_delta=0.75,
                    override_torque=1.8, dt_max=0.02)


def test_window_never_slows_a_fade_to_zero():
    # window_delta 0.75 Nm < rate_down * window = 1.25 Nm: the window used to hold the fade
    # at 2.25 Nm for five frames (zero at 0.88 s); it must fall at rate_down, zero at 0.6 s.
    m = SafetyMonitor(MQB)
    t = ramp(m, 3.0, dt=0.02)
    outs = []
    for _ in range(32):
        t += 0.02
        outs.append(m.filter(t, 3.0, -1.81, 20.0, True))
    assert all(o.overridden for o in outs)
    assert [o.torque for o in outs] == pytest.approx([3.0 - 0.1 * (k + 1) for k in range(30)]
                                                     + [0.0, 0.0], abs=TOL)


@pytest.mark.parametrize("p, prev, dt, tau_d", [
    (MonitorParams(), 0.25, 0.1, 4.0), (MonitorParams(), -0.25, 0.1, -4.0),
    (MQB, 0.02, 0.02, 1.9), (MQB, -0.02, 0.02, -1.9),
])
def test_no_torque_against_a_pushing_driver_when_the_request_crosses_zero(p, prev, dt, tau_d):
    # Held along a driver who pushes beyond the allowance, the request flips against him:
    # judging the direction by the previous output alone let one frame of torque through.
    m = SafetyMonitor(p)
    t = ramp(m, prev, dt=dt)
    o = m.filter(t + dt, -math.copysign(5.0, prev), tau_d, 20.0, True)
    assert o.torque * tau_d >= 0.0 and o.overridden


def test_clock_fault_holds_the_output():
    m = SafetyMonitor()
    t = ramp(m, 2.0)
    for bad_t in (t, t - 1.0, NAN, INF, "noon", None):
        o = m.filter(bad_t, -5.0, 0.0, 20.0, False)
        assert o.torque == 2.0 and o.reason == "clock"
    assert m.counters.clock_faults == 6
    assert m.filter(t + 0.1, 2.0, 0.0, 20.0, True).torque == 2.0


@pytest.mark.parametrize("kwargs, reason", [
    (dict(requested=NAN), "bad-request"), (dict(requested=INF), "bad-request"),
    (dict(requested=-INF), "bad-request"), (dict(requested="x"), "bad-request"),
    (dict(requested=None), "bad-request"), (dict(tau_d=NAN), "bad-sensor"),
    (dict(vx=INF), "bad-sensor"), (dict(vx=None), "bad-sensor"),
    (dict(active=False), "inactive"), (dict(active=np.array([True, False])), "inactive"),
    (dict(vx=4.9), "low-speed"), (dict(vx=-20.0), "low-speed"),
])
def test_every_no_torque_cause_fades_at_the_down_rate(kwargs, reason):
    m = SafetyMonitor()
    t = ramp(m, -3.0)
    args = dict(requested=-3.0, tau_d=0.0, vx=20.0, active=True) | kwargs
    outs = [m.filter(t + 0.1 * (k + 1), **args) for k in range(8)]
    assert [o.torque for o in outs] == pytest.approx([-2.5, -2.0, -1.5, -1.0, -0.5, 0, 0, 0])
    assert all(o.reason == reason and o.inactive and not o.limited for o in outs)
    assert m.counters.bad_inputs == (8 if reason.startswith("bad") else 0)


def test_override_fades_stays_out_and_releases():
    p = MonitorParams()
    m = SafetyMonitor(p)
    t = ramp(m, -3.0)  # assistance pushes clockwise (negative)
    # The driver pushes counter-clockwise beyond the allowance: fade at the down rate.
    outs = []
    for _ in range(10):
        t += 0.1
        outs.append(m.filter(t, -3.0, 3.6, 20.0, True))
    assert [o.torque for o in outs] == pytest.approx([-2.5, -2, -1.5, -1, -.5, 0, 0, 0, 0, 0])
    assert all(o.overridden and o.reason == "override" for o in outs)
    # Still holding the wheel (above the release level, either sign): stays out.
    for tau_d in (1.5, -4.0, 1.0, NAN, 2.0):
        t += 0.1
        assert m.filter(t, -3.0, tau_d, 20.0, True).torque == 0.0
    # Lets go, but grips again before release_time: the timer restarts.
    for tau_d in (0.2, 0.2, 0.2, 1.2):
        t += 0.1
        assert m.filter(t, -3.0, tau_d, 20.0, True).torque == 0.0
    quiet = []
    for _ in range(8):
        t += 0.1
        quiet.append(m.filter(t, -3.0, 0.0, 20.0, True))
    # Released once quiet for 0.5 s (6th quiet sample), then ramps back at the up rate.
    assert [o.overridden for o in quiet] == [True] * 5 + [False] * 3
    assert [o.torque for o in quiet] == pytest.approx([0] * 5 + [-0.5, -1.0, -1.5])
    assert m.counters.overrides == 1
    # Held out from the latching step to the releasing step: 24 steps of 0.1 s.
    assert m.counters.override_s == pytest.approx(0.1 * (9 + 5 + 4 + 6))


def test_override_when_the_driver_already_steers_against_the_request():
    m = SafetyMonitor()
    outs = [m.filter(0.1 * k, 4.0, -3.6, 20.0, True) for k in range(5)]
    assert all(o.torque == 0.0 and o.overridden for o in outs[1:])


def test_an_idle_controllers_rounding_noise_is_no_assistance_to_override():
    # The RTI's idle output is -1.5e-33 Nm; a driver steering a tight curve with 4 Nm must
    # not latch an override against it (it delayed the intervention by up to 1 s).
    m = SafetyMonitor()
    outs = [m.filter(0.01 * k, -1.5e-33, 4.0, 20.0, True) for k in range(20)]
    assert not any(o.overridden for o in outs)
    o = m.filter(0.2, -1.0, 4.0, 20.0, True)  # a real request against him: latched
    assert o.overridden and o.torque == 0.0


def test_driver_torque_along_the_assistance_or_within_the_allowance_is_no_override():
    m = SafetyMonitor()
    t = ramp(m, 3.0)
    for k, tau_d in enumerate((8.0, -3.5, -1.0, 5.0)):
        o = m.filter(t + 0.1 * (k + 1), 3.0, tau_d, 20.0, True)
        assert o.torque == 3.0 and not o.overridden and o.reason == "ok"


def test_reset_forgets_everything():
    m = SafetyMonitor()
    t = ramp(m, 3.0)
    m.filter(t + 0.1, 3.0, -5.0, 20.0, True)
    assert m.overridden and m.last_output != 0.0
    m.reset()
    assert not m.overridden and m.last_output == 0.0 and m.counters == MonitorCounters()
    assert m.filter(0.0, 3.0, 0.0, 20.0, True).torque == 0.0  # time may start again


# --- properties ----------------------------------------------------------------------------

finite_req = st.floats(-8.0, 8.0)
wild = st.sampled_from([NAN, INF, -INF, 1e300, -1e300, 0.0])
requests = st.one_of(finite_req, finite_req, finite_req, wild)
dts = st.one_of(st.floats(1e-4, 0.3), st.floats(1e-4, 0.3),
                st.sampled_from([0.0, -0.05, 0.01, 0.1, NAN, 2.0]))
driver = st.one_of(st.floats(-10.0, 10.0), st.floats(-1.0, 1.0), st.just(NAN))
speeds = st.one_of(st.floats(0.0, 40.0), st.floats(5.0, 40.0), st.just(NAN))
actives = st.sampled_from([True, True, True, False])
steps = st.lists(st.tuples(dts, requests, driver, speeds, actives), min_size=1, max_size=120)
params = st.builds(
    MonitorParams,
    tau_max=st.floats(0.5, 9.0), rate_up=st.floats(0.5, 20.0), rate_down=st.floats(0.5, 20.0),
    window=st.floats(0.02, 0.6), window_delta=st.floats(0.05, 4.0),
    v_min=st.floats(0.0, 10.0), dt_max=st.floats(0.005, 0.3),
)


@settings(max_examples=300, deadline=None)
@given(p=params, seq=steps)
def test_output_never_breaks_a_limit(p, seq):
    m = SafetyMonitor(p)
    t_raw, t_acc, prev = 0.0, None, 0.0
    hist: list[tuple[float, float]] = []
    for dt, req, tau_d, vx, active in seq:
        t = NAN if math.isnan(dt) else t_raw + dt
        if not math.isnan(dt):
            t_raw = t
        out = m.filter(t, req, tau_d, vx, active).torque
        assert math.isfinite(out) and abs(out) <= p.tau_max
        if not math.isfinite(t) or (t_acc is not None and t <= t_acc):
            assert out == prev  # clock fault: held
            continue
        h = 0.0 if t_acc is None else min(t - t_acc, p.dt_max)
        assert abs(out - prev) <= max(p.rate_up, p.rate_down) * h + TOL
        if out * prev >= 0.0:  # same side of zero: magnitude rate limits
            assert abs(out) - abs(prev) <= p.rate_up * h + TOL
            assert abs(prev) - abs(out) <= p.rate_down * h + TOL
        else:  # crossed zero: down to zero, then up on the other side
            assert abs(prev) / p.rate_down + abs(out) / p.rate_up <= h + TOL
        for tj, oj in hist:
            if t - tj <= p.window - 1e-9:
                assert min(oj, 0.0) - p.window_delta - TOL <= out
                assert out <= max(oj, 0.0) + p.window_delta + TOL
        hist.append((t, out))
        t_acc, prev = t, out


fade_causes = st.sampled_from(["inactive", "low-speed", "bad-request", "bad-sensor"])


@settings(max_examples=300, deadline=None)
@given(p=params, warmup=steps, cause=fade_causes,
       fade=st.lists(st.tuples(st.floats(1e-3, 0.3), requests, speeds), max_size=40))
def test_no_torque_causes_fade_monotonically_at_the_rate_limit_to_zero(p, warmup, cause,
                                                                        fade):
    # Whatever the window: it limits moves away from zero, never the fade.
    m = SafetyMonitor(p)
    t = 0.0
    for dt, req, tau_d, vx, active in warmup:
        t += abs(dt) if math.isfinite(dt) else 0.01
        m.filter(t, req, tau_d, vx, active)
    prev = m.last_output

    def args(req, vx):
        # Only the cause under test; the other inputs valid (a bad request outranks it).
        req = req if math.isfinite(req) else 1.0
        a = dict(requested=req, tau_d=0.0, vx=vx if math.isfinite(vx) else 20.0, active=True)
        if cause == "inactive":
            a["active"] = False
        elif cause == "low-speed":
            a["vx"] = p.v_min * 0.5 - 0.1
        elif cause == "bad-request":
            a["requested"] = NAN
        else:
            a["tau_d"] = NAN
        return a

    tail = [(p.dt_max, 1.0, 20.0)] * (math.ceil(p.tau_max / (p.rate_down * p.dt_max)) + 2)
    for dt, req, vx in fade + tail:
        t += dt
        o = m.filter(t, **args(req, vx))
        assert o.inactive and o.reason == cause
        assert o.torque * prev >= 0.0  # never crosses zero
        step = abs(prev) - abs(o.torque)
        assert step == pytest.approx(min(abs(prev), p.rate_down * min(dt, p.dt_max)), abs=TOL)
        prev = o.torque
    assert prev == 0.0


@settings(max_examples=300, deadline=None)
@given(
    c=st.floats(0.5, 5.0), sign=st.sampled_from([1.0, -1.0]), dt=st.floats(0.005, 0.1),
    excess=st.floats(0.01, 6.0), n_push=st.integers(1, 30),
    holding=st.lists(st.tuples(st.floats(1.0, 9.0), st.sampled_from([1.0, -1.0]), requests),
                     max_size=30),
    quiet=st.lists(st.floats(-0.99, 0.99), min_size=1, max_size=80),
)
def test_resisting_driver_overrides_until_released(c, sign, dt, excess, n_push, holding,
                                                    quiet):
    p = MonitorParams()
    m = SafetyMonitor(p)
    c *= sign
    t = ramp(m, c, dt=dt)
    prev, h = c, min(dt, p.dt_max)
    # Push against the assistance beyond the allowance, then keep holding the wheel.
    pushes = [(-sign * (p.override_torque + excess), c)] * n_push
    held = [(mag * s, req) for mag, s, req in holding]
    for tau_d, req in pushes + held:
        t += dt
        o = m.filter(t, req, tau_d, 20.0, True)
        assert o.overridden and o.torque * prev >= 0.0
        assert abs(prev) - abs(o.torque) == pytest.approx(min(abs(prev), p.rate_down * h),
                                                          abs=TOL)
        prev = o.torque
    # Let go: zero while quiet for less than release_time, then the assistance may return.
    t_quiet = None
    for tau_d in quiet:
        t += dt
        t_quiet = t if t_quiet is None else t_quiet
        o = m.filter(t, c, tau_d, 20.0, True)
        if t - t_quiet < p.release_time:
            assert o.overridden and abs(o.torque) <= abs(prev)
        else:
            assert not o.overridden and abs(o.torque) >= abs(prev)
        prev = o.torque
    if t - t_quiet >= p.release_time + h and abs(prev) < abs(c):
        assert prev * c > 0.0  # ramping back up


# --- profiles and panda's options ----------------------------------------------------------


def test_profiles_and_their_errors():
    from steerguard.control.guard import MONITOR_PROFILES, monitor_profile

    assert monitor_profile("paper") == MonitorParams()
    q = monitor_profile("vw-mqb")
    assert (q.tau_max, q.rate_up, q.rate_down, q.window_delta) == (3.0, 2.0, 5.0, 0.75)
    assert q.override_torque == pytest.approx(q.tau_max / q.driver_factor + q.driver_allowance)
    assert set(MONITOR_PROFILES) == {"paper", "vw-mqb"}
    with pytest.raises(ValueError, match="monitor profile 'tesla': expected one of paper"):
        monitor_profile("tesla")
    with pytest.raises(ValueError, match=r"MonitorParams\.driver_samples ="):
        MonitorParams(driver_samples=2.5)


def test_frames_hold_between_and_credit_one_frame():
    from steerguard.control.guard import monitor_profile

    m = SafetyMonitor(monitor_profile("vw-mqb"))
    outs = [m.filter(0.01 * k, 3.0, 0.0, 20.0, True) for k in range(7)]
    assert [o.torque for o in outs] == pytest.approx([0, 0, 0.04, 0.04, 0.08, 0.08, 0.12])
    assert [o.reason for o in outs[1::2]] == ["frame-hold"] * 3
    # A late frame gets one frame of credit only; output on the 0.01 Nm grid.
    assert m.filter(1.0, 3.0, 0.0, 20.0, True).torque == pytest.approx(0.16)
    assert round(m.last_output * 100) == pytest.approx(m.last_output * 100, abs=1e-9)


def test_zero_at_once_when_inactive_without_fade():
    p = MonitorParams(fade_inactive=False, rt_latch=True)
    m = SafetyMonitor(p)
    t = ramp(m, 3.0)
    o = m.filter(t + 0.1, NAN, 0.0, 20.0, False)  # inactive outranks a bad request
    assert o.torque == 0.0 and o.reason == "bad-request"
    assert m.filter(t + 0.2, 3.0, 0.0, 20.0, True).torque == pytest.approx(0.5)


def test_driver_limit_shrinks_the_maximum_and_falls_at_the_down_rate():
    p = MonitorParams(driver_factor=3.0, driver_allowance=0.8, tau_max=3.0,
                      override_torque=9.0, window_delta=5.0, driver_samples=2)
    m = SafetyMonitor(p)
    t = ramp(m, 3.0)
    # Driver at -1.0 Nm: allowed 3 + (0.8 - 1.0) * 3 = 2.4 Nm, once both samples say so.
    o = m.filter(t + 0.1, 3.0, -1.0, 20.0, True)
    assert o.torque == pytest.approx(3.0) and o.reason == "ok"
    o = m.filter(t + 0.2, 3.0, -1.0, 20.0, True)
    assert o.torque == pytest.approx(2.5) and o.reason == "rate-limit"
    o = m.filter(t + 0.3, 3.0, -1.0, 20.0, True)
    assert o.torque == pytest.approx(2.4) and o.reason == "driver-limit" and o.limited
    # Driver along: no limit below tau_max.
    assert m.filter(t + 0.4, -3.0, -1.0, 20.0, True).torque == pytest.approx(1.9)


def test_motor_torque_check_keeps_the_command_near_the_measured_torque():
    p = MonitorParams(motor_max_error=0.5, driver_samples=1, window_delta=5.0)
    m = SafetyMonitor(p)
    outs = [m.filter(0.1 * k, 3.0, 0.0, 20.0, True, tau_motor=0.0).torque for k in range(4)]
    assert outs == pytest.approx([0.0, 0.5, 0.5, 0.5])  # the motor does not follow
    o = m.filter(0.4, 3.0, 0.0, 20.0, True, tau_motor=0.3)
    assert o.torque == pytest.approx(0.8) and o.reason == "motor-limit"
    o = m.filter(0.5, -3.0, 0.0, 20.0, True, tau_motor=NAN)  # no reading: the last one
    assert o.torque == pytest.approx(0.3)


def test_latched_reference_limits_like_the_panda():
    p = MonitorParams(rt_latch=True, window=0.25, window_delta=0.3, quantum=0.01)
    m = SafetyMonitor(p)
    outs = [m.filter(0.05 * k, 5.0, 0.0, 20.0, True).torque for k in range(12)]
    # Latched at 0 (t = 0), relatched at the first frame more than 0.25 s later (0.3 s).
    assert outs[:7] == pytest.approx([0, 0.25, 0.3, 0.3, 0.3, 0.3, 0.3])
    assert outs[7] == pytest.approx(0.55) and outs[8] == pytest.approx(0.6)


def test_torque_time_override_rule_latches_a_held_push_not_a_spike():
    """override_rule = "torque-time": a one-sided CUSUM of the opposing excess over
    override_torque latches at override_impulse (or at once at override_peak); a spike
    drains away (tests/test_override_rule.py has the rest)."""
    p = MonitorParams(override_rule="torque-time", override_impulse=0.6)
    m = SafetyMonitor(p)
    t = ramp(m, -4.0, dt=0.01)
    for _ in range(10):  # 6 Nm for 0.1 s: 0.25 Nm s of excess
        t += 0.01
        assert not m.filter(t, -4.0, 6.0, 20.0, True).overridden
    for _ in range(100):  # hands on, below the level: the CUSUM drains
        t += 0.01
        assert not m.filter(t, -4.0, 2.0, 20.0, True).overridden
    n = 0
    while not m.filter(t := t + 0.01, -4.0, 5.5, 20.0, True).overridden:
        n += 1  # 2 Nm of excess: 0.6 Nm s in 0.3 s
    assert n == pytest.approx(30, abs=1)
    m.reset()
    t = ramp(m, -4.0, dt=0.01)
    assert m.filter(t + 0.01, -4.0, p.override_peak, 20.0, True).overridden
