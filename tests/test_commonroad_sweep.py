"""Scene sweeps: a sweep file listing scene files (scenes = [...]) x lane-change start times
x directions, a direction toward a side where a scene has no lane left out for that scene;
run end to end on two recorded highway scenes."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest

from steerguard.scenario.sweepfile import SweepError, read_sweep, sweep_from_dict

SWEEPS = Path(__file__).parents[1] / "sweeps"
A9 = "commonroad-scenes/DEU_A9-2_1_T-1.toml"  # a lane on both sides
US101_3 = "commonroad-scenes/USA_US101-3_3_T-1.toml"  # lanes on the right only


def _sweep(**kw):
    d = {"scenes": [A9, US101_3], "controllers": ["rti"],
         "grid": {"driver.direction": ["left", "right"], "driver.start": [1.0, 3.0]}}
    d.update(kw)
    return sweep_from_dict(d, str(SWEEPS / "t.toml"), root=SWEEPS)


def test_scene_list_cases_leave_out_a_side_without_a_lane():
    sw = _sweep()
    assert sw.keys == ("scene", "driver.direction", "driver.start")
    got = [tuple(sw.values(i).values()) for i in range(sw.n_cases)]
    assert got == [("DEU_A9-2_1_T-1", "left", 1.0), ("DEU_A9-2_1_T-1", "left", 3.0),
                   ("DEU_A9-2_1_T-1", "right", 1.0), ("DEU_A9-2_1_T-1", "right", 3.0),
                   ("USA_US101-3_3_T-1", "right", 1.0), ("USA_US101-3_3_T-1", "right", 3.0)]
    c = sw.case(5)
    assert c.scenario["name"] == "USA_US101-3_3_T-1"
    assert c.scenario["driver"]["start"] == 3.0 and c.scenario["driver"]["direction"] == "right"
    assert len(c.scenario["replay"]["vehicles"]) == 12
    assert sw.content_hash() != _sweep(scenes=[A9]).content_hash()


@pytest.mark.parametrize("change, message", [
    ({"base": "paper"}, "base: and scenes: expected a base scenario or a list of scenes"),
    ({"scenes": []}, r"scenes = \[\]: expected a non-empty list"),
    ({"scenes": [A9, A9]}, "scenes.1 = .*listed twice"),
    ({"scenes": [A9, "commonroad-scenes/missing.toml"]}, "scenes.1 = .*missing.toml"),
    ({"grid": {"scene": ["x"]}}, "grid.\"scene\": the scene list's own key"),
])
def test_bad_scene_list_is_one_clear_line(change, message):
    with pytest.raises(SweepError, match=message) as e:
        _sweep(**change)
    assert "\n" not in str(e.value)


def test_the_shipped_highway_sweep_covers_five_scenes_ten_starts_both_sides():
    sw = read_sweep(SWEEPS / "commonroad-highway.toml")
    vals = [sw.values(i) for i in range(sw.n_cases)]
    scenes = {v["scene"] for v in vals}
    assert len(scenes) >= 5 and len({v["driver.start"] for v in vals}) >= 10
    for name, sc in sw.scenes:
        sides = {v["driver.direction"] for v in vals if v["scene"] == name}
        want = {s for s, n in (("left", sc.road.lanes_left), ("right", sc.road.lanes_right))
                if n > 0}
        assert sides == want, name
    from steerguard.registry import RECOMMENDED

    assert RECOMMENDED in sw.controllers and "rti" in sw.controllers


def test_a_scene_sweep_runs_and_reports(tmp_path):
    from steerguard.cli import main

    out = tmp_path / "out"
    text = (f'scenes = ["{A9}", "{US101_3}"]\ncontrollers = ["rti"]\n'
            '[grid]\n"driver.direction" = ["left", "right"]\n"driver.start" = [2.0]\n'
            '[report]\nx = "driver.start"\ny = "scene"\n')
    sweep = tmp_path / "s.toml"
    sweep.write_text(text.replace("commonroad-scenes/", f"{SWEEPS}/commonroad-scenes/"))
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 3 * 2  # three cases, rti and its unassisted twin
    assert {r["scene"] for r in rows} == {"DEU_A9-2_1_T-1", "USA_US101-3_3_T-1"}
    assert all(not r["error"] for r in rows)
    assert (out / "report.md").is_file()


@pytest.mark.parametrize("path", sorted((SWEEPS / "commonroad-scenes").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_the_shipped_scenes_are_what_the_importer_makes(path):
    pytest.importorskip("commonroad_clcs", reason="commonroad-clcs is not installed (pip "
                                                  "install 'steerguard[commonroad]')")
    from steerguard.adapters.commonroad import (
        DEFAULT_DRIVER,
        ImportOptions,
        scenario_dict_from_commonroad,
    )
    from steerguard.scenario.schema import read_toml

    xml = Path(__file__).parent / "data" / "commonroad" / f"{path.stem}.xml"
    drv = replace(DEFAULT_DRIVER, start=5.0, duration=4.0)  # as the sweep file says
    ego = {"USA_US101-29_1_T-1": 633}.get(path.stem)  # as that file's header says
    assert scenario_dict_from_commonroad(xml, ImportOptions(driver=drv, ego_obstacle=ego)) \
        == read_toml(path)
