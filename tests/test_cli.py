"""The command line and the run outputs (item 6)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from steerguard.analysis.metrics import SUMMARY_KEYS, rectangle_distance, summarize
from steerguard.cli import main
from steerguard.record import PLAN_COLUMNS, RunLog


def test_run_writes_the_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "paper", "--controller", "rti", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "intervention_start_s" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["scenario"] == "paper" and summary["controller"] == "rti"
    head = (out / "log.csv").read_text().splitlines()[0].split(",")
    for c in ["t", "s", "ey", "epsi", "vx", "vy", "r", "theta", "theta_dot", "tau_c", "tau_d",
              "delta", "tv0_s", "tv0_ey", "tv0_v"]:
        assert c in head
    plans = (out / "plans.csv").read_text().splitlines()
    assert plans[0].split(",") == PLAN_COLUMNS
    assert len(plans) - 1 == 60 * 11  # 60 solves, i = 0..10
    assert plans[11].split(",")[2] == ""  # u is empty at i = N
    log = RunLog.load(out)
    assert summarize(log) == summary  # metrics read only the log


def test_run_with_the_preset(tmp_path, capsys):
    """--controller rti-intent runs the rti kind with the preset's prediction and margin."""
    out = tmp_path / "run"
    assert main(["run", "paper", "--controller", "rti-intent", "--out", str(out)]) == 0
    assert "paper (rti-intent)" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    meta = json.loads((out / "meta.json").read_text())
    assert summary["controller"] == "rti-intent" and meta["controller_kind"] == "rti"
    assert meta["params"]["safety"]["margin"] == 0.35
    assert not summary["collision"] and summary["max_ey_m"] < 0.77  # stays further in lane


def test_no_assist_run(capsys):
    assert main(["run", "paper", "--no-assist"]) == 0
    out = capsys.readouterr().out
    assert "paper (none)" in out


def test_scenarios_lists_one_a_line(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) >= 7 and any(ln.startswith("paper ") for ln in lines)


def test_bad_inputs_exit_2(tmp_path, capsys):
    assert main(["run", "no-such-scenario"]) == 2
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert main(["plot", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 3
    # A usage error too: status 2 and one line (argparse's usage block is not printed).
    assert main(["run", "paper", "--controller", "pid"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--controller" in err


def test_help_for_each_command():
    for cmd in (["--help"], ["run", "--help"], ["scenarios", "--help"], ["plot", "--help"],
                ["demo", "--help"], ["bench", "--help"]):
        r = subprocess.run([sys.executable, "-m", "steerguard.cli", *cmd], capture_output=True,
                           text=True)
        assert r.returncode == 0 and "usage" in r.stdout


@pytest.mark.slow
def test_bench_sim_json(tmp_path):
    path = tmp_path / "sim.json"
    assert main(["bench", "sim", "--json", str(path), "--repeats", "3"]) == 0
    res = json.loads(path.read_text())
    # The JSON's shape only: tests never time things (the figure is the benchmark's).
    assert res["realtime_factor"] > 0 and res["sim_s"] == 12.0 and len(res["wall_s"]) == 3
    assert (res["target_realtime_factor"], res["target_speedup"]) == (500.0, 3.0)


def test_bench_sim_targets_name_the_scenario_they_belong_to():
    from pathlib import Path

    from steerguard.bench.sim import _targets
    from steerguard.scenario import load_scenario

    root = Path(__file__).parents[1]
    scene = load_scenario(root / "sweeps/commonroad-scenes/USA_US101-29_1_T-1.toml")
    assert _targets(scene)["target_realtime_factor"] == 100.0  # recorded traffic
    assert _targets(load_scenario("curved-road"))["target_realtime_factor"] is None
    assert _targets(load_scenario("paper"))["target_realtime_factor"] == 500.0



def test_bench_sim_c_controller_runs_the_generated_step_in_the_closed_loop(tmp_path):
    """``--controller c-rti``: the generated C step, built for the run, drives the paper
    case in the compiled loop with the torques of rti (within 1e-6 Nm)."""
    import numpy as np

    from steerguard.bench import sim as bench_sim
    from steerguard.control import codegen
    from steerguard.experiment import build_controller
    from steerguard.scenario import load_scenario
    from steerguard.sim.loop import simulate

    if codegen.find_compiler() is None:
        pytest.skip("no C compiler (set CC, or install cc, gcc or clang)")
    sc = load_scenario("paper")
    with bench_sim._controller(sc, "c-rti") as ctrl:
        assert ctrl.kind == "c-rti"
        log_c = simulate(sc, ctrl)
    ref = simulate(sc, build_controller(sc, "rti"))
    assert np.max(np.abs(log_c.tau_cmd - ref.tau_cmd)) < 1e-6

def test_rectangle_distance():
    import numpy as np

    def rect(cx, cy, h=0.0, L=4.0, W=2.0):
        from steerguard.analysis.metrics import _corners
        return _corners(np.array([cx]), np.array([cy]), np.array([h]), L, W)

    assert rectangle_distance(rect(0, 0), rect(10, 0))[0] == pytest.approx(6.0)
    assert rectangle_distance(rect(0, 0), rect(0, 3))[0] == pytest.approx(1.0)
    assert rectangle_distance(rect(0, 0), rect(3, 1))[0] == 0.0
    assert rectangle_distance(rect(0, 0), rect(5, 3))[0] == pytest.approx(np.hypot(1, 1))
    # turned: a 90-degree rectangle reaches 2 m sideways instead of 1
    assert rectangle_distance(rect(0, 0, np.pi / 2), rect(0, 4.5))[0] == pytest.approx(1.5)
