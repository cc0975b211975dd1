"""The 13 real CommonRoad scenes of tests/data/commonroad: each imports with the default
settings and runs assisted and unassisted, or is refused with exit status 2 and one line
naming what cannot be mapped (no traceback, no file); US101-29, refused by default (its
planning problem's ego is on the slip road), imports with a recorded car as the ego.
Replayed as recorded, every vehicle stays within 0.05 m of its recorded position at every
step of the run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("commonroad", reason="commonroad-io is not installed (pip install "
                                         "'steerguard[commonroad]')")
pytest.importorskip("commonroad_clcs", reason="commonroad-clcs is not installed (pip "
                                              "install 'steerguard[commonroad]')")
pytest.importorskip("tomli_w", reason="tomli-w is not installed (pip install "
                                      "'steerguard[commonroad]')")

from commonroad.common.file_reader import CommonRoadFileReader  # noqa: E402

from steerguard import run_scenario  # noqa: E402
from steerguard.adapters.commonroad import ImportOptions, road_frame  # noqa: E402
from steerguard.analysis.metrics import summarize  # noqa: E402
from steerguard.cli import main  # noqa: E402
from steerguard.registry import RECOMMENDED  # noqa: E402
from steerguard.road import boundaries_at  # noqa: E402
from steerguard.scenario import load_scenario  # noqa: E402
from steerguard.sim.world import World  # noqa: E402
from steerguard.state import X  # noqa: E402

DATA = Path(__file__).parent / "data" / "commonroad"

IMPORTS = ("DEU_A9-2_1_T-1", "DEU_A99-1_1_T-1", "DEU_Test-1_1_T-1", "USA_US101-10_2_T-1",
           "USA_US101-1_1_T-1", "USA_US101-3_3_T-1", "USA_US101-29_1_T-1")
"""The scenes with a same-direction lane beside the ego."""
OPTIONS = {"USA_US101-29_1_T-1": {"ego_obstacle": 633}}
"""Import options of a scene that needs them (as its sweeps/commonroad-scenes file was made):
US101-29's planning problem starts on the slip road, 0.94 m off its centre line."""


def _cli(name: str) -> list[str]:
    return [a for k, v in OPTIONS.get(name, {}).items()
            for a in (f"--{k.replace('_', '-')}", str(v))]
REFUSED = {
    "DEU_Starnberg-1_1_T-1": "no planning problem, so no ego",
    "FRA_Anglet-1_1_T-1": "lanelet 85819 has no same-direction lane beside it (lanelet 85818 "
                          "on its left runs the other way)",
    "OSC_CutIn-1_2_T-1": "lanelet 1 has no same-direction lane beside it (lanelet 2 on its "
                         "left runs the other way)",
    "ZAM_ACC-1_3_T-1": "lanelet 2 has no same-direction lane beside it",
    "ZAM_Merge-1_1_T-1": "lanelet 718 has no same-direction lane beside it",
    "ZAM_Over-1_1": "lanelet 1000 has no same-direction lane beside it (lanelet 1001 on its "
                    "left runs the other way)",
    "USA_US101-29_1_T-1": "the ego is -0.94 m off the centre line of lanelet 5",
}


def test_the_files_are_all_listed():
    assert sorted(p.stem for p in DATA.glob("*.xml")) == sorted({*IMPORTS, *REFUSED})


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    out = {}
    for name in IMPORTS:
        toml = root / f"{name}.toml"
        assert main(["commonroad", "import", str(DATA / f"{name}.xml"), "--out",
                     str(toml), *_cli(name)]) == 0
        out[name] = toml
    return out


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_a_scene_that_cannot_be_mapped_is_refused_in_one_line(name, tmp_path, capsys):
    out = tmp_path / "x.toml"
    assert main(["commonroad", "import", str(DATA / f"{name}.xml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and REFUSED[name] in err[0], err
    assert err[0].startswith(f"steerguard: error: {DATA / name}.xml: ")
    assert not out.exists()


@pytest.mark.parametrize("name", IMPORTS)
def test_a_scene_with_two_lanes_at_the_ego_imports_and_runs(name, imported):
    sc = load_scenario(str(imported[name]))
    assert sc.road.profile is not None and sc.replay is not None and sc.replay.vehicles
    # Two same-direction lanes at the ego, the lane change into the one that exists.
    b = boundaries_at(sc.road, 0.0)
    widths = np.diff(b)
    j = sc.road.lanes_right + sc.driver.sign
    assert widths[sc.road.lanes_right] > 2.0 and widths[j] > 2.0
    none = summarize(run_scenario(sc, "none"))
    assisted = summarize(run_scenario(sc, RECOMMENDED))
    for s in (none, assisted):
        assert s["duration_s"] == pytest.approx(sc.duration)
        assert s["n_targets"] == len(sc.replay.vehicles)
        assert np.isfinite(s["max_ey_m"]) and np.isfinite(s["min_ey_m"])
    if not none["collision"]:
        assert not assisted["collision"]


def _recorded_centres(xml: Path):
    """Obstacle id -> {time step: (x, y) of its box centre} and the ego's time step."""
    sc, pps = CommonRoadFileReader(str(xml)).open()
    t0 = next(iter(pps.planning_problem_dict.values())).initial_state.time_step
    out = {}
    for ob in [*sc.dynamic_obstacles, *sc.static_obstacles]:
        states = [ob.initial_state]
        if getattr(ob, "prediction", None) is not None:
            states += list(ob.prediction.trajectory.state_list)
        shift = getattr(ob.obstacle_shape, "origin_x_shift", 0.0)
        out[ob.obstacle_id] = {
            st.time_step - t0: np.asarray(st.position) - shift * np.array(
                [np.cos(st.orientation), np.sin(st.orientation)]) for st in states}
    return out, sc.dt


@pytest.mark.parametrize("name", IMPORTS)
def test_replayed_vehicles_stay_on_their_recording(name, imported):
    """Non-reactive: at every step of the run, each vehicle's (s, e_y), mapped back to the
    file's (x, y) through the import's reference line, is within 0.05 m of its recorded
    position (linear in time between the recorded steps)."""
    xml = DATA / f"{name}.xml"
    sc = load_scenario(str(imported[name]))
    assert not sc.replay.reactive
    frame = road_frame(xml, ImportOptions(**OPTIONS.get(name, {})))
    rec, dt_cr = _recorded_centres(xml)
    world = World(sc)
    tr = world.traffic
    steps = int(round(sc.duration / world.dt))
    s0 = float(world.x[X.S])  # the EV's s at t = 0, where the recorded s start
    worst, checked = 0.0, 0
    for k in range(steps + 1):
        t = k * world.dt
        xy = frame.cartesian(tr.s - s0, tr.ey)
        for i, oid in enumerate(tr.ids):
            traj, kept = rec[int(oid)], sc.replay.vehicles[i].t
            if not tr.static[i] and not kept[0] - 1e-9 <= t <= kept[-1] + 1e-9:
                continue  # outside its replayed recording (it keeps its last speed there)
            if tr.static[i]:
                want = traj[min(traj)]
            else:
                a = int(np.floor(t / dt_cr + 1e-9))
                w = t / dt_cr - a
                if a not in traj or (w > 1e-9 and a + 1 not in traj):
                    continue  # outside its recording (it keeps its last speed there)
                want = traj[a] if w <= 1e-9 else (1 - w) * traj[a] + w * traj[a + 1]
            err = float(np.hypot(*(xy[i] - want)))
            worst = max(worst, err if np.isfinite(err) else np.inf)
            checked += 1
        if k < steps:
            world.advance(t, 0.0)
    assert checked >= steps  # every step checked some vehicle
    assert worst <= 0.05, worst


def test_us101_29_replays_26_vehicles_as_its_scene_file(imported):
    """The 25-vehicle benchmark scene: 27 recorded cars, one the ego, 26 replayed on the
    mapped road; sweeps/commonroad-scenes holds the same import (start 5 s over 4 s)."""
    sc = load_scenario(str(imported["USA_US101-29_1_T-1"]))
    assert len(sc.replay.vehicles) == 26 and 633 not in {v.id for v in sc.replay.vehicles}
    shipped = load_scenario(str(Path(__file__).resolve().parents[1] / "sweeps"
                                / "commonroad-scenes" / "USA_US101-29_1_T-1.toml"))
    assert shipped.replay.vehicles == sc.replay.vehicles and shipped.road == sc.road
