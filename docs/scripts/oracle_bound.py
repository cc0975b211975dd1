"""What any torque within the EPS's limits could achieve: an upper bound from open-loop
pushes, on the library drivers' cases that need help.

    python docs/scripts/oracle_bound.py [--draws 25] [--models two-point,preview,neuromuscular]
        [--reactions abort,partial] [--seed 2027]

For each draw of sweeps/driver-models.toml (its seed, or ``--seed``) whose unassisted run is
unsafe (collided or in a TV's box), a family of open-loop torques is tried, each through the
scenario's own EPS and safety monitor: a push against the lane change (or, for the finish
side, with it) starting at ``t_on`` from 0.5 s before the driver's lane change to 2.5 s after
its start in steps of 0.25 s, ramped at the monitor's rate limit (5 Nm/s) to the torque limit
(5 Nm) and held to the end of the run. It is run twice: under the recommended controller's
monitor (torque-time override rule, 3.5 Nm / 0.6 Nm s) and with the override practically off
(the level rule at R171's 9.25 Nm). A case counts as avoidable if any push of the family
leaves the run safe. The family is no proof of optimality (an MPC may time its torque
better), but the earliest full push is the most a torque-limited, rate-limited EPS can tell a
driver, so the bound shows how far the driver model itself lets the assistance go.

Also per case: the recommended controller's run, and the latest push start (against the lane
change, torque-time monitor) that is still safe. Printed per model and reaction (markdown,
docs/results/driver-models.md): the cases that need help, those the recommended controller
avoids, those the push family avoids under each monitor, the median latest safe push start
after the lane change's start [s], and how many of the recommended controller's failures
began acting (or never acted) after that latest safe start: late onset rather than too
little torque.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections import defaultdict

import numpy as np

from steerguard.analysis.classes import is_unsafe
from steerguard.analysis.metrics import summarize
from steerguard.control.base import Controller
from steerguard.experiment import run_scenario
from steerguard.registry import RECOMMENDED
from steerguard.scenario.schema import scenario_from_dict, scenario_to_dict
from steerguard.scenario.sweepfile import apply_keys, read_sweep
from steerguard.state import Command, ControllerReport, StepInfo

MONITORS = {
    "torque-time 3.5 Nm, 0.6 Nm s": {"monitor.override_rule": "torque-time",
                                     "monitor.override_torque": 3.5,
                                     "monitor.override_impulse": 0.6},
    "override off (level 9.25 Nm)": {"monitor.override_rule": "level",
                                     "monitor.override_torque": 9.25},
}


class Push(Controller):
    """An open-loop torque: 0 until ``t_on``, then ramped at ``rate`` to ``peak`` and held.

    Parameters
    ----------
    mpc : MPCParams
        Gives ``Ts`` and the moves per solve.
    t_on : float
        Start of the push [s].
    peak : float
        Held torque [Nm] (its sign: the push's direction).
    rate : float
        Ramp rate [Nm/s].
    """

    kind = "push"

    def __init__(self, mpc, t_on: float, peak: float, rate: float) -> None:
        self.mpc, self.t_on, self.peak, self.rate = mpc, t_on, peak, rate

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, obs) -> Command:
        """The push's torque at the moves' times.

        Parameters
        ----------
        obs : Observation
            Only its time is read.
        """
        t = obs.t + self.mpc.Ts * np.arange(self.mpc.moves_per_solve)
        # the ramp's value at the end of each hold, so that no move exceeds the rate
        ramp = np.clip(self.rate * (t + self.mpc.Ts - self.t_on), 0.0, abs(self.peak))
        return Command(np.sign(self.peak) * ramp, self.mpc.Ts, StepInfo("solved"))

    def report(self) -> ControllerReport:
        """The push."""
        return ControllerReport(kind=self.kind)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=25, help="first draws of the sweep file")
    ap.add_argument("--models", default="two-point,preview,neuromuscular")
    ap.add_argument("--reactions", default="abort,partial")
    ap.add_argument("--seed", type=int, default=None, help="default: the file's (2027)")
    args = ap.parse_args()
    sw = read_sweep("sweeps/driver-models.toml")
    if args.seed is not None:
        sw = dataclasses.replace(sw, seed=args.seed)
    models, reactions = args.models.split(","), args.reactions.split(",")
    grid = np.arange(-0.5, 3.01, 0.25)  # t_on - the lane change's start [s]
    rows: dict[tuple, list] = defaultdict(list)
    for i in range(sw.n_cases):
        c = sw.case(i)
        m, r = c.values["driver.model"], c.values["driver.reaction"]
        if m not in models or r not in reactions or i % sw.samples >= args.draws:
            continue
        base = scenario_from_dict(c.scenario, "oracle")
        log0 = run_scenario(base, "none")
        if not is_unsafe(summarize(log0)):
            continue
        robust = summarize(run_scenario(base, RECOMMENDED))
        back = -float(np.sign(log0.column("ey")[-1])) or -1.0  # against the lane change
        start = base.driver.start
        ok: dict[str, list] = {}
        for mon, keys in MONITORS.items():
            sc = scenario_from_dict(apply_keys(scenario_to_dict(base), keys), "oracle")
            ok[mon] = [dt for dt in grid if _safe(sc, start + dt, back)]
            if not ok[mon] and any(_safe(sc, start + dt, -back) for dt in grid):
                ok[mon] = [math.nan]  # only a push with the lane change (finish) is safe
        on = robust.get("intervention_start_s")
        on = math.nan if on is None or on == "" else float(on) - start
        rows[(m, r)].append((not is_unsafe(robust), on, ok))
    first = next(iter(MONITORS))
    print(f"| model | reaction | need | `{RECOMMENDED}` avoided | "
          + " | ".join(f"avoidable, {k}" for k in MONITORS)
          + " | latest safe push start, median [s] | its failures acting after the latest "
            "safe push start |")
    print("|---|---|---|---|" + "---|" * len(MONITORS) + "---|---|")
    for (m, r), cases in sorted(rows.items()):
        n = len(cases)
        cells = [f"{sum(a for a, _, _ in cases)}"]
        cells += [f"{sum(bool(o[k]) for _, _, o in cases)} "
                  f"({100 * sum(bool(o[k]) for _, _, o in cases) / n:.0f} %)" for k in MONITORS]
        latest = [max(o[first]) for _, _, o in cases if o[first] and not math.isnan(o[first][0])]
        cells.append(f"{np.median(latest):+.2f}" if latest else "-")
        fails = [(on, o[first]) for a, on, o in cases if not a]
        late = sum(1 for on, o in fails if o and not math.isnan(o[0])
                   and (math.isnan(on) or on > max(o)))
        cells.append(f"{late} of {len(fails)}")
        print(f"| {m} | {r} | {n} | " + " | ".join(cells) + " |")


def _safe(sc, t_on: float, sign: float) -> bool:
    """Whether the full push from ``t_on`` [s] in the direction ``sign`` leaves the run
    safe."""
    mpc = sc.mpc
    peak = mpc.tau_max if sign > 0 else mpc.tau_min
    rate = mpc.dtau_max if sign > 0 else -mpc.dtau_min
    log = run_scenario(sc, "none", controller=Push(mpc, float(t_on), peak, rate), name="push")
    return not is_unsafe(summarize(log))


if __name__ == "__main__":
    main()
