"""The must-show table of a driver study: per driver model, reaction and controller.

    python docs/scripts/driver_study.py OUT/results.csv [MORE/results.csv ...]
        [--controllers a,b,...]

From a sweep's results.csv (sweeps/driver-models.toml, sweeps/driver-models-paper.toml,
or any sweep; a sweep that does not vary ``driver.model`` / ``driver.reaction`` is one
group) and the classes of :func:`steerguard.analysis.classes.class_rows`, per group and
controller: the cases; those that need assistance (unassisted unsafe) and those avoided;
``new coll.``, assisted runs that collided where the unassisted twin did not; the
needless and induced cases; runs with a limit violation of the monitor
(``limit_violations > 0``); ``lane kept``, of the cases whose unassisted driver completed
his lane change, those in which he also completed it assisted (the insisting driver gets
his way); the runs that acted and in how many the driver-override latch fired
(``override_s > 0``). Several results.csv of sweeps with the same cases (the same seed,
grid and draws, e.g. sweeps/driver-models-baselines.toml and
sweeps/driver-models-recommended.toml) are read as one: a (case, controller) pair present
in more than one keeps its first row. Then the totals per controller: abort and partial
avoided of those that need help, and their new collisions; none and resist new collisions
and lane kept; needless, induced and limit violations over all. Prints markdown
(docs/results/driver-models.md).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

from steerguard.analysis.classes import acted, class_rows, read_results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="results.csv of sweeps with the same cases")
    ap.add_argument("--controllers", default="", help="comma-separated, in this order")
    args = ap.parse_args()
    seen: dict[tuple, dict] = {}
    for path in args.results:
        for r in read_results(path):
            seen.setdefault((r["case"], r["controller"]), r)
    rows = [r for r in seen.values() if not r.get("error")]
    errors = sum(1 for r in seen.values() if r.get("error"))
    cls = {(c["case"], c["controller"]): c["class"] for c in class_rows(rows)}
    twin = {r["case"]: r for r in rows if r["controller"] == "none"}
    order = [c for c in args.controllers.split(",") if c]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        if r["controller"] != "none" and r["case"] in twin:
            key = (r.get("driver.model") or "paper", r.get("driver.reaction") or "-")
            groups[(*key, r["controller"])].append(r)

    def rank(k):
        c = k[2]
        return (k[0], k[1], order.index(c) if c in order else len(order), c)

    print("| model | reaction | controller | cases | need | avoided | new coll. | needless "
          "| induced | limit viol. | lane kept | acted | latch fired |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    tot: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for key in sorted(groups, key=rank):
        model, reaction, ctl = key
        rs = groups[key]
        c = [cls.get((r["case"], ctl)) for r in rs]
        need = sum(x in ("avoided", "not-avoided") for x in c)
        avoided = c.count("avoided")
        new_coll = sum(1 for r in rs if r["collision"] and not twin[r["case"]]["collision"])
        viol = sum(1 for r in rs if (r["limit_violations"] or 0) > 0)
        lc = [r for r in rs if twin[r["case"]]["lane_change_completed"]]
        kept = sum(1 for r in lc if r["lane_change_completed"])
        act = [r for r in rs if acted(r)]
        fired = sum(1 for r in act if (r["override_s"] or 0.0) > 0.0)
        pct = f"{100 * avoided / need:.1f} %" if need else "-"
        print(f"| {model} | {reaction} | `{ctl}` | {len(rs)} | {need} | {avoided} ({pct}) "
              f"| {new_coll} | {c.count('needless')} | {c.count('induced')} | {viol} "
              f"| {kept}/{len(lc)} | {len(act)} | {fired} |")
        t = tot[ctl]
        t["cases"] += len(rs)
        yields = reaction in ("abort", "partial", "-")  # "-": the compliant driver
        t["need" if yields else "ny_need"] += need
        t["avoided" if yields else "ny_avoided"] += avoided
        t["coll" if yields else "ny_coll"] += new_coll
        if not yields:
            t["kept"] += kept
            t["lc"] += len(lc)
        t["bad"] += c.count("needless") + c.count("induced") + viol
    print("\n| controller | cases | abort + partial: avoided / need | their new collisions "
          "| none + resist: new collisions | lane kept | needless, induced or limit "
          "violations |")
    print("|---|---|---|---|---|---|---|")
    for ctl in sorted(tot, key=lambda c: (order.index(c) if c in order else len(order), c)):
        t = tot[ctl]
        pct = f" ({100 * t['avoided'] / t['need']:.1f} %)" if t["need"] else ""
        print(f"| `{ctl}` | {t['cases']} | {t['avoided']}/{t['need']}{pct} | {t['coll']} "
              f"| {t['ny_coll']} | {t['kept']}/{t['lc']} | {t['bad']} |")
    print(f"\nruns that raised: {errors}")


if __name__ == "__main__":
    main()
