"""The paper's case on roads given along the arc length (``[road.profile]``).

    python docs/scripts/road_profile.py

1. The shipped ``winding-road`` (a 250 m bend eased in and out, lanes narrowing) with
   every controller and without assistance.
2. The paper's case on a bend of radius R from s = 50 m (eased in over 20 m from s = 30 m,
   out again 40 m later), for R = 500, 250, 167 and 100 m, unassisted, ``rti`` and
   ``rti-intent``; and, for comparison, the same on the constant curve 1/R (no profile).
Prints markdown tables (docs/results/road-profile.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from steerguard.analysis.metrics import summarize
from steerguard.experiment import run_scenario
from steerguard.params import RoadProfile
from steerguard.scenario import library_path
from steerguard.scenario.schema import read_scenario

KEYS = ("collision", "min_distance_m", "max_ey_m", "final_lane", "max_abs_torque_nm",
        "box_intrusion_s", "box_entry", "override_s", "limit_violations")


def row(name: str, r: dict) -> str:
    def f(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)
    return "| " + name + " | " + " | ".join(f(r[k]) for k in KEYS) + " |"


def header(first: str) -> str:
    return ("| " + first + " | " + " | ".join(KEYS) + " |\n"
            + "|---" * (len(KEYS) + 1) + "|")


def bend(sc, kappa: float):
    """The paper's road (3.4 m lanes, one to the left) with a bend of curvature kappa."""
    s = np.arange(-100.0, 410.0, 10.0)
    k = np.interp(s, [0, 30, 50, 90, 110, 400], [0, 0, kappa, kappa, 0, 0])
    rows = tuple(tuple(np.full(s.size, e)) for e in (-1.7, 1.7, 5.1))
    prof = RoadProfile(s=tuple(s), kappa=tuple(k), boundaries=rows)
    return dataclasses.replace(sc, road=dataclasses.replace(sc.road, profile=prof))


def main() -> None:
    w = read_scenario(library_path("winding-road"))
    print(header("winding-road"))
    for kind in ("none", "rti", "exact", "angle-mpc", "rti-intent"):
        print(row(kind, summarize(run_scenario(w, kind))))
    paper = read_scenario(library_path("paper"))
    print()
    print(header("radius, road, controller"))
    for R in (500.0, 250.0, 167.0, 100.0):
        for label, sc in (("bend", bend(paper, 1.0 / R)),
                          ("constant", dataclasses.replace(
                              paper, road=dataclasses.replace(paper.road,
                                                              curvature=1.0 / R)))):
            for kind in ("none", "rti", "rti-intent"):
                print(row(f"{R:g} m, {label}, {kind}", summarize(run_scenario(sc, kind))))


if __name__ == "__main__":
    main()
