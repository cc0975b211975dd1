"""Bad input and hostile output folders: every one a clean refusal (exit 2, one line),
nothing lost, nothing written where it should not be. One test (or one parametrized
family) per defect of the bad-input campaign, numbered as in
docs/results/robustness-inputs.md."""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from steerguard.cli import main

_TEMPLATE = (Path(__file__).parent / "data" / "paper_template.toml").read_text()
# The paper case with the lane change's and the TV's values of the paper filled in.
PAPER = _TEMPLATE.replace("{drv}", "5.0").replace("{gap}", "-48.2")


def scenario(tmp_path: Path, extra: str = "", duration: float = 12.0, speed: float = 10.6,
             name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(PAPER.format(duration=duration, speed=speed) + extra)
    return p


def refused(capsys, argv, *words) -> str:
    """Run the CLI: exit status 2 and one line on stderr naming ``words``."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("steerguard"), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def small_sweep(tmp_path: Path, samples: int = 3, name: str = "sw",
                duration: float = 4.0) -> Path:
    base = scenario(tmp_path, duration=duration, name=f"{name}-base.toml")
    p = tmp_path / f"{name}.toml"
    p.write_text(f'name = "{name}"\nbase = "{base.name}"\ncontrollers = ["rti"]\n'
                 f'samples = {samples}\nseed = 1\n[random]\n"ego.speed" = [9.0, 12.0]\n')
    return p


# --- 1: two sweeps into one folder at once --------------------------------------------------


def _sweep_cmd(sweep: Path, out: Path, workers: int = 1) -> list[str]:
    return [sys.executable, "-m", "steerguard.cli", "sweep", str(sweep), "--out", str(out),
            "--workers", str(workers), "--quiet"]


def _locked(folder: Path) -> bool:
    import fcntl

    lock = folder / ".lock"
    if not lock.exists():
        return False
    fd = os.open(lock, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


@pytest.mark.slow
def test_1_two_sweeps_at_once_one_runs_the_other_is_refused(tmp_path):
    # The first sweep is stopped (SIGSTOP) as soon as it holds the folder and resumed once
    # the second has been refused: the second always finds it running, however fast the
    # machine (no race on the sweep's duration).
    sw, out = small_sweep(tmp_path, samples=30, duration=12.0), tmp_path / "out"
    a = subprocess.Popen(_sweep_cmd(sw, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    stopped = False
    try:
        for _ in range(1200):  # until the first sweep holds the folder
            if _locked(out) or a.poll() is not None:
                break
            time.sleep(0.005)
        assert a.poll() is None, a.communicate()
        os.kill(a.pid, signal.SIGSTOP)
        stopped = True
        assert _locked(out)
        b = subprocess.run(_sweep_cmd(sw, out), capture_output=True, text=True, timeout=120)
    finally:
        if stopped:
            os.kill(a.pid, signal.SIGCONT)
        out_a, err_a = a.communicate(timeout=300)
    assert b.returncode == 2 and "another sweep" in b.stderr
    assert len(b.stderr.strip().splitlines()) == 1
    assert a.returncode == 0, err_a
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].startswith("case,controller") and len(lines) == 1 + 60
    assert sum(ln.startswith("case,") for ln in lines) == 1  # one header
    keys = [tuple(ln.split(",")[:2]) for ln in lines[1:]]
    assert len(set(keys)) == len(keys) == 60  # no duplicated row


def test_1_a_held_lock_refuses_the_second_sweep(tmp_path, capsys):
    from steerguard.record.files import FolderLock

    sw, out = small_sweep(tmp_path, samples=1), tmp_path / "out"
    out.mkdir()
    with FolderLock(out):
        refused(capsys, ["sweep", sw, "--out", out, "--workers", "1", "--quiet"],
                "another sweep")
    assert not (out / "results.csv").exists()


# --- 2: transient I/O errors are retried, never stored as results ---------------------------


def test_2_a_run_that_failed_to_write_is_retried_on_resume(tmp_path, monkeypatch):
    from steerguard.experiment.sweep import run_sweep
    from steerguard.record.log import RunLog
    from steerguard.scenario.sweepfile import read_sweep

    sw = read_sweep(small_sweep(tmp_path, samples=2, duration=1.0))
    out = tmp_path / "out"
    save = RunLog.save
    calls = {"n": 0}

    def flaky(self, folder):
        calls["n"] += 1
        if calls["n"] <= 2:
            raise OSError(errno.EIO, "Input/output error", str(folder))
        return save(self, folder)

    monkeypatch.setattr(RunLog, "save", flaky)
    r1 = run_sweep(sw, out, workers=1, keep_logs=True, progress=False)
    assert (r1.ran, r1.retry, r1.remaining) == (2, 2, 2)
    assert "OSError" in r1.retry_error
    rows = (out / "results.csv").read_text().splitlines()[1:]
    assert len(rows) == 2 and not any("OSError" in r for r in rows)
    monkeypatch.setattr(RunLog, "save", save)
    r2 = run_sweep(sw, out, workers=1, keep_logs=True, progress=False)
    assert (r2.ran, r2.skipped, r2.retry, r2.remaining) == (2, 2, 0, 0)
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 4


def test_2_cli_exits_2_while_runs_remain_to_retry(tmp_path, monkeypatch, capsys):
    from steerguard.record.log import RunLog

    def broken(self, folder):
        raise OSError(errno.ENOSPC, "No space left on device", str(folder))

    monkeypatch.setattr(RunLog, "save", broken)
    sw = small_sweep(tmp_path, samples=1, duration=1.0)
    refused(capsys, ["sweep", sw, "--out", tmp_path / "o", "--keep-logs", "--workers", "1",
                     "--quiet"], "2 runs failed", "again to retry")


def test_2_a_logs_path_that_is_a_file_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "logs").touch()
    sw = small_sweep(tmp_path, samples=1, duration=1.0)
    refused(capsys, ["sweep", sw, "--out", out, "--keep-logs", "--workers", "1", "--quiet"],
            "logs", "not a folder")
    assert not (out / "results.csv").exists()


# --- 3: a results.csv the sweep did not write -----------------------------------------------


def test_3_results_without_sweep_json_are_not_adopted(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "results.csv").write_text("case,controller,ego.speed,error\n0,rti,10.0,\n")
    sw = small_sweep(tmp_path, samples=1, duration=1.0)
    refused(capsys, ["sweep", sw, "--out", out, "--workers", "1", "--quiet"],
            "results.csv", "no sweep.json")
    assert (out / "results.csv").read_text().count("\n") == 2  # untouched


def test_3_results_with_a_foreign_header_are_refused(tmp_path, capsys):
    from steerguard.experiment.sweep import run_sweep
    from steerguard.scenario.sweepfile import read_sweep

    sw = small_sweep(tmp_path, samples=1, duration=1.0)
    out = tmp_path / "o"
    run_sweep(read_sweep(sw), out, workers=1, progress=False, limit=0)  # writes sweep.json
    (out / "results.csv").write_text("a,b,c\n1,2,3\n")
    refused(capsys, ["sweep", sw, "--out", out, "--workers", "1", "--quiet"],
            "results.csv", "expected case, controller")
    assert (out / "results.csv").read_text() == "a,b,c\n1,2,3\n"


# --- 4: run --out never mixes two runs ------------------------------------------------------


def test_4_an_existing_out_is_refused_and_force_replaces_it_whole(tmp_path, capsys):
    sc, out = scenario(tmp_path, duration=1.0), tmp_path / "run"
    out.mkdir()
    (out / "stale.txt").write_text("of an earlier run")
    refused(capsys, ["run", sc, "--out", out], "exists", "--force")
    assert sorted(p.name for p in out.iterdir()) == ["stale.txt"]
    assert main(["run", str(sc), "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["log.csv", "meta.json", "plans.csv",
                                                     "summary.json"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".run.")]
    empty = tmp_path / "empty"
    empty.mkdir()  # a folder made for the run beforehand is fine
    assert main(["run", str(sc), "--out", str(empty)]) == 0
    assert (empty / "summary.json").is_file()


def test_4_a_run_killed_mid_write_leaves_the_target_as_it_was(tmp_path, monkeypatch):
    import steerguard.analysis.metrics as metrics

    sc, out = scenario(tmp_path, duration=1.0), tmp_path / "run"
    assert main(["run", str(sc), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def killed(log, folder):
        raise KeyboardInterrupt  # stands for the process dying between two files

    monkeypatch.setattr(metrics, "write_summary", killed)
    with pytest.raises(KeyboardInterrupt):
        main(["run", str(scenario(tmp_path, duration=2.0, name="t.toml")), "--out", str(out),
              "--force"])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".run.")]


# --- 5: no write through a planted link -----------------------------------------------------


def test_5_a_link_at_a_temporary_name_is_never_written_through(tmp_path):
    from steerguard.record.log import write_atomic

    victim = tmp_path / "victim"
    victim.write_text("keep")
    d = tmp_path / "d"
    d.mkdir()
    (d / "summary.json.tmp").symlink_to(victim)
    write_atomic(d / "summary.json", "{}\n")
    assert victim.read_text() == "keep"
    assert (d / "summary.json").read_text() == "{}\n"


@pytest.mark.slow
def test_5_plot_does_not_write_through_a_figure_link(tmp_path):
    sc, out = scenario(tmp_path, duration=1.0), tmp_path / "run"
    assert main(["run", str(sc), "--out", str(out)]) == 0
    victim = tmp_path / "victim"
    victim.write_text("keep")
    (out / "lateral.png").symlink_to(victim)
    assert main(["plot", str(out)]) == 0
    assert victim.read_text() == "keep"
    assert not (out / "lateral.png").is_symlink()
    assert (out / "lateral.png").read_bytes()[:4] == b"\x89PNG"


def test_5_sweep_does_not_append_through_a_results_link(tmp_path, capsys):
    from steerguard.experiment.sweep import run_sweep
    from steerguard.scenario.sweepfile import read_sweep

    sw = small_sweep(tmp_path, samples=1, duration=1.0)
    out = tmp_path / "o"
    run_sweep(read_sweep(sw), out, workers=1, progress=False, limit=0)
    victim = tmp_path / "victim"
    victim.write_text("keep")
    (out / "results.csv").unlink(missing_ok=True)
    (out / "results.csv").symlink_to(victim)
    refused(capsys, ["sweep", sw, "--out", out, "--workers", "1", "--quiet"],
            "not a regular file")
    assert victim.read_text() == "keep"


# --- 6, 7, 8: tracebacks, hangs and nonsense become one-line refusals -----------------------

BAD_SCENARIO_KEYS = [
    # 6: values the schema accepted that crashed the simulator
    ("duration_1e9", "", dict(duration=1e9), "duration"),
    ("speed_1e-6", "", dict(speed=1e-6), "ego.speed"),
    ("Ts_1e-9", "[mpc]\nTs = 1e-9\n", {}, "mpc.Ts"),
    ("dt_0.03", "[plant]\ndt = 0.03\n", {}, "mpc.Ts"),
    ("N_2**40", f"[mpc]\nN = {2 ** 40}\n", {}, "mpc.N"),
    ("m_1e-300", "[vehicle]\nm = 1e-300\n", {}, "vehicle.m"),
    # 7: values that hung
    ("duration_1e6", "", dict(duration=1e6), "duration"),
    ("lane_width_1e-6", "[road]\nlane_width = 1e-6\n", {}, "road.lane_width"),
    ("N_100000", "[mpc]\nN = 100000\n", {}, "mpc.N"),
    ("dt_1e-5", "[plant]\ndt = 1e-5\n", {}, "plant.dt"),
    # 8: nonsense that ran with exit 0
    ("speed_200", "", dict(speed=200.0), "ego.speed"),
    ("speed_1e6", "", dict(speed=1e6), "ego.speed"),
    ("duration_1e-9", "", dict(duration=1e-9), "duration"),
    ("Ts_100", "[mpc]\nTs = 100.0\nT_mpc = 200.0\n", {}, "mpc.Ts"),
    ("gap_1e300", "[[targets]]\nlane = 1\ngap = 1e300\nspeed = 20.0\n", {}, "gap"),
    ("M_1e300", "[mpc]\nM = 1e300\n", {}, "mpc.M"),
]


@pytest.mark.parametrize("label, extra, kw, key", BAD_SCENARIO_KEYS,
                         ids=[b[0] for b in BAD_SCENARIO_KEYS])
def test_6_7_8_physical_ranges_refuse_with_file_key_value_and_range(tmp_path, capsys, label,
                                                                    extra, kw, key):
    p = scenario(tmp_path, extra, **kw)
    line = refused(capsys, ["run", p], p.name, key, "expected")
    assert "(" in line  # the reason of the range


def test_6_7_8_driver_duration_1e9_is_refused(tmp_path, capsys):
    p = tmp_path / "d.toml"
    p.write_text(PAPER.format(duration=12.0, speed=10.6).replace("duration = 5.0",
                                                                  "duration = 1e9"))
    refused(capsys, ["run", p], "driver.duration", "0.5 to 60 s")


@pytest.mark.parametrize("content", [
    b"\xff\xfe\x00n\x00a\x00m\x00e",  # UTF-16
    b'name = "caf\xe9"\n',  # Latin-1
    b"x = " + b"[" * 3000 + b"]" * 3000,
    b"x = " + b"{a = " * 3000 + b"1" + b"}" * 3000,
    b"x = " + b"[" * 9 + b"]" * 9,
])
def test_6_unreadable_files_are_refused(tmp_path, capsys, content):
    p = tmp_path / "bad.toml"
    p.write_bytes(content)
    refused(capsys, ["run", p], "bad.toml")
    refused(capsys, ["sweep", p, "--out", tmp_path / "o"], "bad.toml")


def test_6_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    refused(capsys, ["run", scenario(tmp_path, duration=1.0), "--out", f], "file")
    refused(capsys, ["sweep", small_sweep(tmp_path, samples=1), "--out", f, "--quiet"],
            "file")
    assert f.read_text() == "x"


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EACCES, errno.EROFS])
def test_6_a_full_or_read_only_disk_is_a_one_line_error(tmp_path, capsys, monkeypatch, err):
    import steerguard.record.files as files

    def fail(path, write):
        raise OSError(err, os.strerror(err), str(path))

    monkeypatch.setattr(files, "replace_with", fail)
    line = refused(capsys, ["run", scenario(tmp_path, duration=1.0), "--out",
                            tmp_path / "o"], os.strerror(err))
    assert "Traceback" not in line
    assert not (tmp_path / "o").exists()


def test_6_sweep_into_a_read_only_folder_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import steerguard.experiment.sweep as sweep

    def fail(path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(sweep, "open_append", fail)
    refused(capsys, ["sweep", small_sweep(tmp_path, samples=1), "--out", tmp_path / "o",
                     "--quiet"], "Permission denied")


@pytest.mark.parametrize("opts, words", [
    (["--controller", "pid"], ["--controller", "pid"]),
    (["--timeout", "0"], ["--timeout"]),
    (["--timeout", "nan"], ["--timeout"]),
    (["--timeout", "-1"], ["--timeout"]),
    (["--duration", "nan"], ["--duration"]),
    (["--duration", "-5"], ["--duration"]),
])
def test_6_8_can_node_options_are_checked(capsys, opts, words):
    refused(capsys, ["can-node", *opts], *words)


@pytest.mark.parametrize("argv, words", [
    (["run", "paper", "--out", ""], ["--out"]),
    (["sweep", "sweeps/robustness.toml", "--out", ""], ["--out"]),
    (["run", "paper", "--controller", "pid"], ["--controller"]),
    (["bogus"], ["bogus"]),
    (["run"], ["SCENARIO"]),
])
def test_8_usage_errors_are_one_line(capsys, argv, words):
    refused(capsys, argv, *words)


def test_7_sweep_sample_counts_beyond_the_limit_are_refused_at_once(tmp_path, capsys):
    from steerguard.scenario.sweepfile import MAX_CASES

    p = small_sweep(tmp_path)
    p.write_text(p.read_text().replace("samples = 3", "samples = 1000000000"))
    refused(capsys, ["sweep", p, "--out", tmp_path / "o"], "samples", str(MAX_CASES))


def test_7_a_grid_duration_of_1e5_is_refused(tmp_path, capsys):
    p = small_sweep(tmp_path)
    p.write_text(p.read_text() + '[grid]\n"duration" = [4.0, 1e5]\n')
    refused(capsys, ["sweep", p, "--out", tmp_path / "o"], "duration", "600 s")
    assert not (tmp_path / "o" / "results.csv").exists()


def test_7_sweep_cases_are_validated_lazily(tmp_path):
    from steerguard.scenario.sweepfile import read_sweep

    sw = read_sweep(small_sweep(tmp_path, samples=50000))
    made = []
    it = sw.iter_cases(skip=lambda i: i % 2 == 0)
    for c in it:
        made.append(c.case)
        if len(made) == 3:
            break
    assert made == [1, 3, 5]


def test_8_a_summary_is_strict_json(tmp_path):
    from steerguard.analysis.metrics import _finite_or_none

    d = {"a": math.inf, "b": [1.0, math.nan], "c": {"d": -math.inf}, "e": 2}
    assert json.loads(json.dumps(_finite_or_none(d), allow_nan=False)) == {
        "a": None, "b": [1.0, None], "c": {"d": None}, "e": 2}


def test_every_shipped_scenario_and_sweep_still_loads():
    from steerguard.scenario import library_names, load_scenario
    from steerguard.scenario.sweepfile import read_sweep

    for n in library_names():
        load_scenario(n)
    for f in sorted(Path(__file__).parents[1].glob("sweeps/*.toml")):
        assert read_sweep(f).n_cases >= 1


# --- 9: a killed sweep takes its workers down -----------------------------------------------


@pytest.mark.slow
def test_9_kill_9_of_a_two_worker_sweep_leaves_no_worker(tmp_path):
    psutil = pytest.importorskip("psutil", reason="psutil comes with dask: pip install "
                                                  "'steerguard[dask]'")
    sw, out = small_sweep(tmp_path, samples=40, duration=12.0), tmp_path / "out"
    p = subprocess.Popen(_sweep_cmd(sw, out, workers=2), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    parent = psutil.Process(p.pid)
    workers = []
    for _ in range(600):  # until both workers run
        workers = parent.children(recursive=True)
        if len(workers) >= 2:
            break
        time.sleep(0.05)
    assert len(workers) >= 2
    time.sleep(1.0)  # busy in their first runs
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    _, alive = psutil.wait_procs(workers, timeout=5.0)
    assert not [w for w in alive if w.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.slow
def test_9_resume_after_kill_equals_an_uninterrupted_run(tmp_path):
    from steerguard.analysis.classes import read_results

    sw = small_sweep(tmp_path, samples=6, duration=4.0)
    ref, out = tmp_path / "ref", tmp_path / "out"
    subprocess.run(_sweep_cmd(sw, ref), check=True, timeout=600)
    p = subprocess.Popen(_sweep_cmd(sw, out), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    for _ in range(1200):  # until some rows are written
        f = out / "results.csv"
        if f.exists() and f.read_text().count("\n") >= 3:
            break
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    assert subprocess.run(_sweep_cmd(sw, out), timeout=600).returncode == 0

    def rows(folder):
        timing = ("wall", "solve", "_ms", "realtime")
        return sorted(({k: v for k, v in r.items() if not any(s in k for s in timing)}
                       for r in read_results(folder / "results.csv")),
                      key=lambda r: (r["case"], r["controller"]))

    a, b = rows(ref), rows(out)
    assert len(a) == len(b) == 12
    assert a == b


# --- 11: the public controllers guard themselves or say they need the monitor ---------------


def _obs(t, state, targets=()):
    from steerguard.state import Observation

    return Observation(t, state, 0.0, 0.0, targets, True, 0.0)


def test_11_a_guarded_controller_survives_corrupted_observations():
    from steerguard.control import make_controller
    from steerguard.state import NX, TargetObservation

    ctrl = make_controller("rti", guarded=True)
    ctrl.reset()
    good = np.zeros(NX)
    good[0] = 10.6
    tv = (TargetObservation(1, -30.0, 20.0, 1),)
    lane_change = good.copy()
    lane_change[4], lane_change[6] = 0.8, 1.0
    bad = [np.full(NX, math.nan), np.full(NX, math.inf), None, np.zeros(3), "x",
           np.array([10.6, 0, 0, 0, math.nan, 0, 0, 0])]
    moves, t = [], 0.0
    for k in range(40):
        state = lane_change if k < 20 else bad[k % len(bad)]
        cmd = ctrl.step(_obs(t, state, tv if k % 3 else None))
        assert np.all(np.isfinite(cmd.moves))
        moves += list(cmd.moves)
        t += 0.2
    u = np.array(moves)
    assert np.abs(u).max() <= 5.0 + 1e-9
    assert np.abs(np.diff(u)).max() <= 5.0 * 0.1 + 1e-9  # let go at the rate limit


def test_11_the_bare_controller_is_typed_and_documented_as_unguarded():
    import typing

    from steerguard.control import TorqueMPC, UnguardedController, make_controller
    from steerguard.control.angle_mpc import AngleMPC

    hints = typing.get_type_hints(make_controller)
    assert "UnguardedController" in str(hints["return"])
    assert UnguardedController.__supertype__.__name__ == "Controller"
    for cls in (TorqueMPC, AngleMPC):
        assert "Unguarded" in cls.__doc__ and "safety monitor" in cls.__doc__
    assert "guarded=True" in make_controller.__doc__


# --- 12: CAN identifier format and flood ----------------------------------------------------


def test_12_a_29_bit_frame_with_a_sensor_id_is_not_that_message():
    can = pytest.importorskip("can", reason="python-can not installed: pip install "
                                            "'steerguard[can]'")
    pytest.importorskip("cantools", reason="pip install 'steerguard[can]'")
    from steerguard.adapters.can import CanCodec, E2EReceiver

    codec = CanCodec()
    rx = E2EReceiver(codec)
    f = codec.encode("SG_Steering", {"WheelAngle": 0.1, "WheelRate": 0.0,
                                     "DriverTorque": 0.0, "AssistEnabled": 1}, 1)
    ext = can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=True)
    assert rx.check(ext, 0.0) is None and rx.ignored == 1
    assert rx.check(f, 0.01) is not None


def test_12_poll_does_bounded_work_under_a_flood():
    can = pytest.importorskip("can", reason="python-can not installed: pip install "
                                            "'steerguard[can]'")
    pytest.importorskip("cantools", reason="pip install 'steerguard[can]'")
    from steerguard.adapters.can import CanNode
    from steerguard.control import NullController

    a = can.Bus(interface="virtual", channel="flood-test")
    b = can.Bus(interface="virtual", channel="flood-test")
    try:
        node = CanNode(b, NullController())
        junk = can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)
        for _ in range(5000):
            a.send(junk)
        assert node.poll(0.0) == 800
        st = node.step(0.1)  # the tick still comes, after bounded work
        assert st is not None
    finally:
        a.shutdown()
        b.shutdown()


# --- 13: a failed solve prints nothing -------------------------------------------------------


@pytest.mark.slow
def test_13_failed_solves_keep_casadi_off_stderr(tmp_path, capfd):
    p = scenario(tmp_path, "[mpc]\nM = 1e8\nQ = 1e6\nR = 0.0\n", duration=6.0)
    assert main(["run", str(p)]) == 0
    out, err = capfd.readouterr()
    fallbacks = [ln for ln in out.splitlines() if ln.strip().startswith("fallbacks")]
    assert fallbacks and int(fallbacks[0].split()[-1]) > 0  # solves did fail
    assert err == ""
    assert main(["--verbose", "run", str(p)]) == 0
    assert "Input 0" in capfd.readouterr().err  # the dump, only when asked for


# --- the sister issue on CommonRoad scenes: speed range and a diverged state ----------------


@pytest.mark.parametrize("speed, extra", [(0.6, "[road]\ncurvature = 0.01\n"), (3.0, "")])
def test_speeds_where_the_model_does_not_hold_are_refused(tmp_path, capsys, speed, extra):
    refused(capsys, ["run", scenario(tmp_path, extra, speed=speed)], "ego.speed",
            "5 to 60 m/s", "bicycle model")


def test_a_diverged_state_ends_the_run_with_an_error_and_exit_2(tmp_path, capsys,
                                                                monkeypatch):
    from steerguard.sim import world

    advance = world.World.advance

    def diverging(self, t, move):
        r = advance(self, t, move)
        if t > 0.5:
            self.x[4] = 2.2e63
        return r

    monkeypatch.setattr(world.World, "advance", diverging)
    monkeypatch.setenv("STEERGUARD_FAST_LOOP", "0")  # World.advance is the reference loop's
    p = scenario(tmp_path, duration=2.0)
    from steerguard.scenario import load_scenario
    from steerguard.sim import SimulationError, simulate

    with pytest.raises(SimulationError, match="ey = 2.2e\\+63"):
        simulate(load_scenario(str(p)))
    refused(capsys, ["run", p, "--out", tmp_path / "o"], "diverged", "ey")
    assert not (tmp_path / "o").exists()  # no summary of nonsense
