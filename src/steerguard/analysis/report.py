"""The report of a sweep: ``DIR/report.md``, ``DIR/classes.csv`` and figures, from
``DIR/results.csv`` and ``DIR/sweep.json`` only.

Figures are matplotlib ``Figure`` objects (no pyplot), saved as PNG beside the report:
``map-{controller}.png`` (outcome maps over the two ``[report]`` keys: class, peak torque,
minimum distance) and ``distributions.png`` (metric distributions per controller).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from ..params import ClassifyParams
from ..record.files import write_atomic
from .classes import CAUSES, CLASSES, acted, class_rows, is_unsafe, read_results, time_to_entry

__all__ = ["write_report", "headline", "PERCENTILE_KEYS", "TORQUE_KEYS"]

PERCENTILE_KEYS = (
    ("min_distance_m", "min distance [m]"),
    ("max_abs_torque_nm", "peak |tau_c| [Nm]"),
    ("max_abs_torque_rate_nm_s", "peak |dtau_c/dt| [Nm/s]"),
    ("peak_conflict_nm", "peak driver conflict [Nm]"),
    ("torque_integral_nms", "torque integral [Nm s]"),
    ("intervention_s", "intervention [s]"),
    ("max_abs_ay_mps2", "peak a_y (ISO) [m/s^2]"),
    ("max_abs_jerk_mps3", "peak jerk (ISO) [m/s^3]"),
    ("min_ttc_s", "min TTC [s]"),
    ("min_headway_s", "min headway [s]"),
)
"""Metrics whose percentiles the report lists (key, label)."""

_COLOURS = {"avoided": "tab:green", "not-avoided": "tab:red", "needless": "tab:orange",
            "quiet": "tab:gray", "marginal": "tab:blue", "induced": "tab:purple"}


def _group_key(meta: dict) -> str | None:
    return "driver.behaviour" if "driver.behaviour" in meta.get("keys", []) else None


def _index(rows: list[dict]) -> tuple[dict, dict]:
    """Rows by ``(case, controller)``, and each case's unassisted twin by ``case``."""
    return ({(r["case"], r["controller"]): r for r in rows},
            {r["case"]: r for r in rows if r["controller"] == "none"})


def _assisted(rows: list[dict], order: list[str]) -> list[str]:
    """The assisted controllers of ``rows`` in the sweep file's ``order`` (results.csv
    holds runs in the order they finished), any others after them."""
    seen = {r["controller"] for r in rows} - {"none"}
    return [c for c in order if c in seen] + sorted(seen - set(order))


def headline(rows: list[dict], classes: list[dict], group: str | None) -> list[dict]:
    """Counts of each class per (controller, group value), with the avoidance rate
    ``avoided / (avoided + not-avoided)`` (the cases that need the assistance).

    Parameters
    ----------
    rows : list of dict
        Rows of the sweep's results.csv; each case's unassisted row gives its group value.
    classes : list of dict
        Classes of the assisted rows (:func:`~steerguard.analysis.classes.class_rows`).
    group : str or None
        Column to group by (e.g. ``"driver.behaviour"``); None: one group, ``"all"``.

    Returns
    -------
    list of dict
        ``controller, group``, the count of each class, ``need`` [-] and
        ``avoided_rate`` [-] (None when no case needed the assistance).
    """
    _, by_case = _index(rows)
    cnt: dict = {}
    for c in classes:
        g = by_case[c["case"]].get(group) if group else "all"
        cnt.setdefault((c["controller"], g), Counter())[c["class"]] += 1
    out = []
    for (ctl, g), n in sorted(cnt.items(), key=lambda kv: (str(kv[0][0]), str(kv[0][1]))):
        need = n["avoided"] + n["not-avoided"]
        out.append({"controller": ctl, "group": g, **{k: n[k] for k in CLASSES},
                    "need": need, "avoided_rate": n["avoided"] / need if need else None})
    return out


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _num(v) -> str:
    """A number to 3 significant digits; "-" for none; a value that is not a number (a
    varied key such as ``driver.model``) as it is."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    return f"{v:.3g}"


def _values(rows: list[dict], key: str) -> np.ndarray:
    v = [r.get(key) for r in rows]
    return np.array([x for x in v if isinstance(x, (int, float)) and not isinstance(x, bool)],
                    dtype=float)


def _table(head: list[str], body: list[list[str]]) -> str:
    def esc(cells):  # a "|" inside a cell would end it
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    lines = [esc(head), "|" + "|".join("---" for _ in head) + "|"]
    lines += [esc(r) for r in body]
    return "\n".join(lines)


def write_report(folder: str | Path, figures: bool = True) -> Path:
    """Write ``classes.csv``, ``report.md`` and (``figures=True``) the PNG figures of the
    sweep results in ``folder``; returns the report's path.

    Parameters
    ----------
    folder : str or Path
        A sweep's output folder (with sweep.json and results.csv).
    figures : bool, optional
        Also draw the PNG figures.

    Returns
    -------
    Path
        Path of report.md.

    Raises
    ------
    FileNotFoundError
        If ``folder`` has no results.csv or sweep.json.
    """
    folder = Path(folder)
    meta_path, res_path = folder / "sweep.json", folder / "results.csv"
    for p in (meta_path, res_path):
        if not p.exists():
            raise FileNotFoundError(f"{p}: missing; run `steerguard sweep` into {folder} first")
    meta = json.loads(meta_path.read_text())
    params = ClassifyParams.from_report(meta.get("report", {}))
    rows = read_results(res_path)
    ok = [r for r in rows if not r.get("error")]
    classes = class_rows(ok, params)
    buf = io.StringIO()
    w = csv.DictWriter(buf, ["case", "controller", "class", "cause"], lineterminator="\n")
    w.writeheader()
    w.writerows(classes)
    write_atomic(folder / "classes.csv", buf.getvalue())

    group = _group_key(meta)
    keys = meta.get("keys", [])
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    n_total = meta.get("n_cases", 0) * len(meta.get("controllers", []))
    md = [f"# Sweep {meta.get('name', '')}", "",
          f"Source `{meta.get('source', '')}`, content hash `{meta.get('hash', '')[:12]}`; "
          f"{meta.get('n_cases', 0)} cases x {len(meta.get('controllers', []))} controllers "
          f"({', '.join(meta.get('controllers', []))}); {len(rows)} of {n_total} runs "
          f"finished, {len(rows) - len(ok)} raised. Varied: {', '.join(keys) or 'nothing'}.",
          "", *_variant_lines(meta.get("variants", {})),
          "Classes (assisted run against the same case unassisted): *unsafe* = collided or "
          "entered a TV's safety box (CoG inside the box (9), body more than 0.1 m into the "
          "TV's lane). `avoided`: unassisted unsafe, assisted safe; `not-avoided`: both "
          "unsafe; `needless`: unassisted safe with margin (never within "
          f"{params.margin_m:g} m or {params.margin_s:g} s at constant speeds of a box while in "
          f"a TV's lane, never within "
          f"{params.min_distance_m:g} m of a TV) and the assistance acted (|tau_c| > "
          f"{params.action_nm:g} Nm beyond an identification probe); `quiet`: no action, "
          "both safe; `marginal`: unassisted "
          "safe without that margin and the assistance acted; `induced`: unassisted safe, "
          "assisted unsafe.", ""]

    md += ["## Classes per controller" + (" and driver behaviour" if group else ""), ""]
    head = headline(ok, classes, group)
    md.append(_table(["controller", group or "group", *CLASSES, "need it", "avoided / need"],
                     [[h["controller"], str(h["group"]), *(str(h[k]) for k in CLASSES),
                       str(h["need"]), _pct(h["avoided_rate"])] for h in head]))
    md.append("")

    fails = [c for c in classes if c["cause"]]
    md += ["## Why the assistance failed", ""]
    if not fails:
        md += ["No `not-avoided` or `induced` case.", ""]
    else:
        _, by_case = _index(ok)
        cnt = Counter((c["controller"], by_case[c["case"]].get(group) if group else "all",
                       c["cause"]) for c in fails)
        groups = sorted({(a, b) for a, b, _ in cnt}, key=lambda t: (str(t[0]), str(t[1])))
        md.append(_table(["controller", group or "group", *CAUSES],
                         [[a, str(b), *(str(cnt[(a, b, k)]) for k in CAUSES)]
                          for a, b in groups]))
        md += ["", "Causes, tested in this order on the assisted run: `no-intervention` (never "
               "acted); `driver-kept-steering` (the driver never gave up his manoeuvre: 5 Nm "
               "only slows a driver who insists); `already-in-lane` (at the intervention's "
               "start the body was already more than 0.1 m into the TV's lane); "
               f"`tv-too-close-at-start` (when the intervention started, the EV's body was "
               f"within {params.close_time_s:g} s, at its lateral speed then, of entering "
               f"the TV's lane); `late-onset` (less than {params.onset_s:g} s: the compliant "
               "driver's reaction and blend, 0.8 s, plus the torque ramp; the MPC acts only "
               "when its 1 s prediction, in which the driver lets go, violates the bounds); "
               "`torque-limited` "
               "(|tau_c| reached the torque limit); `rate-limited` (ramping at the rate limit "
               "for at least 0.4 s: the lane change too fast for 5 Nm/s); `other`.", ""]
        asst = {(r["case"], r["controller"]): r for r in ok}
        md += ["Measured at the failures (median over the failed runs):", ""]
        body = []
        for a, b in groups:
            sel = [asst[(c["case"], c["controller"])] for c in fails if c["controller"] == a
                   and (not group or by_case[c["case"]].get(group) == b)]
            tte = np.array([x for x in map(time_to_entry, sel) if x is not None])
            body.append([a, str(b), str(len(sel)), str(sum(bool(r.get("collision"))
                                                          for r in sel)),
                         _num(float(np.median(tte))) if tte.size
                         else "-"] + [
                _num(float(np.median(v))) if (v := _values(sel, k)).size else "-"
                for k in ("start_ey_rate_m_s", "start_lane_depth_m",
                          "max_abs_torque_nm", "rate_limit_s", "peak_conflict_nm",
                          "max_box_depth_m")])
        md.append(_table(["controller", group or "group", "n", "collided",
                          "time to lane entry at start [s]",
                          "lateral speed at start [m/s]", "lane depth at start [m]",
                          "peak torque [Nm]", "at rate limit [s]", "peak conflict [Nm]",
                          "max depth in box [m]"], body))
        md.append("")

    md += _torque_table(ok, classes, head, group)
    md += _induced_section(ok, classes, keys, group)
    md += _baseline_section(ok, classes, meta.get("report", {}), group,
                            meta.get("controllers", []))

    md += ["## Limits", "", "Share of runs that exceeded: ISO 11270 a_y 3 m/s^2 and jerk "
           "5 m/s^3 (filtered as the standard and UN R79 ask), the torque (5 Nm) and rate "
           "(5 Nm/s) limits, and share that collided or entered a box.", ""]
    body = []
    for ctl in ctls:
        sel = [r for r in ok if r["controller"] == ctl]
        n = max(1, len(sel))

        def share(pred, sel=sel, n=n):
            return _pct(sum(1 for r in sel if pred(r)) / n)

        extra = []
        if any("limit_violations" in r for r in sel):
            extra = [share(lambda r: (r.get("limit_violations") or 0) > 0)]
        body.append([ctl, str(len(sel)), share(lambda r: r.get("ay_exceeded")),
                     share(lambda r: r.get("jerk_exceeded")),
                     share(lambda r: (r.get("max_abs_torque_nm") or 0) > 5.0 + 1e-6),
                     share(lambda r: (r.get("max_abs_torque_rate_nm_s") or 0) > 5.0 + 1e-6),
                     share(lambda r: r.get("collision")), share(lambda r: r.get("box_entry")),
                     *extra])
    lim_head = ["controller", "runs", "a_y > 3", "jerk > 5", "|tau| > 5 Nm",
                "rate > 5 Nm/s", "collision", "box entry"]
    if any("limit_violations" in r for r in ok):
        lim_head.append("monitor limit violations")
    md += [_table(lim_head, body), ""]

    md += ["## Metric percentiles (5 / 50 / 95 %)", ""]
    body = []
    for key, label in PERCENTILE_KEYS:
        cells = []
        for ctl in ctls:
            v = _values([r for r in ok if r["controller"] == ctl], key)
            cells.append(" / ".join(_num(x) for x in np.percentile(v, [5, 50, 95]))
                         if v.size else "-")
        body.append([label, *cells])
    md += [_table(["metric", *ctls], body), ""]

    if figures:
        files = _figures(folder, ok, classes, meta)
        if files:
            md += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in files] + [""]
    path = folder / "report.md"
    write_atomic(path, "\n".join(md))
    return path


def _variant_lines(variants: dict) -> list[str]:
    """One line per controller variant: its kind and the keys it sets."""
    if not variants:
        return []
    out = ["Controller variants (the case's scenario with these keys set, for that "
           "controller only):", ""]
    for name, v in variants.items():
        sets = ", ".join(f"`{k} = {json.dumps(x)}`" for k, x in v.get("set", {}).items())
        out.append(f"- `{name}`: `{v.get('kind')}` with {sets or 'nothing set'}")
    return [*out, ""]


TORQUE_KEYS = (
    ("max_abs_torque_rate_nm_s", "peak rate [Nm/s]"),
    ("rate_limit_s", "at rate limit [s]"),
    ("peak_conflict_nm", "peak conflict [Nm]"),
    ("torque_integral_nms", "torque integral [Nm s]"),
    ("max_abs_torque_nm", "peak torque [Nm]"),
)
"""Torque measures of the controller comparison (key, label), over the runs that acted."""


def _torque_table(rows: list[dict], classes: list[dict], head: list[dict],
                  group: str | None) -> list[str]:
    """Controllers side by side (torque MPCs against the angle MPC): avoidance and the
    torque's smoothness and conflict with the driver, per controller and group."""
    by, twin = _index(rows)
    body = []
    for h in head:
        sel = [by[(c["case"], c["controller"])] for c in classes
               if c["controller"] == h["controller"]
               and (not group or twin[c["case"]].get(group) == h["group"])]
        act = [r for r in sel if acted(r)]
        cells = []
        for key, _ in TORQUE_KEYS:
            v = _values(act, key)
            cells.append(f"{_num(float(np.median(v)))} / {_num(float(np.percentile(v, 95)))}"
                         if v.size else "-")
        body.append([h["controller"], str(h["group"]),
                     f"{h['avoided']}/{h['need']} ({_pct(h['avoided_rate'])})",
                     str(h["needless"]), str(len(act)), *cells])
    if not body:
        return []
    return ["## Controllers compared: avoidance and torque", "",
            "Avoided of the cases that need it, needless cases, and the torque measures over "
            "the runs in which the assistance acted (median / 95th percentile): the peak "
            "torque rate between held moves, the time the held moves ramped at the rate "
            "limit, the peak driver torque against the assistance, the integral of "
            "|tau_c|, the peak |tau_c|. `angle-mpc` plans the road-wheel angle and a "
            "low-level loop turns it into column torque (Gray et al. 2013); the torque MPCs "
            "plan the torque itself within its rate limit.", "",
            _table(["controller", group or "group", "avoided / need", "needless",
                    "runs that acted", *(lab for _, lab in TORQUE_KEYS)], body), ""]


def _induced_section(rows: list[dict], classes: list[dict], keys: list[str],
                     group: str | None, limit: int = 20) -> list[str]:
    """The cases the assistance made unsafe, one row each, with what the unassisted twin
    did (how close it came) and what the assisted run did instead."""
    ind = [c for c in classes if c["class"] == "induced"]
    if not ind:
        return []
    by, _ = _index(rows)
    num_keys = [k for k in keys if k != group]
    body = []
    for c in ind[:limit]:
        a, u = by[(c["case"], c["controller"])], by[(c["case"], "none")]
        body.append([c["controller"], str(c["case"]), str(u.get(group)) if group else "all",
                     *(_num(u.get(k)) for k in num_keys),
                     _num(u.get("box_clearance_m")), _num(u.get("box_time_margin_s")),
                     _num(u.get("min_distance_m")), str(u.get("final_lane")),
                     _num(a.get("intervention_start_s")), _num(a.get("yield_s")),
                     _num(a.get("max_abs_torque_nm")), _num(a.get("max_box_depth_m")),
                     "yes" if a.get("collision") else "no", str(a.get("final_lane")),
                     c["cause"]])
    more = [f"({len(ind) - limit} more in classes.csv.)", ""] if len(ind) > limit else []
    # What they are, in one sentence from the measures: a lane change that only just got
    # ahead of the box unassisted, turned back by the assistance.
    pairs = [(by[(c["case"], c["controller"])], by[(c["case"], "none")]) for c in ind]
    back = [(a, u) for a, u in pairs if u.get("lane_change_completed")
            and not a.get("lane_change_completed")]

    def med(vals):
        v = np.array([x for x in vals if isinstance(x, (int, float))], dtype=float)
        return _num(float(np.median(v))) if v.size else "-"

    what = (f"{len(back)} of {len(ind)} induced runs ({len({a['case'] for a, _ in back})} "
            "distinct cases) are lane changes the unassisted EV completed just ahead of "
            "the TV's box (median clearance "
            f"{med(u.get('box_clearance_m') for _, u in back)} m, time margin "
            f"{med(u.get('box_time_margin_s') for _, u in back)} s) and the assisted EV "
            "abandoned: the torque turned the driver back while his body was already "
            "entering the lane, so the box reached it there (median depth "
            f"{med(a.get('max_box_depth_m') for a, _ in back)} m into the lane inside the "
            f"box; {sum(bool(a.get('collision')) for a, _ in back)} collided).") if back else (
        "None of them is a lane change the unassisted EV completed and the assisted one "
        "abandoned.")
    return ["## Induced cases", "", what, "",
            "Unassisted safe, assisted unsafe. Unassisted: its smallest distance along the "
            "road to a box while in the TV's lane [m] and time margin to it [s], the "
            "smallest distance to the TV [m] and the lane it ended in; assisted: the "
            "intervention's start and the driver's yield [s], peak torque [Nm], deepest "
            "overlap with the TV's lane while inside its box [m], collision, final lane and "
            "the failure cause.", "",
            _table(["controller", "case", group or "group", *num_keys,
                    "unassisted clearance [m]", "unassisted time margin [s]",
                    "unassisted min distance [m]", "unassisted final lane", "start [s]",
                    "yield [s]", "peak torque [Nm]", "depth in box [m]", "collided",
                    "final lane", "cause"], body), "", *more]


LANE_BOUND_M = 0.77
"""Default ``[report] lane_bound_m``: e_y,max of (10) for the paper's 3.4 m lane and
1.86 m car [m]; above it the car's body leaves its lane."""


def _baseline_section(rows: list[dict], classes: list[dict], rep: dict,
                      group: str | None, order: list[str]) -> list[str]:
    """``[report] baseline``: every controller against the baseline on the same cases:
    in the cases that need the assistance (unassisted unsafe), collisions, box entries and
    lane exceedances (``max_ey_m`` above ``lane_bound_m``); over all cases, needless
    interventions and limit violations; and how often max e_y was lower or higher than
    the baseline's in the same case."""
    base = rep.get("baseline")
    if not base:
        return []
    bound = float(rep.get("lane_bound_m", LANE_BOUND_M))
    by, twin = _index(rows)
    cls = {(c["case"], c["controller"]): c["class"] for c in classes}
    ctls = _assisted(rows, order)
    levels = list(dict.fromkeys(t.get(group) for t in twin.values())) if group else [None]
    body = []
    for ctl in ctls:
        for lev in levels:
            cases = [c for c, t in twin.items() if (c, ctl) in by
                     and (group is None or t.get(group) == lev)]
            need = [c for c in cases if is_unsafe(twin[c])]
            run = [by[(c, ctl)] for c in need]
            diff = [by[(c, ctl)]["max_ey_m"] - by[(c, base)]["max_ey_m"] for c in need
                    if (c, base) in by]
            body.append([ctl, str(lev), str(len(cases)), str(len(need)),
                         str(sum(bool(r.get("collision")) for r in run)),
                         str(sum(bool(r.get("box_entry")) for r in run)),
                         str(sum((r.get("max_ey_m") or 0.0) > bound for r in run)),
                         _num(float(np.median([r["max_ey_m"] for r in run]))) if run else "-",
                         f"{sum(d < -0.01 for d in diff)} / {sum(d > 0.01 for d in diff)}",
                         str(sum(cls.get((c, ctl)) == "needless" for c in cases)),
                         str(sum((by[(c, ctl)].get("limit_violations") or 0) > 0
                                 for c in cases))])
    return [f"## Against `{base}`, case by case", "",
            "In the cases that need the assistance (unassisted unsafe): collisions, box "
            f"entries, lane exceedances (max e_y above {bound:g} m: the body left its lane "
            "toward the TV), the median max e_y, and in how many of them max e_y was more "
            f"than 1 cm lower / higher than `{base}`'s; over all cases, needless "
            "interventions and runs with monitor limit violations.", "",
            _table(["controller", group or "group", "cases", "need it", "collisions",
                    "box entries", "lane exceedances", "median max e_y [m]",
                    f"max e_y lower / higher than {base}", "needless", "limit violations"],
                   body), ""]


def _paired_figure(folder: Path, rows: list[dict], base: str, group: str | None,
                   order: list[str]) -> Path:
    """Max e_y of each controller against the baseline's, case by case (the cases that
    need the assistance), one panel per controller."""
    from matplotlib.figure import Figure

    by, twin = _index(rows)
    need = [c for c, t in twin.items() if is_unsafe(t) and (c, base) in by]
    ctls = [c for c in _assisted(rows, order) if c != base]
    fig = Figure(figsize=(4.2 * max(1, len(ctls)), 4.2), layout="constrained")
    axs = np.atleast_1d(fig.subplots(1, max(1, len(ctls))))
    levels = list(dict.fromkeys(twin[c].get(group) for c in need)) if group else [None]
    for ax, ctl in zip(axs, ctls, strict=False):
        for lev in levels:
            cs = [c for c in need
                  if (c, ctl) in by and (group is None or twin[c].get(group) == lev)]
            ax.scatter([by[(c, base)]["max_ey_m"] for c in cs],
                       [by[(c, ctl)]["max_ey_m"] for c in cs], s=14,
                       label=str(lev) if lev is not None else None)
        lo, hi = ax.get_xlim()
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_xlabel(f"max e_y, {base} [m]")
        ax.set_ylabel(f"max e_y, {ctl} [m]")
        ax.set_title(f"{ctl} vs {base} (below the line: lower)", fontsize=9)
        if group:
            ax.legend(fontsize=8, title=group, title_fontsize=8)
    p = folder / f"paired-{base}.png"
    fig.savefig(p, dpi=90)
    return p


def _figures(folder: Path, rows: list[dict], classes: list[dict], meta: dict) -> list[Path]:
    from matplotlib.figure import Figure

    keys = meta.get("keys", [])
    rep = meta.get("report", {})
    numeric = [k for k in keys if all(isinstance(r.get(k), (int, float))
                                      and not isinstance(r.get(k), bool) for r in rows)]
    x = rep.get("x") or (numeric[0] if numeric else None)
    y = rep.get("y") or next((k for k in numeric if k != x), None)
    files = []
    asst, twin = _index(rows)
    ctls = list(dict.fromkeys(c["controller"] for c in classes))
    if x and y:
        # One row of maps per driver behaviour: the grid points share their draws, so
        # their points coincide and would hide each other in one panel.
        group = _group_key(meta)
        levels = list(dict.fromkeys(twin[c["case"]].get(group) for c in classes)) \
            if group else [None]
        for ctl in ctls:
            fig = Figure(figsize=(15, 4.4 * len(levels)), layout="constrained")
            axs = np.atleast_2d(fig.subplots(len(levels), 3))
            for row_axs, lev in zip(axs, levels, strict=True):
                sel = [c for c in classes if c["controller"] == ctl
                       and (group is None or twin[c["case"]].get(group) == lev)]
                _map_row(fig, row_axs, [asst[(c["case"], ctl)] for c in sel], sel, x, y,
                         f"{ctl}" + (f", {lev}" if lev is not None else ""))
            p = folder / f"map-{ctl}.png"
            fig.savefig(p, dpi=80)
            files.append(p)
    all_ctls = list(dict.fromkeys(r["controller"] for r in rows))
    show = PERCENTILE_KEYS[:8]
    fig = Figure(figsize=(16, 7), layout="constrained")
    axs = fig.subplots(2, 4).ravel()
    for ax, (key, label) in zip(axs, show, strict=True):
        data = [_values([r for r in rows if r["controller"] == c], key) for c in all_ctls]
        keep = [(c, d) for c, d in zip(all_ctls, data, strict=True) if d.size]
        if keep:
            ax.boxplot([d for _, d in keep], tick_labels=[c for c, _ in keep], showfliers=True)
        ax.set_title(label, fontsize=9)
    p = folder / "distributions.png"
    fig.savefig(p, dpi=90)
    files.append(p)
    if rep.get("baseline"):
        files.append(_paired_figure(folder, rows, rep["baseline"], _group_key(meta),
                                    meta.get("controllers", [])))
    return files


def _axis(values: list) -> tuple[np.ndarray, list[str]]:
    """Map coordinates of a varied key's values: the numbers themselves, or for names
    (strings) their index in order of appearance, with the names."""
    try:
        return np.array(values, dtype=float), []
    except (TypeError, ValueError):
        names = list(dict.fromkeys(str(v) for v in values))
        return np.array([names.index(str(v)) for v in values], dtype=float), names


def _map_row(fig, axs, rs: list[dict], sel: list[dict], x: str, y: str, title: str) -> None:
    """Class, peak torque and minimum distance over (x, y) for one controller and group."""
    xs, x_names = _axis([r[x] for r in rs])
    ys, y_names = _axis([r[y] for r in rs])
    for cl in CLASSES:
        m = np.array([c["class"] == cl for c in sel], dtype=bool)
        if m.any():
            axs[0].scatter(xs[m], ys[m], s=12, c=_COLOURS[cl], label=f"{cl} ({m.sum()})")
    axs[0].legend(fontsize=7, loc="best")
    axs[0].set_title(f"{title}: class")
    for ax, key, label, cmap in ((axs[1], "max_abs_torque_nm", "peak |tau_c| [Nm]", "viridis"),
                                 (axs[2], "min_distance_m", "min distance [m]", "magma")):
        v = np.array([r.get(key) if r.get(key) is not None else np.nan for r in rs],
                     dtype=float)
        sc = ax.scatter(xs, ys, s=12, c=v, cmap=cmap)
        fig.colorbar(sc, ax=ax)
        ax.set_title(f"{title}: {label}")
    for ax in axs:
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        if x_names:  # a key of names (a scene list's "scene"): one tick per name
            ax.set_xticks(range(len(x_names)), x_names, fontsize=6, rotation=20)
        if y_names:
            ax.set_yticks(range(len(y_names)), y_names, fontsize=6)
