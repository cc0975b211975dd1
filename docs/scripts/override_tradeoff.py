"""The override rule's trade-off on the tuning drivers: cases avoided, the time the driver
fights the torque and how fast a resisting driver gets his way.

    python docs/scripts/override_tradeoff.py [--per 6]

The tuning draws (seed 1301 of the paper neighbourhood of sweeps/driver-models.toml, the
two-point and preview models; the neuromuscular model and the study's seed are held out)
whose unassisted run is unsafe, ``--per`` of them per model and reaction (abort,
partial, resist), each run with the recommended controller ``rti-robust`` under four
override rules of the monitor. Per rule and reaction: the cases avoided; the median time
the driver fights the torque (the assistance applies more than 0.05 Nm and his measured
torque opposes it by more than 1 Nm, the release level) [s]; the runs in which the
override latched; and for the resisting driver the median time from the intervention's
start to the latch [s]. Prints markdown (docs/results/driver-models.md).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections import defaultdict

import numpy as np

from steerguard.analysis.classes import is_unsafe
from steerguard.analysis.metrics import summarize
from steerguard.experiment import run_scenario, with_preset
from steerguard.scenario.schema import scenario_from_dict
from steerguard.scenario.sweepfile import apply_keys, read_sweep

RULES = {
    "level 3.5 Nm (panda's)": {"monitor.override_rule": "level",
                               "monitor.override_torque": 3.5},
    "torque-time 3.5 Nm, 0.6 Nm s": {"monitor.override_rule": "torque-time",
                                     "monitor.override_torque": 3.5,
                                     "monitor.override_impulse": 0.6},
    "torque-time 5.0 Nm, 1.0 Nm s": {"monitor.override_rule": "torque-time",
                                     "monitor.override_torque": 5.0,
                                     "monitor.override_impulse": 1.0},
    "level 9.25 Nm (R171)": {"monitor.override_rule": "level",
                             "monitor.override_torque": 9.25},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per", type=int, default=6, help="cases per model and reaction")
    args = ap.parse_args()
    # the study's file with the tuning seed: the draws of the tuning sweeps
    sw = dataclasses.replace(read_sweep("sweeps/driver-models.toml"), seed=1301, samples=40)
    picked: dict[tuple, list] = defaultdict(list)
    for i in range(sw.n_cases):
        c = sw.case(i)
        key = (c.values["driver.model"], c.values["driver.reaction"])
        if key[0] not in ("two-point", "preview") or key[1] not in ("abort", "partial",
                                                                     "resist"):
            continue
        if len(picked[key]) < args.per and is_unsafe(summarize(run_scenario(
                scenario_from_dict(c.scenario, "tuning"), "none"))):
            picked[key].append(c.scenario)
    print("| rule | reaction | cases | avoided | fights the torque, median [s] | latched "
          "| resisting: start to latch, median [s] |")
    print("|---|---|---|---|---|---|---|")
    for rule, keys in RULES.items():
        for reaction in ("abort", "partial", "resist"):
            ds = [d for (m, r), v in picked.items() if r == reaction for d in v]
            av, fight, latched, to_latch = 0, [], 0, []
            for d in ds:
                sc, kind = with_preset(scenario_from_dict(d, "tuning"), "rti-robust")
                sc = scenario_from_dict(apply_keys(_dict(sc), keys), "tuning")
                log = run_scenario(sc, kind)
                av += not is_unsafe(summarize(log))
                tc, td, t = log.tau_c, log.tau_d, log.t
                dt = float(t[1] - t[0])
                fights = (np.abs(tc) > 0.05) & (tc * td < 0) & (np.abs(td) > 1.0)
                fight.append(float(np.count_nonzero(fights) * dt))
                if log.override.any():
                    latched += 1
                    act = np.flatnonzero(np.abs(tc) > 0.05)
                    if reaction == "resist" and act.size:
                        to_latch.append(float(t[np.argmax(log.override)] - t[act[0]]))
            med = f"{np.median(to_latch):.2f}" if to_latch else "-"
            print(f"| {rule} | {reaction} | {len(ds)} | {av} | {np.median(fight):.2f} "
                  f"| {latched} | {med if reaction == 'resist' else ''} |")


def _dict(sc):
    """The TOML-shaped dict of a scenario."""
    from steerguard.scenario.schema import scenario_to_dict

    return scenario_to_dict(sc)


if __name__ == "__main__":
    main()
