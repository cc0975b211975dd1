"""Sweeps: file validation, dotted keys, determinism across executors, resuming,
classification, and the new summary metrics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from steerguard.analysis.classes import (
    TIMING_KEYS,
    class_rows,
    classify,
    failure_cause,
    read_results,
)
from steerguard.analysis.measures import lateral_iso
from steerguard.experiment.sweep import code_fingerprint, run_sweep
from steerguard.params import ClassifyParams
from steerguard.scenario.sweepfile import (
    SweepError,
    apply_keys,
    get_key,
    read_sweep,
    set_key,
    sweep_from_dict,
)

# Short runs: the lane change starts at once so 6 s cover the conflict.
_SMALL = {
    "base": "paper", "controllers": ["rti"], "samples": 3, "seed": 5,
    "grid": {"duration": [6.0], "driver.start": [0.5]},
    "random": {"ego.speed": [9.0, 12.0], "targets.0.gap": [-45.0, -35.0]},
}


def _sweep(**over):
    d = {**_SMALL, **over}
    return sweep_from_dict(d, "small.toml")


# --------------------------------------------------------------------- validation

@pytest.mark.parametrize("change, words", [
    ({"base": "no-such-scenario"}, ["small.toml", "base", "no-such-scenario"]),
    ({"controllers": ["rti", "warp"]}, ["small.toml", "controllers.1", "'warp'", "expected"]),
    ({"controllers": ["rti", "rti"]}, ["controllers.1", "twice"]),
    ({"controllers": []}, ["controllers", "non-empty"]),
    ({"samples": 0}, ["samples = 0", "integer >= 1"]),
    ({"seed": -1}, ["seed = -1", "integer >= 0"]),
    ({"random": {"ego.speed": [12.0, 9.0]}}, ["random.\"ego.speed\"", "low <= high"]),
    ({"random": {"ego.speed": [1.0]}}, ["random.\"ego.speed\"", "[low, high]"]),
    ({"random": {"targets.3.gap": [1.0, 2.0]}}, ["random.\"targets.3.gap\"", "targets.3"]),
    ({"grid": {"driver.behaviour": []}}, ["grid.\"driver.behaviour\"", "non-empty"]),
    ({"grid": {"driver.behaviour": ["sleepy"]}}, ["small.toml case 0", "driver.behaviour",
                                                  "sleepy"]),
    ({"grid": {"targets.0.speed": ["fast"]}}, ["case 0", "targets.0.speed", "expected a number"]),
    ({"colour": 1}, ["small.toml", "colour", "unknown key"]),
    ({"report": {"x": "mpc.Q"}}, ["report.x", "varied keys"]),
])
def test_sweep_file_errors_name_file_key_and_expectation(change, words):
    with pytest.raises(SweepError) as e:
        _sweep(**change)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_random_without_samples_and_samples_without_random_are_refused():
    d = {k: v for k, v in _SMALL.items() if k != "samples"}
    with pytest.raises(SweepError, match="samples: missing key"):
        sweep_from_dict(d, "s.toml")
    with pytest.raises(SweepError, match="samples = 3: expected 1 or none"):
        sweep_from_dict({"base": "paper", "controllers": ["rti"], "samples": 3}, "s.toml")


def test_a_bad_random_combination_names_the_case_and_key():
    # A TV in the EV's own lane drawn onto the EV: the scenario refuses the overlap.
    with pytest.raises(SweepError, match=r"bad.toml case \d+ .*targets.0.gap = .*overlaps"):
        sweep_from_dict({"base": "paper", "controllers": ["none"], "samples": 20, "seed": 0,
                         "grid": {"targets.0.lane": [0]},
                         "random": {"targets.0.gap": [-4.0, 4.0]}}, "bad.toml").cases()


def test_read_sweep_from_file_resolves_a_relative_base(tmp_path):
    (tmp_path / "base.toml").write_text(
        'name = "b"\nduration = 3.0\n[ego]\nspeed = 10.0\n')
    (tmp_path / "s.toml").write_text(
        'base = "base.toml"\ncontrollers = ["none"]\n[grid]\n"ego.speed" = [8.0, 9.0]\n')
    sw = read_sweep(tmp_path / "s.toml")
    assert sw.n_cases == 2 and sw.base.name == "b"
    (tmp_path / "t.toml").write_text("base = \n")
    with pytest.raises(SweepError, match="t.toml: not valid TOML"):
        read_sweep(tmp_path / "t.toml")


# --------------------------------------------------------------------- keys and cases

def test_dotted_keys_set_nested_values_and_list_entries():
    d = {"ego": {"speed": 10.0}, "targets": [{"gap": -40.0}, {"gap": 20.0}]}
    set_key(d, "targets.1.gap", 25.0)
    set_key(d, "ego.speed", 12.0)
    set_key(d, "faults.ey_noise", 0.1)  # a missing table is created
    assert d["targets"][1]["gap"] == 25.0 and d["ego"]["speed"] == 12.0
    assert get_key(d, "faults.ey_noise") == 0.1
    with pytest.raises(KeyError, match="targets.2"):
        set_key(d, "targets.2.gap", 1.0)
    with pytest.raises(KeyError, match="no such key"):
        get_key(d, "ego.colour")


def test_cases_are_fixed_by_seed_and_index_and_grid_points_share_draws():
    sw = sweep_from_dict({"base": "paper", "controllers": ["rti"], "samples": 4, "seed": 3,
                          "grid": {"driver.behaviour": ["compliant", "stiff"]},
                          "random": {"ego.speed": [8.0, 14.0]}}, "g.toml")
    assert sw.n_cases == 8 and sw.run_controllers == ("rti", "none")
    v = [sw.values(i) for i in range(8)]
    assert [x["driver.behaviour"] for x in v] == ["compliant"] * 4 + ["stiff"] * 4
    assert [x["ego.speed"] for x in v[:4]] == [x["ego.speed"] for x in v[4:]]  # paired
    assert len({x["ego.speed"] for x in v[:4]}) == 4
    assert all(8.0 <= x["ego.speed"] <= 14.0 for x in v)
    again = sweep_from_dict({**sw.report, "base": "paper", "controllers": ["rti"],
                             "samples": 4, "seed": 3,
                             "grid": {"driver.behaviour": ["compliant", "stiff"]},
                             "random": {"ego.speed": [8.0, 14.0]}}, "other-name.toml")
    assert again.values(6) == sw.values(6) and again.content_hash() == sw.content_hash()
    c = sw.case(5)
    assert c.scenario["driver"]["behaviour"] == "stiff"
    assert c.scenario["ego"]["speed"] == v[5]["ego.speed"]


# --------------------------------------------------------------------- running

def _metrics(rows):
    return {(r["case"], r["controller"]): {k: v for k, v in r.items() if k not in TIMING_KEYS}
            for r in rows}


def test_process_pool_and_dask_local_cluster_give_identical_metrics(tmp_path):
    distributed = pytest.importorskip("distributed", reason="the dask extra is not installed")
    sw = _sweep(samples=2)
    run_sweep(sw, tmp_path / "pool", workers=2, progress=False)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    try:
        run_sweep(sw, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    finally:
        cluster.close()
    a = _metrics(read_results(tmp_path / "pool" / "results.csv"))
    b = _metrics(read_results(tmp_path / "dask" / "results.csv"))
    assert len(a) == 2 * sw.n_cases and a.keys() == b.keys()
    # (Both sides must import the same source: Dask's workers are fresh processes, the
    # pool's are forked from this one.)
    diff = {run: [k for k in a[run] if a[run][k] != b[run].get(k)] for run in a}
    assert not any(diff.values()), diff


def test_an_interrupted_sweep_resumes_running_only_the_missing_runs(tmp_path):
    sw = _sweep()
    total = sw.n_cases * 2
    first = run_sweep(sw, tmp_path, workers=1, progress=False, limit=2)
    assert (first.ran, first.remaining) == (2, total - 2)
    # A torn last line (the process killed mid-write) is dropped, not read as a row.
    with (tmp_path / "results.csv").open("a") as fh:
        fh.write("99,rti,1.0,2")
    seen = []
    second = run_sweep(sw, tmp_path, workers=1, progress=False, on_row=seen.append)
    done_first = {(r["case"], r["controller"]) for r in
                  read_results(tmp_path / "results.csv")[:2]}
    assert second.skipped == 2 and second.ran == total - 2 and second.remaining == 0
    assert not done_first & {(r["case"], r["controller"]) for r in seen}
    rows = read_results(tmp_path / "results.csv")
    assert sorted((r["case"], r["controller"]) for r in rows) == sorted(
        (i, k) for i in range(sw.n_cases) for k in ("rti", "none"))
    assert run_sweep(sw, tmp_path, workers=1, progress=False).ran == 0
    # The order of execution does not matter: a fresh single run gives the same rows.
    fresh = run_sweep(sw, tmp_path / "fresh", workers=1, progress=False)
    assert fresh.ran == total
    assert _metrics(read_results(tmp_path / "fresh" / "results.csv")) == _metrics(rows)
    # A changed sweep is refused in the same folder, or restarted on request.
    other = _sweep(seed=6)
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(other, tmp_path, workers=1, progress=False, limit=0)
    assert run_sweep(other, tmp_path, workers=1, progress=False, limit=1,
                     restart=True).skipped == 0
    # Rows of other steerguard code are not resumed either (sweep.json's code fingerprint).
    meta = json.loads((tmp_path / "sweep.json").read_text())
    (tmp_path / "sweep.json").write_text(json.dumps({**meta, "code": "0" * 16}))
    with pytest.raises(SweepError, match="other steerguard code"):
        run_sweep(other, tmp_path, workers=1, progress=False, limit=0)
    assert run_sweep(other, tmp_path, workers=1, progress=False, limit=0,
                     restart=True).skipped == 0
    assert json.loads((tmp_path / "sweep.json").read_text())["code"] == code_fingerprint()


def test_report_is_written_with_classes_and_figures(tmp_path):
    from steerguard.analysis.report import write_report

    sw = _sweep(samples=2)
    run_sweep(sw, tmp_path, workers=1, progress=False, keep_logs=True)
    p = write_report(tmp_path)
    text = p.read_text()
    assert "## Classes per controller" in text and "| rti |" in text
    assert "## Controllers compared: avoidance and torque" in text
    assert (tmp_path / "distributions.png").stat().st_size > 0
    assert (tmp_path / "map-rti.png").stat().st_size > 0
    assert (tmp_path / "logs" / "case00000-rti" / "log.csv").exists()
    assert len(read_results(tmp_path / "classes.csv")) == sw.n_cases


# --------------------------------------------------------------------- classification

def _row(**kw):
    base = {"collision": False, "box_entry": False, "max_abs_torque_nm": 0.0,
            "min_distance_m": 3.0, "box_clearance_m": None, "intervention_start_s": None,
            "yield_s": None}
    return {**base, **kw}


def test_classification_against_the_unassisted_twin():
    p = ClassifyParams()
    danger = _row(box_entry=True, box_clearance_m=0.0)
    acted = _row(max_abs_torque_nm=2.0, intervention_start_s=3.0, yield_s=3.3)
    assert classify(acted, danger, p) == "avoided"
    assert classify(_row(collision=True, max_abs_torque_nm=2.0), danger, p) == "not-avoided"
    assert classify(acted, _row(), p) == "needless"
    assert classify(_row(max_abs_torque_nm=0.04), _row(), p) == "quiet"  # below 0.05 Nm
    close = _row(box_clearance_m=2.0)  # in the TV's lane 2 m from its box: no margin
    assert classify(acted, close, p) == "marginal"
    assert classify(_row(), close, p) == "quiet"
    assert classify(_row(box_entry=True), _row(), p) == "induced"
    assert classify(acted, _row(min_distance_m=0.3), p) == "marginal"
    assert classify(acted, close, ClassifyParams(margin_m=1.0)) == "needless"
    # An identification probe (0.2 Nm, summary key probe_nm) is not an intervention.
    assert classify(_row(max_abs_torque_nm=0.2, probe_nm=0.2), _row(), p) == "quiet"
    assert classify(_row(max_abs_torque_nm=0.3, probe_nm=0.2), _row(), p) == "needless"


def test_failure_causes_from_measured_quantities():
    p = ClassifyParams()
    on = {"max_abs_torque_nm": 3.0, "intervention_start_s": 3.0, "yield_s": 3.3,
          "start_lane_depth_m": -0.5, "start_ey_rate_m_s": 0.3, "torque_limit_s": 0.0,
          "rate_limit_s": 0.0}
    assert failure_cause(_row(), p) == "no-intervention"
    assert failure_cause({**on, "yield_s": None}, p) == "driver-kept-steering"
    assert failure_cause({**on, "start_lane_depth_m": 0.3}, p) == "already-in-lane"
    # 0.6 m from entering at 0.3 m/s: 2 s of room; at 1.5 m/s only 0.4 s.
    assert failure_cause({**on, "start_ey_rate_m_s": 1.5}, p) == "tv-too-close-at-start"
    assert failure_cause({**on, "start_ey_rate_m_s": 0.6}, p) == "late-onset"  # 1 s
    assert failure_cause({**on, "torque_limit_s": 0.5}, p) == "torque-limited"
    assert failure_cause({**on, "rate_limit_s": 1.0}, p) == "rate-limited"
    assert failure_cause(on, p) == "other"
    rows = [{"case": 0, "controller": "none", **_row(box_entry=True)},
            {"case": 0, "controller": "rti", **_row(box_entry=True), **on,
             "rate_limit_s": 1.0},
            {"case": 1, "controller": "rti", **_row()}]  # no twin: not classed
    assert class_rows(rows, p) == [{"case": 0, "controller": "rti", "class": "not-avoided",
                                    "cause": "rate-limited"}]


# --------------------------------------------------------------------- metrics

def test_iso_lateral_measures_on_a_known_sine():
    # a_y = A sin(w t) with vy = 0: r vx = A sin(w t). At 0.2 Hz the 0.5 Hz filter passes
    # nearly all (zero phase, 8th order effective: |H| = 1 / sqrt(1 + (0.4)^8) ~ 0.9997).
    t = np.arange(0.0, 20.0, 0.01)
    A, w, vx = 2.0, 2 * math.pi * 0.2, 20.0
    res = lateral_iso(t, np.full_like(t, vx), np.zeros_like(t), A * np.sin(w * t) / vx)
    assert res["max_abs_ay_mps2"] == pytest.approx(A, rel=0.01)
    assert res["max_abs_jerk_mps3"] == pytest.approx(A * w, rel=0.03)
    assert not res["ay_exceeded"] and not res["jerk_exceeded"]
    big = lateral_iso(t, np.full_like(t, vx), np.zeros_like(t), 5.0 * np.sin(w * t) / vx)
    assert big["ay_exceeded"] and big["jerk_exceeded"]  # 5 m/s^2, about 6.2 m/s^3


def test_summary_has_the_new_metrics_on_the_paper_case():
    from steerguard.analysis.metrics import summarize
    from steerguard.experiment import run_scenario
    from steerguard.scenario import load_scenario

    sc = load_scenario("paper")
    un = summarize(run_scenario(sc, "none"))
    assert un["box_entry"] and un["min_ttc_s"] is not None and un["min_ttc_s"] > 0
    assert un["tv0_min_headway_s"] == un["min_headway_s"]
    assert un["torque_integral_nms"] == 0.0 and un["peak_conflict_nm"] == 0.0
    a = summarize(run_scenario(sc, "rti"))
    assert a["intervention_s"] > 0.5 and a["torque_integral_nms"] > 0.5
    # The driver's sensor torque opposes the clockwise assistance while he steers left.
    assert a["peak_conflict_nm"] > 0.5
    assert a["start_ey_rate_m_s"] > 0 and a["start_time_to_box_s"] is not None


# --------------------------------------------------------------------- controller variants

_N12 = {"name": "rti-n12", "kind": "rti",
        "set": {"mpc.N": 12, "controller.prediction": "intent"}}


def test_controller_variants_parse_as_tables_and_presets():
    from steerguard.registry import PRESETS

    sw = _sweep(controllers=["rti", _N12, "rti-intent"])
    assert sw.controllers == ("rti", "rti-n12", "rti-intent")
    assert sw.run_controllers == ("rti", "rti-n12", "rti-intent", "none")
    assert [sw.kind(n) for n in sw.run_controllers] == ["rti", "rti", "rti", "none"]
    assert sw.variant("rti-intent") == PRESETS["rti-intent"]
    c = sw.case(1)
    v = sw.run_scenario(c, "rti-n12")
    assert v["mpc"]["N"] == 12 and v["controller"]["prediction"] == "intent"
    assert v["ego"]["speed"] == c.values["ego.speed"]  # the case's own values stay
    assert c.scenario["mpc"]["N"] == 10  # the case itself (and "none") is untouched
    assert sw.run_scenario(c, "rti") is c.scenario
    assert sw.run_scenario(c, "rti-intent")["safety"]["margin"] == 0.35
    # The hash follows a variant's keys; a sweep of plain kinds keeps its old hash form.
    other = _sweep(controllers=["rti", {**_N12, "set": {"mpc.N": 14}}, "rti-intent"])
    assert other.content_hash() != sw.content_hash()
    assert _sweep().content_hash() == _sweep(controllers=["rti"]).content_hash()


@pytest.mark.parametrize("entry, words", [
    ({"kind": "rti"}, ["controllers.1.name", "missing key"]),
    ({"name": "x", "set": {}}, ["controllers.1.kind", "missing key"]),
    ({"name": "x", "kind": "warp"}, ["controllers.1 (x).kind = 'warp'", "expected one of"]),
    ({"name": "x", "kind": "none"}, ["controllers.1 (x).kind = 'none'", "unassisted twin"]),
    ({"name": "rti", "kind": "rti"}, ["controllers.1.name = 'rti'", "kind or preset"]),
    ({"name": "a b", "kind": "rti"}, ["controllers.1.name = 'a b'", "letters"]),
    ({"name": "x", "kind": "rti", "colour": 1}, ["controllers.1.colour", "unknown key"]),
    ({"name": "x", "kind": "rti", "set": {"mpc.horizon": 3}},
     ["small.toml", "x", "mpc.horizon", "unknown"]),
    ({"name": "x", "kind": "rti", "set": {"targets.4.gap": 3.0}},
     ["controllers.1 (x).set.\"targets.4.gap\"", "targets.4"]),
    ({"name": "x", "kind": "rti", "set": {"safety.margin": "wide"}},
     ["controllers.1 (x)", "safety.margin", "expected a number"]),
    ({"name": "x", "kind": "rti", "set": {"ego.speed": 9.5}},
     ["controllers.1 (x).set.\"ego.speed\"", "also varied"]),
    ({"name": "x", "kind": "rti", "set": {"controller.kind": "exact"}},
     ["controller.kind", "variant's kind"]),
    ({"name": "x", "kind": "rti", "set": {"mpc": {"N": 3}}}, ["set.\"mpc\"", "not a table"]),
    ({"name": "x", "kind": "rti", "set": "intent"}, ["controllers.1 (x).set", "table"]),
    (3, ["controllers.1 = 3", "expected a controller kind"]),
    ("rti-fast", ["controllers.1 = 'rti-fast'", "preset"]),
])
def test_variant_errors_name_file_entry_and_key(entry, words):
    with pytest.raises(SweepError) as e:
        _sweep(controllers=["rti", entry])
    for w in words:
        assert w in str(e.value), str(e.value)


def test_variant_names_must_be_unique():
    with pytest.raises(SweepError, match=r"controllers.2 \(x\) = 'x': listed twice"):
        _sweep(controllers=["rti", {"name": "x", "kind": "rti"},
                            {"name": "x", "kind": "exact"}])
    with pytest.raises(SweepError, match="controllers.1 = 'rti-intent': listed twice"):
        _sweep(controllers=["rti-intent", "rti-intent"])


def test_a_variants_keys_reach_its_run_and_results_carry_its_name(tmp_path):
    import json

    sw = _sweep(samples=1, controllers=["rti", _N12])
    run_sweep(sw, tmp_path, workers=1, progress=False, keep_logs=True)
    rows = read_results(tmp_path / "results.csv")
    assert sorted(r["controller"] for r in rows) == ["none", "rti", "rti-n12"]
    logs = tmp_path / "logs"
    m = json.loads((logs / "case00000-rti-n12" / "meta.json").read_text())
    assert m["params"]["mpc"]["N"] == 12 and m["prediction"] == "intent"
    assert (m["controller"], m["controller_kind"]) == ("rti-n12", "rti")
    plain = json.loads((logs / "case00000-rti" / "meta.json").read_text())
    assert plain["params"]["mpc"]["N"] == 10 and plain["prediction"] == "paper"
    # The twin stays plain and the classes group by the variant's name.
    none = json.loads((logs / "case00000-none" / "meta.json").read_text())
    assert none["params"]["mpc"]["N"] == 10 and none["prediction"] is None
    assert {c["controller"] for c in class_rows(rows)} == {"rti", "rti-n12"}


def test_preset_rti_intent_meets_the_paper_checks_on_the_paper_case():
    # The preset beyond the paper must not lose the paper case (the paper-case checks of
    # tests/test_closed_loop.py).
    from steerguard.analysis.metrics import summarize
    from steerguard.experiment import run_scenario
    from steerguard.registry import PRESETS
    from steerguard.scenario import load_scenario
    from steerguard.scenario.schema import scenario_from_dict, scenario_to_dict

    pre = PRESETS["rti-intent"]
    sc = scenario_from_dict(apply_keys(scenario_to_dict(load_scenario("paper")), dict(pre.set)),
                            "preset")
    log = run_scenario(sc, pre.kind)
    s = summarize(log)
    assert log.meta["prediction"] == "intent"
    assert not s["collision"] and s["max_ey_m"] <= 0.87 and not s["box_entry"]
    assert 2.6 <= s["intervention_start_s"] <= 3.6
    assert -4.5 <= log.tau_c.min() <= -2.5
    assert np.all(np.abs(log.tau_c[log.t >= 7.0]) < 0.05)
    assert s["limit_violations"] == 0


def _write_results(folder, rows):
    """A results.csv of hand-made rows (one varied key, ego.speed = 10)."""
    import csv

    cols = list(dict.fromkeys(["case", "controller", "ego.speed", "error",
                               *(k for r in rows for k in r)]))
    with (folder / "results.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, cols, lineterminator="\n")
        w.writeheader()
        w.writerows({**r, "ego.speed": 10.0} for r in rows)


def test_report_lists_variants_compares_controllers_and_explains_induced_cases(tmp_path):
    import json

    from steerguard.analysis.report import write_report

    (tmp_path / "sweep.json").write_text(json.dumps({
        "hash": "0" * 64, "name": "t", "source": "t.toml", "n_cases": 2,
        "controllers": ["rti-x", "none"], "keys": ["ego.speed"], "report": {},
        "variants": {"rti-x": {"kind": "rti", "set": {"safety.margin": 0.35}}}}))
    safe = {"collision": False, "box_entry": False, "min_distance_m": 3.0,
            "max_abs_torque_nm": 0.0, "lane_change_completed": True}
    rows = [
        # case 0: the unassisted EV got just ahead of the box; assisted, it turned back
        # into the box (induced).
        {"case": 0, "controller": "none", **safe, "box_clearance_m": 0.3,
         "box_time_margin_s": 0.04},
        {"case": 0, "controller": "rti-x", **safe, "box_entry": True,
         "lane_change_completed": False, "max_abs_torque_nm": 3.0,
         "max_box_depth_m": 0.16, "intervention_start_s": 2.8, "yield_s": 3.1,
         "max_abs_torque_rate_nm_s": 5.0, "rate_limit_s": 0.6, "peak_conflict_nm": 2.0,
         "torque_integral_nms": 1.5},
        # case 1: unassisted unsafe, assisted safe (avoided).
        {"case": 1, "controller": "none", **safe, "box_entry": True},
        {"case": 1, "controller": "rti-x", **safe, "lane_change_completed": False,
         "max_abs_torque_nm": 2.0, "max_abs_torque_rate_nm_s": 5.0, "rate_limit_s": 0.4,
         "peak_conflict_nm": 1.0, "torque_integral_nms": 1.0},
    ]
    _write_results(tmp_path, rows)
    text = write_report(tmp_path, figures=False).read_text()
    assert '`rti-x`: `rti` with `safety.margin = 0.35`' in text
    assert "| rti-x | all | 1/1 (100.0%) | 0 | 2 | 5 / 5 |" in text
    assert "1 of 1 induced runs (1 distinct cases) are lane changes the unassisted EV " \
           "completed" in text and "median depth 0.16 m" in text


def test_report_lists_an_induced_case_whose_varied_keys_are_words(tmp_path):
    import json

    from steerguard.analysis.report import write_report

    (tmp_path / "sweep.json").write_text(json.dumps({
        "hash": "0" * 64, "name": "t", "source": "t.toml", "n_cases": 1,
        "controllers": ["rti", "none"], "keys": ["driver.model", "ego.speed"],
        "report": {}, "variants": {}}))
    safe = {"collision": False, "box_entry": False, "min_distance_m": 3.0,
            "max_abs_torque_nm": 0.0, "lane_change_completed": True,
            "driver.model": "two-point", "ego.speed": 10.0}
    rows = [{"case": 0, "controller": "none", **safe, "box_clearance_m": 0.3},
            {"case": 0, "controller": "rti", **safe, "box_entry": True,
             "max_abs_torque_nm": 3.0, "max_box_depth_m": 0.16}]
    _write_results(tmp_path, rows)
    text = write_report(tmp_path, figures=False).read_text()
    assert "| rti | 0 | all | two-point | 10 |" in text  # the word as it is, the number


def test_report_compares_each_controller_with_the_baseline_case_by_case(tmp_path):
    import json

    from steerguard.analysis.report import write_report

    (tmp_path / "sweep.json").write_text(json.dumps({
        "hash": "0" * 64, "name": "t", "source": "t.toml", "n_cases": 2,
        "controllers": ["a", "b", "none"], "keys": ["ego.speed"],
        "report": {"baseline": "a", "lane_bound_m": 0.77}, "variants": {}}))
    safe = {"collision": False, "box_entry": False, "min_distance_m": 3.0,
            "max_abs_torque_nm": 0.0, "limit_violations": 0, "max_ey_m": 0.1}
    rows = [  # case 0 needs it: a leaves the lane into the box, b holds it; case 1 safe
        {"case": 0, "controller": "none", **safe, "box_entry": True, "max_ey_m": 3.4},
        {"case": 0, "controller": "a", **safe, "box_entry": True, "max_ey_m": 0.95,
         "max_abs_torque_nm": 3.5},
        {"case": 0, "controller": "b", **safe, "max_ey_m": 0.7, "max_abs_torque_nm": 3.0},
        {"case": 1, "controller": "none", **safe},
        {"case": 1, "controller": "a", **safe},
        {"case": 1, "controller": "b", **safe, "max_abs_torque_nm": 1.0},  # needless
    ]
    _write_results(tmp_path, rows)
    text = write_report(tmp_path, figures=True).read_text()
    assert "## Against `a`, case by case" in text
    assert "| a | None | 2 | 1 | 0 | 1 | 1 | 0.95 | 0 / 0 | 0 | 0 |" in text
    assert "| b | None | 2 | 1 | 0 | 0 | 0 | 0.7 | 1 / 0 | 1 | 0 |" in text
    assert (tmp_path / "paired-a.png").stat().st_size > 0


def test_report_baseline_must_be_one_of_the_controllers():
    d = {"base": "paper", "controllers": ["rti"], "report": {"baseline": "angle-mpc"}}
    with pytest.raises(SweepError, match="report.baseline"):
        sweep_from_dict(d, "s.toml")


@pytest.mark.parametrize("path", sorted(Path(__file__).parents[1].glob("sweeps/*.toml")),
                         ids=lambda p: p.name)
def test_shipped_sweep_files_read(path):
    sw = read_sweep(path)
    assert sw.n_cases > 0


def test_a_drawn_target_speed_sets_its_desired_speed_unless_the_file_says_otherwise():
    # The paper's TV holds its speed (speed = desired_speed = 20 m/s): a drawn TV must too,
    # not accelerate toward the base's 20 m/s.
    sw = sweep_from_dict({"base": "paper", "controllers": ["rti"], "samples": 3, "seed": 1,
                          "random": {"targets.0.speed": [15.0, 25.0]}}, "s.toml")
    for i in range(3):
        t = sw.case(i).scenario["targets"][0]
        assert t["desired_speed"] == t["speed"] == sw.values(i)["targets.0.speed"] != 20.0
    # In the run the TV keeps its drawn speed (IDM free road: v = v_des).
    from steerguard.experiment import run_scenario
    from steerguard.scenario.schema import scenario_from_dict

    sc = scenario_from_dict({**sw.case(0).scenario, "duration": 1.0}, "case0")
    log = run_scenario(sc, "none")
    assert np.allclose(log.tv_v[:, 0], sw.values(0)["targets.0.speed"], atol=1e-9)
    # A sweep that varies the desired speed too keeps its own draws.
    both = sweep_from_dict({"base": "paper", "controllers": ["rti"], "samples": 2,
                            "random": {"targets.0.speed": [15.0, 25.0],
                                       "targets.0.desired_speed": [30.0, 31.0]}}, "b.toml")
    t = both.case(1).scenario["targets"][0]
    assert 30.0 <= t["desired_speed"] <= 31.0 and t["speed"] <= 25.0
    # A base whose TV wants another speed than it has keeps that desired speed.
    base = {"name": "acc", "duration": 2.0, "ego": {"speed": 10.0},
            "driver": {"maneuver": "keep-lane"},
            "road": {"lanes_left": 1},
            "targets": [{"lane": 1, "gap": -40.0, "speed": 20.0, "desired_speed": 25.0}]}
    from steerguard.scenario.sweepfile import Sweep

    acc = Sweep(name="acc", base=scenario_from_dict(base, "acc.toml"), controllers=("rti",),
                random=(("targets.0.speed", (15.0, 18.0)),), samples=1)
    t = acc.case(0).scenario["targets"][0]
    assert t["desired_speed"] == 25.0 and 15.0 <= t["speed"] <= 18.0
