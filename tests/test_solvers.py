"""The solvers of :class:`TorqueMPC` beside ``rti`` and ``exact``: on the paper case's
states (constraints active part of the time) each one's first move agrees with IPOPT's
converged solution, and none falls back."""

from __future__ import annotations

import numpy as np
import pytest

from steerguard.bench.paper_case import paper_case_observations
from steerguard.control.mpc import SOLVERS, TorqueMPC
from steerguard.state import X


@pytest.fixture(scope="module")
def reference():
    observations, commands = paper_case_observations(TorqueMPC(solver="exact"))
    return observations, np.array([c.moves[0] for c in commands])


# Converged solvers agree with IPOPT to its tolerance; an RTI (one Gauss-Newton step) to
# the linearisation error, which the issue bounds at 1e-3 Nm.
TOLERANCE = {"rti": 1e-3, "rti-daqp": 1e-3, "rti-qrqp": 1e-3, "gn": 1e-6, "sqp": 1e-6,
             "rti-hpipm": 1e-3, "gn-hpipm": 1e-6, "fatrop": 1e-6}


@pytest.mark.parametrize("solver", [s for s in SOLVERS if s != "exact"])
def test_first_move_matches_the_converged_solution(reference, solver):
    observations, ref = reference
    mpc = TorqueMPC(solver=solver)
    for _ in range(2):  # a second run after reset() gives the same again
        mpc.reset()
        cmds = [mpc.step(o) for o in observations]
        assert {c.info.status for c in cmds} == {"ok"}
        u0 = np.array([c.moves[0] for c in cmds])
        assert np.max(np.abs(u0 - ref)) <= TOLERANCE[solver]
    assert np.min(ref) < -3.0  # the states include the intervention


def test_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="solver = 'hpipm'"):
        TorqueMPC(solver="hpipm")


def test_daqp_refuses_non_finite_parameters():
    """DAQP may answer NaN data with finite numbers: the solve fails instead (fallback)."""
    observations, _ = paper_case_observations(TorqueMPC(solver="rti"), duration=1.0)
    mpc = TorqueMPC(solver="rti-daqp")
    mpc.step(observations[0])
    o = observations[1]
    state = np.array(o.state, dtype=float)
    state[X.THETA] = np.nan  # reaches the solver only
    cmd = mpc.step(o.__class__(**{**o.__dict__, "state": state}))
    assert cmd.info.status.startswith("fallback")
    assert np.all(np.isfinite(cmd.moves))


@pytest.mark.parametrize("solver", ["rti-hpipm", "gn-hpipm", "fatrop"])
def test_stage_solvers_refuse_non_finite_parameters(solver):
    """A NaN in the state fails the stage-structured solve before HPIPM (fallback)."""
    observations, _ = paper_case_observations(TorqueMPC(solver="rti"), duration=1.0)
    mpc = TorqueMPC(solver=solver)
    mpc.step(observations[0])
    o = observations[1]
    state = np.array(o.state, dtype=float)
    state[X.THETA] = np.nan
    cmd = mpc.step(o.__class__(**{**o.__dict__, "state": state}))
    assert cmd.info.status == "fallback-shift"
    assert "non-finite parameter" in cmd.info.message
    assert np.all(np.isfinite(cmd.moves))


def test_a_failed_hpipm_solve_falls_back_quietly(capfd):
    """HPIPM stopped at its iteration limit: the solve fails (the shifted plan, then the
    ramp to zero), within the limits, and CasADi's dump of the QP does not reach the
    terminal."""
    from steerguard.control.stage import HPIPM_OPTIONS, StageRTI

    observations, _ = paper_case_observations(TorqueMPC(solver="rti"), duration=8.0)
    mpc = TorqueMPC(solver="rti-hpipm")
    good = [mpc.step(o) for o in observations[:20]]  # into the intervention
    assert {c.info.status for c in good} == {"ok"}
    capfd.readouterr()
    mpc._solver = StageRTI(mpc.ocp, hpipm={**HPIPM_OPTIONS, "iter_max": 1})
    cmds = [mpc.step(o) for o in observations[20:]]
    status = [c.info.status for c in cmds]
    assert status[0] == "fallback-shift" and status[-1] == "fallback-ramp"
    assert all(s.startswith("fallback") for s in status)
    for o, c in zip(observations[20:], cmds, strict=False):  # (13c), (13d) on every move
        moves = np.concatenate([[o.tau_applied], c.moves])
        assert np.all(np.abs(moves[1:]) <= mpc.mpc.tau_max)
        assert np.all(np.abs(np.diff(moves)) <= mpc.mpc.dtau_max * mpc.mpc.Ts + 1e-12)
    out, err = capfd.readouterr()
    assert "HpipmInterface" not in out + err and "Input 0" not in out + err


@pytest.mark.parametrize("block", [1, 3, 10])
def test_partial_condensing_solves_the_same_qp(reference, block):
    """Any shooting interval (1 step: plain multiple shooting; 10: one stage) gives the
    same RTI step as the condensed qpOASES one, to the interior point's tolerance."""
    from steerguard.control.stage import StageRTI

    observations, ref = reference
    rti = TorqueMPC(solver="rti")
    mpc = TorqueMPC(solver="rti-hpipm")
    mpc._solver = StageRTI(mpc.ocp, block=block)
    a = np.array([rti.step(o).moves[0] for o in observations])
    b = np.array([mpc.step(o).moves[0] for o in observations])
    assert np.max(np.abs(a - b)) <= 1e-5
    assert np.max(np.abs(b - ref)) <= 1e-3


def test_a_failed_fatrop_solve_falls_back():
    """fatrop stopped at its iteration limit: a fallback, not an exception."""
    from steerguard.control.stage import FATROP_OPTIONS, StageFatrop

    observations, _ = paper_case_observations(TorqueMPC(solver="rti"), duration=8.0)
    mpc = TorqueMPC(solver="fatrop")
    good = [mpc.step(o) for o in observations[:20]]
    assert {c.info.status for c in good} == {"ok"}
    mpc._solver = StageFatrop(mpc.ocp, fatrop={**FATROP_OPTIONS, "max_iter": 1})
    status = [mpc.step(o).info.status for o in observations[20:]]
    assert status[0] == "fallback-shift" and status[-1] == "fallback-ramp"


def test_stage_block_out_of_range_is_refused():
    from steerguard.control.stage import StageRTI

    with pytest.raises(ValueError, match=r"block = 0: expected an integer in 1..N = 10"):
        StageRTI(TorqueMPC(solver="rti").ocp, block=0)


@pytest.mark.parametrize("kind", ["rti-hpipm", "gn-hpipm", "fatrop"])
def test_stage_solvers_run_the_paper_case(kind):
    """The paper case in closed loop (the simulator, the driver, the monitor) with each
    registered stage-structured kind: every solve succeeds and the torque follows the
    ``rti`` run's to the RTI's linearisation error."""
    from steerguard.experiment.run import run_scenario
    from steerguard.scenario import load_scenario

    paper = load_scenario("paper")
    ref = run_scenario(paper, "rti")
    log = run_scenario(paper, kind)
    assert set(log.solve_status) == {"ok"}
    assert log.record is None or log.record.controller == kind
    assert np.max(np.abs(log.tau_cmd - ref.tau_cmd)) <= 1e-3
    assert np.min(ref.tau_cmd) < -2.0  # the intervention happened
