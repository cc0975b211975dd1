"""Figures of a run, as the paper shows them (Ercan et al., AVEC'16, Figs. 4-7), and an
animated top view.

Every function takes one or several :class:`~steerguard.record.log.RunLog` (the only input
of plots, docs/architecture.md, habit 7) and returns a :class:`matplotlib.figure.Figure` built
without pyplot: nothing here selects a backend, opens a window or calls ``show()``, so the module
is safe on a headless machine and inside a user's own pyplot session.

``runs`` may be a single RunLog, a sequence of RunLogs or a mapping ``label -> RunLog``
(e.g. ``{"assisted": a, "unassisted": b}``); the first run is the *primary* one (its
predictions, TVs and safety box are drawn in the top view). Logs without plans (the
"none" controller) are drawn without predictions.

The parameters come from the run's record (``log.record.scenario``); a log made by hand
from a meta dict has the meta's parameter tables and the defaults elsewhere.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from ..control.constraints import box_extent, predict_targets
from ..models.augmented import euler_step
from ..params import IDMParams, MPCParams, RoadParams, SafetyParams, SteeringParams, VehicleParams
from ..record.files import replace_with
from ..record.log import RunLog
from ..road import body_span, has_lane, lane_of, lane_span
from ..state import STATE_FIELDS, TargetObservation, X

__all__ = [
    "plot_lateral",
    "plot_torque",
    "plot_top_view",
    "plot_steering",
    "animate_top_view",
    "plot_folder",
    "snapshot_time",
    "FIGURE_FILES",
]

FIGURE_FILES = ("lateral.png", "torque.png", "top_view.png", "steering.png", "top_view.gif")
"""Files :func:`plot_folder` writes, in this order."""

# Measured trace colour and open-loop prediction colour of the k-th run.
_RUN_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown")
_PRED_COLOURS = ("tab:red", "tab:olive", "tab:cyan", "tab:pink", "tab:gray")
_TV_COLOUR = "tab:green"
_TORQUE_ACTIVE = 0.05  # Nm; below this the corrective torque counts as "off"
_NEAR_TV = 50.0  # m; a TV further away (CoG to CoG) is no reason to show a moment


# --------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class _Params:
    vehicle: VehicleParams
    steering: SteeringParams
    mpc: MPCParams
    road: RoadParams
    safety: SafetyParams
    idm: IDMParams


def _params(log: RunLog) -> _Params:
    sc = log.record.scenario  # what ran (a hand-made log's record: its meta, defaults)
    return _Params(sc.vehicle, sc.steering, sc.mpc, sc.road, sc.safety, sc.idm)


def _label_of(log: RunLog) -> str:
    kind = log.record.controller
    if kind in ("", "none"):
        return "unassisted" if kind == "none" else "run"
    return f"assisted ({kind})"


def _as_runs(runs) -> dict[str, RunLog]:
    """Normalise ``runs`` to an ordered ``label -> RunLog`` mapping."""
    if isinstance(runs, RunLog):
        out = {_label_of(runs): runs}
    elif isinstance(runs, Mapping):
        out = {str(k): v for k, v in runs.items()}
    elif isinstance(runs, Sequence):
        out = {}
        for log in runs:
            lab = _label_of(log)
            n, k = lab, 2
            while n in out:
                n, k = f"{lab} {k}", k + 1
            out[n] = log
    else:
        raise TypeError(f"runs: expected a RunLog, a sequence or a mapping of them, "
                        f"got {type(runs).__name__}")
    if not out:
        raise ValueError("runs: no run given")
    for k, v in out.items():
        if not isinstance(v, RunLog):
            raise TypeError(f"runs[{k!r}]: expected a RunLog, got {type(v).__name__}")
    return out


def _has_plans(log: RunLog) -> bool:
    return log.plan_t.size > 0 and log.plan_x.ndim == 3 and log.plan_x.shape[1] > 0


def _plan_times(log: RunLog, Ts: float) -> np.ndarray:
    """Time of each prediction index, (S, N+1) [s]."""
    n1 = log.plan_x.shape[1]
    return log.plan_t[:, None] + Ts * np.arange(n1)[None, :]


def _scenario(runs: dict[str, RunLog]) -> str:
    names = {r.record.scenario.name for r in runs.values()} - {""}
    return ", ".join(sorted(names))


def _new_figure(width: float, height: float, nrows: int = 1, height_ratios=None):
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=nrows > 1, squeeze=False,
                        gridspec_kw={"height_ratios": height_ratios} if height_ratios else None)
    return fig, list(axes[:, 0])


def _title(fig: Figure, what: str, runs: dict[str, RunLog]) -> None:
    sc = _scenario(runs)
    fig.suptitle(f"{what}" + (f" - scenario '{sc}'" if sc else ""), fontsize=11)


def _lane_markings(road: RoadParams) -> tuple[list[float], list[float]]:
    """Lateral offsets [m] of the road edges (solid) and of lane dividers (dashed)."""
    w = road.lane_width
    edges = [-(road.lanes_right + 0.5) * w, (road.lanes_left + 0.5) * w]
    dividers = [(k + 0.5) * w for k in range(-road.lanes_right, road.lanes_left)]
    return edges, dividers


def _time_limits(ax, runs: dict[str, RunLog]) -> None:
    t0 = min(float(r.t[0]) for r in runs.values() if r.t.size)
    t1 = max(float(r.t[-1]) for r in runs.values() if r.t.size)
    if t1 > t0:
        ax.set_xlim(t0, t1)


def _colours(k: int) -> tuple[str, str]:
    """Measured-trace and prediction colours of the k-th run."""
    return _RUN_COLOURS[k % 5], _PRED_COLOURS[k % 5]


def _state_and_predictions(ax, runs: dict[str, RunLog], index: int) -> list[np.ndarray]:
    """Per run, each open-loop prediction of state ``index`` (thin) and the measured trace
    (thick); returns the predictions drawn, one (n_solves, N+1) array per run with plans."""
    drawn = []
    for k, (label, log) in enumerate(runs.items()):
        c, cp = _colours(k)
        if _has_plans(log):
            tp = _plan_times(log, _params(log).mpc.Ts)
            y = log.plan_x[:, :, index]
            for j in range(len(log.plan_t)):
                ax.plot(tp[j], y[j], color=cp, lw=0.8, alpha=0.75, zorder=2, gid="prediction",
                        label=f"OL predictions ({label})" if j == 0 else None)
            drawn.append(y)
        ax.plot(log.t, log.x[:, index], color=c, lw=2.0, zorder=3,
                label=f"measurement ({label})")
    return drawn


def _finish_time_axes(ax, runs: dict[str, RunLog], index: int) -> None:
    """Time limits and labels, grid and legend of an axes of state ``index`` over time."""
    _time_limits(ax, runs)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(STATE_FIELDS[index].label)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


# --------------------------------------------------------------------------- Fig. 4
def plot_lateral(runs) -> Figure:
    """Lateral position e_y over time with the controller's open-loop predictions (Fig. 4).

    Parameters
    ----------
    runs : RunLog, sequence of RunLog or mapping label -> RunLog
        The runs to draw together; the first one's road sets the lane boundaries.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: time [s] against e_y [m] (lateral offset of the EV's CoG from its
        starting-lane centre, positive to the left); per run the measured trace (thick)
        and, if it has plans, each prediction e_y(t_j + i Ts | t_j), i = 0..N (thin);
        lane boundaries (road edges solid, lane dividers dashed) and the in-lane bounds
        of eq. (10) (dotted).
    """
    runs = _as_runs(runs)
    fig, (ax,) = _new_figure(8.0, 4.0)
    first = next(iter(runs.values()))
    p0 = _params(first)
    edges, dividers = _lane_markings(p0.road)
    narrow = 0.5 * (p0.road.lane_width - p0.vehicle.width) - p0.safety.margin
    lo = min(float(np.nanmin(r.x[:, X.EY])) for r in runs.values())
    hi = max(float(np.nanmax(r.x[:, X.EY])) for r in runs.values())
    for ey in _state_and_predictions(ax, runs, X.EY):
        lo, hi = min(lo, float(np.nanmin(ey))), max(hi, float(np.nanmax(ey)))
    pad = 0.15 * max(hi - lo, 0.5)
    ylo, yhi = lo - pad, hi + pad
    for e in edges:
        if ylo - 1.0 <= e <= yhi + 1.0:
            ax.axhline(e, color="k", lw=1.2, zorder=1)
    first_div = True
    for d in dividers:
        if ylo - 1.0 <= d <= yhi + 1.0:
            ax.axhline(d, color="k", lw=1.0, ls="--", zorder=1,
                       label="lane boundary" if first_div else None)
            first_div = False
    for b, lab in ((narrow, "in-lane bounds (10)"), (-narrow, None)):
        ax.axhline(b, color="0.4", lw=0.9, ls=":", zorder=1, label=lab)
    ax.set_ylim(min(ylo, -narrow - 0.1), max(yhi, narrow + 0.1))
    _finish_time_axes(ax, runs, X.EY)
    _title(fig, "Lateral position and open-loop predictions", runs)
    return fig


# --------------------------------------------------------------------------- Fig. 5
def _step_xy(t0: float, u: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold staircase of the planned moves u_0..u_{N-1} from t0 [s]."""
    tt = t0 + Ts * np.arange(len(u) + 1)
    return tt, np.append(u, u[-1])


def plot_torque(runs) -> Figure:
    """Corrective torque with the predicted torque sequences (Fig. 5), driver torque below.

    Parameters
    ----------
    runs : RunLog, sequence of RunLog or mapping label -> RunLog
        The runs to draw together.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing time [s]: top, the applied corrective torque tau_c [Nm] per run
        (thick) with each open-loop sequence u_0..u_{N-1} as a staircase (thin) and the
        limits tau_min, tau_max of (13c) dashed; bottom, the driver torque tau_d [Nm] as
        the EPS torque sensor measures it.
    """
    runs = _as_runs(runs)
    fig, (ax, axd) = _new_figure(8.0, 5.5, nrows=2, height_ratios=[2.2, 1.0])
    first_lim = True
    for k, (label, log) in enumerate(runs.items()):
        c, cp = _colours(k)
        p = _params(log)
        if _has_plans(log) and log.plan_u.size:
            for j in range(len(log.plan_t)):
                tt, uu = _step_xy(float(log.plan_t[j]), log.plan_u[j], p.mpc.Ts)
                ax.step(tt, uu, where="post", color=cp, lw=0.8, alpha=0.75, zorder=2,
                        gid="prediction",
                        label=f"OL sequences ({label})" if j == 0 else None)
        ax.plot(log.t, log.tau_c, color=c, lw=2.0, zorder=3, label=f"applied ({label})")
        axd.plot(log.t, log.tau_d, color=c, lw=1.5, label=label)
        if first_lim:
            for v, lab in ((p.mpc.tau_min, "limits (13c)"), (p.mpc.tau_max, None)):
                ax.axhline(v, color="k", lw=1.0, ls="--", label=lab)
            first_lim = False
    ax.set_ylabel(r"corrective torque $\tau_c$ [Nm]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    axd.set_ylabel(r"driver torque $\tau_d$ [Nm]")
    axd.set_xlabel("time [s]")
    axd.grid(True, alpha=0.3)
    axd.axhline(0.0, color="k", lw=0.6)
    if len(runs) > 1:
        axd.legend(loc="best", fontsize=8)
    _time_limits(axd, runs)
    _title(fig, "Corrective torque and open-loop sequences", runs)
    return fig


# --------------------------------------------------------------------------- Fig. 7
def plot_steering(runs) -> Figure:
    """Steering-wheel angle with the predicted angles of the plans (Fig. 7): one axes,
    time [s] against the steering-wheel angle theta [rad] per run (thick) and, for runs
    with plans, each predicted theta(t_j + i Ts | t_j), i = 0..N (thin).

    Parameters
    ----------
    runs : RunLog, sequence of RunLog or mapping label -> RunLog
        The runs to draw in one figure, which is returned.
    """
    runs = _as_runs(runs)
    fig, (ax,) = _new_figure(8.0, 4.0)
    _state_and_predictions(ax, runs, X.THETA)
    ax.axhline(0.0, color="k", lw=0.6)
    _finish_time_axes(ax, runs, X.THETA)
    _title(fig, "Steering-wheel angle and open-loop predictions", runs)
    return fig


# --------------------------------------------------------------------------- Fig. 6
def _interp(log: RunLog, t: float, y: np.ndarray) -> float:
    return float(np.interp(t, log.t, y))


def _solve_index(log: RunLog, t: float) -> int | None:
    """Index of the last solve at or before ``t`` [s], or None."""
    if not _has_plans(log):
        return None
    j = int(np.searchsorted(log.plan_t, t + 1e-9, side="right")) - 1
    return j if j >= 0 else None


def _tightened(log: RunLog, p: _Params) -> np.ndarray:
    """Per solve: whether a safety box narrowed the bounds somewhere over the horizon."""
    if not _has_plans(log) or log.plan_ey_max.size == 0:
        return np.zeros(len(log.plan_t), dtype=bool)
    w = p.road.lane_width
    narrow = 0.5 * (w - p.vehicle.width) - p.safety.margin
    out = np.zeros(len(log.plan_t), dtype=bool)
    for j in range(len(log.plan_t)):
        home = lane_of(p.road, float(log.plan_x[j, 0, X.EY]), float(log.plan_x[j, 0, X.S]))
        if p.road.profile is None:
            c = home * w
            hi = log.plan_ey_max[j, 1:] - c <= narrow + 1e-6
            lo = c - log.plan_ey_min[j, 1:] <= narrow + 1e-6
        else:  # the home lane's own edges at the predicted s (10)
            r, left = lane_span(p.road, home, log.plan_x[j, 1:, X.S])
            inset = 0.5 * p.vehicle.width + p.safety.margin
            hi = log.plan_ey_max[j, 1:] <= left - inset + 1e-6
            lo = log.plan_ey_min[j, 1:] >= r + inset - 1e-6
        out[j] = (has_lane(p.road, home + 1) and bool(np.any(hi))) or (
            has_lane(p.road, home - 1) and bool(np.any(lo)))
    return out


def snapshot_time(runs) -> float:
    """The moment the top view shows by default [s].

    Of the primary (first) run: the last solve at or before the peak |tau_c| when the
    controller intervened (|tau_c| > 0.05 Nm, the paper's Fig. 6 is at its peak); else the
    first solve whose bounds a safety box tightened; else the moment a TV is nearest
    (CoG to CoG) if it comes within 50 m; else the moment the EV moves sideways fastest
    (mid lane change); else the middle of the run.

    Parameters
    ----------
    runs : RunLog, sequence of RunLog or mapping label -> RunLog

    Returns
    -------
    float
        Time [s].
    """
    runs = _as_runs(runs)
    log = next(iter(runs.values()))
    p = _params(log)
    a = np.abs(np.nan_to_num(log.tau_c))
    if a.size and a.max() > _TORQUE_ACTIVE:
        t = float(log.t[int(np.argmax(a))])
        j = _solve_index(log, t)
        return float(log.plan_t[j]) if j is not None else t
    tight = _tightened(log, p)
    if tight.any():
        return float(log.plan_t[int(np.argmax(tight))])
    if log.n_tv:
        d = np.abs(log.tv_s - log.x[:, [X.S]]).min(axis=1)
        if np.nanmin(d) < _NEAR_TV:
            return float(log.t[int(np.nanargmin(d))])
    if log.t.size > 1:
        rate = np.abs(np.gradient(log.x[:, X.EY], log.t))
        if np.nanmax(rate) > 0.05:
            return float(log.t[int(np.nanargmax(rate))])
    return float(log.t[len(log.t) // 2]) if log.t.size else 0.0


def _car_corners(s: float, ey: float, heading: float, length: float, width: float):
    """Corners [m] of a car body at CoG (s, ey) with heading ``heading`` [rad] to the road."""
    c, sn = math.cos(heading), math.sin(heading)
    hl, hw = 0.5 * length, 0.5 * width
    pts = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
    return np.array([(s + x * c - y * sn, ey + x * sn + y * c) for x, y in pts])


def _zero_torque_rollout(log: RunLog, j: int, p: _Params) -> np.ndarray:
    """Controller-model prediction from the state of solve j with u = 0, (N+1, NX)."""
    N = log.plan_x.shape[1] - 1
    z = np.array(log.plan_x[j, 0], dtype=float)
    out = [z]
    for _ in range(N):
        z = np.asarray(euler_step(z, 0.0, p.road.curvature, p.mpc.Ts, p.vehicle, p.steering),
                       dtype=float)
        out.append(z)
    return np.array(out)


class _TopView:
    """Artists of a top view on one axes, updated for any time t (shared by the still
    figure and the animation).

    With ``relative`` the longitudinal axis is s - s_EV(t) [m] with fixed limits, so that
    only the moving artists change from frame to frame (the animation blits them over a
    background drawn once); otherwise it is s [m] with limits following the EV.
    """

    def __init__(self, ax, runs: dict[str, RunLog], relative: bool = False):
        self.ax, self.runs, self.relative = ax, runs, relative
        self.primary = runs[next(iter(runs))]
        self.p = _params(self.primary)
        road, w = self.p.road, self.p.road.lane_width
        self.N = self.primary.plan_x.shape[1] - 1 if _has_plans(self.primary) else self.p.mpc.N
        self.dynamic: list = []
        dyn = self.dynamic.append
        if relative:
            s_lo, s_hi = -1e4, 1e4
        else:
            s_all = np.concatenate([r.x[:, X.S] for r in runs.values()]
                                   + [r.tv_s.ravel() for r in runs.values()])
            s_lo, s_hi = float(np.nanmin(s_all)) - 200.0, float(np.nanmax(s_all)) + 200.0
        edges, dividers = _lane_markings(road)
        self._lines: list = []  # a road profile's lane lines, moved with the EV if relative
        if road.profile is None:
            ax.fill_between([s_lo, s_hi], edges[0], edges[1], color="0.93", zorder=0)
            for e in edges:
                ax.plot([s_lo, s_hi], [e, e], color="k", lw=1.5, zorder=1)
            for d in dividers:
                ax.plot([s_lo, s_hi], [d, d], color="k", lw=1.0, ls=(0, (8, 6)), zorder=1)
            ax.set_ylim(edges[0] - 0.4, edges[1] + 0.4)
        else:  # the lane boundaries along s, edges solid, dividers dashed
            ps, _, pb = road.profile.arrays()
            self._road_s, self._road_b = ps, pb
            for i in range(pb.shape[0]):
                edge = i in (0, pb.shape[0] - 1)
                self._lines.append(ax.plot(ps, pb[i], color="k", lw=1.5 if edge else 1.0,
                                           ls="-" if edge else (0, (8, 6)), zorder=1)[0])
            ax.set_ylim(float(pb[0].min()) - 0.4, float(pb[-1].max()) + 0.4)
            if relative:
                self.dynamic.extend(self._lines)

        def poly(**kw):
            return ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, **kw))

        # Primary run: TVs with their safety boxes and predicted paths.
        self.tv_body, self.tv_pred, self.tv_end, self.tv_box = [], [], [], []
        for i in range(self.primary.n_tv):
            first = i == 0
            self.tv_box.append(ax.add_patch(Rectangle(
                (0, 0), 1, w, facecolor="tab:red", alpha=0.15, edgecolor="tab:red", lw=1.0,
                hatch="//", zorder=2, label="TV safety box (9)" if first else None)))
            self.tv_body.append(poly(facecolor=_TV_COLOUR, edgecolor="k", lw=1.0, zorder=5,
                                     label="TV(k)" if first else None))
            self.tv_pred.append(ax.plot([], [], color=_TV_COLOUR, lw=2.0, ls="--", zorder=4,
                                        label="TV OL traj." if first else None)[0])
            self.tv_end.append(poly(fill=False, edgecolor=_TV_COLOUR, lw=1.2, ls="--",
                                    zorder=4, label="TV(k+N|k)" if first else None))
            for a in (self.tv_box[-1], self.tv_body[-1], self.tv_pred[-1], self.tv_end[-1]):
                dyn(a)
        # Every run: EV body and past trajectory; runs with plans: predictions.
        self.ev = {}
        for k, (label, log) in enumerate(runs.items()):
            c = _colours(k)[0]
            d = {
                "past": ax.plot([], [], color=c, lw=1.6, zorder=3.5 if k == 0 else 3,
                                label=f"EV CL traj. ({label})")[0],
                # the other runs' EVs as outlines on top: they often coincide with the first
                "body": poly(facecolor=c, edgecolor="k", lw=1.0, zorder=6,
                             label=f"EV(k) ({label})") if k == 0 else
                poly(fill=False, edgecolor=c, lw=2.0, ls="--", zorder=6.5,
                     label=f"EV(k) ({label})"),
                "tvs": [],
            }
            if k > 0:  # the other runs' TVs, as outlines (a reacting TV differs per run)
                d["tvs"] = [poly(fill=False, edgecolor=_TV_COLOUR, lw=1.2, ls=":", zorder=5,
                                 label=f"TV(k) ({label})" if i == 0 else None)
                            for i in range(log.n_tv)]
            if _has_plans(log):
                d["zero"] = _ZeroCache(log, _params(log))
                d["with"] = ax.plot([], [], color="tab:red", lw=2.0, marker=".", ms=4,
                                    zorder=7,
                                    label=f"EV OL traj. with intervention ({label})")[0]
                d["without"] = ax.plot([], [], color="tab:purple", lw=1.6, ls="--",
                                       marker=".", ms=3, zorder=7,
                                       label=f"EV OL traj. without intervention ({label})")[0]
                d["end_with"] = poly(fill=False, edgecolor="tab:red", lw=1.2, zorder=7,
                                     label="EV(k+N|k)")
                d["end_without"] = poly(fill=False, edgecolor="tab:purple", lw=1.2, ls="--",
                                        zorder=7)
                if log is self.primary and log.plan_ey_max.size:
                    d["bound"] = ax.plot([], [], color="k", lw=1.0, ls=":",
                                         drawstyle="steps-mid", zorder=6,
                                         label="$e_{y,max}$ used (10)")[0]
            for v in d.values():
                if isinstance(v, list):
                    self.dynamic.extend(v)
                elif not isinstance(v, _ZeroCache):
                    dyn(v)
            self.ev[label] = d
        # The moment's numbers as the axes title, as in the paper's Fig. 6.
        self.text = ax.set_title(" ", fontsize=9)
        dyn(self.text)
        if relative:
            vmax = float(np.nanmax(self.primary.x[:, X.VX])) if self.primary.t.size else 0.0
            lo, hi = self._window(vmax)
            ax.set_xlim(lo, hi)
            ax.set_xlabel("longitudinal position relative to the EV $s - s_{EV}$ [m]")
        else:
            ax.set_xlabel("longitudinal position $s$ [m]")
        ax.set_ylabel("lateral position $e_y$ [m]")

    def _window(self, vx: float) -> tuple[float, float]:
        """x limits around the EV [m]: its past, the horizon and a TV closing in."""
        horizon = max(vx, 0.0) * self.N * self.p.mpc.Ts
        return -max(40.0, 2.0 * horizon), max(25.0, 1.6 * horizon + 10.0)

    def update(self, t: float) -> None:
        """Move every artist to time ``t`` [s]."""
        log, p, N = self.primary, self.p, self.N
        L, W = p.vehicle.length, p.vehicle.width
        s_ev = _interp(log, t, log.x[:, X.S])
        vx_ev = _interp(log, t, log.x[:, X.VX])
        off = s_ev if self.relative else 0.0
        # Primary run's TVs
        targets = []
        if self.relative and self._lines:
            for i, line in enumerate(self._lines):
                line.set_data(self._road_s - off, self._road_b[i])
        for i in range(log.n_tv):
            s_t = _interp(log, t, log.tv_s[:, i])
            ey_t = _interp(log, t, log.tv_ey[:, i])
            v_t = _interp(log, t, log.tv_v[:, i])
            lane = lane_of(p.road, ey_t, s_t)
            targets.append(TargetObservation(id=i, s=s_t, v=v_t, lane=lane, ey=ey_t))
            self.tv_body[i].set_xy(_car_corners(s_t - off, ey_t, 0.0, L, W))
            d_rear, d_front = box_extent(v_t, vx_ev, p.safety)  # (9), with the EV's speed
            lo, hi = body_span(p.road, W, ey_t, s_t)  # the lanes its body touches
            self.tv_box[i].set_bounds(s_t - float(d_rear) - off, float(lo),
                                      float(d_rear + d_front), float(hi - lo))
        if targets:
            # The controller's TV prediction (IDM, not counting on the TV yielding).
            s_p, _ = predict_targets(tuple(targets), N, p.mpc.Ts, p.idm, L)
            for i in range(len(targets)):
                ey_t = _interp(log, t, log.tv_ey[:, i])
                self.tv_pred[i].set_data(s_p[i] - off, np.full(N + 1, ey_t))
                self.tv_end[i].set_xy(_car_corners(s_p[i, -1] - off, ey_t, 0.0, L, W))
        # Every run's EV
        for label, r in self.runs.items():
            d = self.ev[label]
            k = int(np.searchsorted(r.t, t, side="right"))
            d["past"].set_data(r.x[:k, X.S] - off, r.x[:k, X.EY])
            d["body"].set_xy(_car_corners(_interp(r, t, r.x[:, X.S]) - off,
                                          _interp(r, t, r.x[:, X.EY]),
                                          _interp(r, t, r.x[:, X.EPSI]), L, W))
            for i, pg in enumerate(d["tvs"]):
                pg.set_xy(_car_corners(_interp(r, t, r.tv_s[:, i]) - off,
                                       _interp(r, t, r.tv_ey[:, i]), 0.0, L, W))
            if "with" not in d:
                continue
            j = _solve_index(r, t)
            arts = [d[n] for n in ("with", "without", "end_with", "end_without", "bound")
                    if n in d]
            for a in arts:
                a.set_visible(j is not None)
            if j is None:
                continue
            px, zx = r.plan_x[j], d["zero"].get(j)
            d["with"].set_data(px[:, X.S] - off, px[:, X.EY])
            d["without"].set_data(zx[:, X.S] - off, zx[:, X.EY])
            d["end_with"].set_xy(_car_corners(px[-1, X.S] - off, px[-1, X.EY],
                                              px[-1, X.EPSI], L, W))
            d["end_without"].set_xy(_car_corners(zx[-1, X.S] - off, zx[-1, X.EY],
                                                 zx[-1, X.EPSI], L, W))
            if "bound" in d:
                d["bound"].set_data(px[1:, X.S] - off, r.plan_ey_max[j, 1:])
        if not self.relative:
            lo, hi = self._window(vx_ev)
            self.ax.set_xlim(s_ev + lo, s_ev + hi)
        # Annotation as in the paper's Fig. 6
        tau = _interp(log, t, log.tau_c)
        tau = 0.0 if abs(tau) < 5e-4 else tau  # no "-0.000 Nm"
        txt = f"time: {t:.1f} s,  torque: {tau:.3f} Nm"
        if self.relative:
            txt += f",  EV at s = {s_ev:.1f} m"
        if log.n_tv:
            s_t = np.array([_interp(log, t, log.tv_s[:, i]) for i in range(log.n_tv)])
            v_t = np.array([_interp(log, t, log.tv_v[:, i]) for i in range(log.n_tv)])
            n = int(np.argmin(np.abs(s_t - s_ev)))
            txt += (f",  rel. dist: {s_ev - s_t[n]:.2f} m,  "
                    f"rel. vel: {vx_ev - v_t[n]:.2f} m/s")
        self.text.set_text(txt)


class _ZeroCache:
    """Zero-torque rollouts of a run's solves, computed on first use."""

    def __init__(self, log: RunLog, p: _Params):
        self.log, self.p, self.cache = log, p, {}

    def get(self, j: int) -> np.ndarray:
        if j not in self.cache:
            self.cache[j] = _zero_torque_rollout(self.log, j, self.p)
        return self.cache[j]


def plot_top_view(runs, t: float | None = None) -> Figure:
    """Top view of the road at one moment (Fig. 6).

    Parameters
    ----------
    runs : RunLog, sequence of RunLog or mapping label -> RunLog
        The first run is drawn in full: its TVs (filled) with the safety box (9) computed
        with the EV's speed, the TVs' predicted paths over the horizon (the controller's
        IDM prediction from the logged TV state), its EV with the past trajectory, the
        plan of the solve at or before ``t`` (with intervention), the controller model's
        zero-torque rollout from the same state (without intervention) and the upper
        bound e_y,max the solve used. Other runs add their EV and past trajectory, their
        TVs as dotted outlines, and their own plans if they have them.
    t : float, optional
        Time [s]; default :func:`snapshot_time`.

    Returns
    -------
    matplotlib.figure.Figure
        One axes in the road-aligned frame: arc length s [m] against lateral offset
        e_y [m] (a curved road is drawn straightened). Cars are drawn with their true
        length and width from the log's parameters, the EV turned by its heading error.
        The axes title gives the time, the corrective torque, the CoG distance
        s_EV - s_TV [m] and the relative speed v_EV - v_TV [m/s] to the nearest TV.
    """
    runs = _as_runs(runs)
    if t is None:
        t = snapshot_time(runs)
    fig, (ax,) = _new_figure(10.0, 4.2)
    view = _TopView(ax, runs)
    view.update(float(t))
    ax.grid(True, alpha=0.25)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=3, fontsize=8,
              frameon=False)
    _title(fig, "Top view", runs)
    return fig


def animate_top_view(runs, path: str | os.PathLike, fps: int = 10,
                     max_frames: int = 150, dpi: int = 80) -> Path:
    """Write an animated GIF of the top view, following the primary run's EV.

    The longitudinal axis is the distance to the primary EV, s - s_EV [m], so the frame
    stays on it; the text box gives its absolute s. Everything else is as in
    :func:`plot_top_view`.

    Parameters
    ----------
    runs : RunLog, sequence of RunLog or mapping label -> RunLog
        As for :func:`plot_top_view`.
    path : str or os.PathLike
        GIF file to write.
    fps : int, optional
        Frames per second of the GIF [1/s]. Frames are spaced 1/fps [s] of run time, or
        wider when the run would need more than ``max_frames`` (the GIF then plays
        faster than real time).
    max_frames : int, optional
        Upper bound on the number of frames [-].
    dpi : int, optional
        Resolution [dots per inch] of the 10 x 4.2 inch frames.

    Returns
    -------
    pathlib.Path
        The file written.

    Notes
    -----
    The static part (road, axes, legend) is drawn once and the moving artists are blitted
    over it, about ten times faster than letting ``FuncAnimation`` with ``PillowWriter``
    redraw the whole figure (text layout dominates) for every frame. Frames are written
    with Pillow, as ``PillowWriter`` does.
    """
    from PIL import Image

    runs = _as_runs(runs)
    if fps <= 0 or max_frames < 1:
        raise ValueError(f"fps = {fps}, max_frames = {max_frames}: expected positive values")
    log = next(iter(runs.values()))
    t0, t1 = float(log.t[0]), float(log.t[-1])
    n = int(min(max_frames, max(1, math.floor((t1 - t0) * fps) + 1)))
    times = np.linspace(t0, t1, n)
    fig = Figure(figsize=(10.0, 4.2), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.subplots()
    view = _TopView(ax, runs, relative=True)
    ax.grid(True, alpha=0.25)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=3, fontsize=7,
              frameon=False)
    _title(fig, "Top view", runs)
    view.update(times[0])
    canvas.draw()  # lay out once with content, then freeze the layout
    fig.set_layout_engine("none")
    for a in view.dynamic:
        a.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for tk in times:
        view.update(float(tk))
        canvas.restore_region(background)
        for a in sorted(view.dynamic, key=lambda a: a.get_zorder()):
            if a.get_visible():
                ax.draw_artist(a)
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    # One palette for all frames, from a few of them: quantising each frame on its own
    # costs ten times more and makes colours flicker.
    pick = [frames[i] for i in sorted({0, len(frames) // 3, 2 * len(frames) // 3,
                                       len(frames) - 1})]
    sheet = Image.new("RGB", (pick[0].width, pick[0].height * len(pick)))
    for i, im in enumerate(pick):
        sheet.paste(im, (0, i * im.height))
    palette = sheet.quantize(colors=128)
    frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in frames]
    path = Path(path)
    # Through an exclusive temporary file: never through a link planted at the name.
    replace_with(path, lambda tmp: frames[0].save(
        tmp, format="GIF", save_all=True, append_images=frames[1:],
        duration=int(round(1000 / fps)), loop=0))
    return path


# --------------------------------------------------------------------------- folders
def _find_runs(folder: Path) -> dict[str, RunLog]:
    if (folder / "log.csv").is_file():
        log = RunLog.load(folder)
        return {_label_of(log): log}
    subs = [d for d in sorted(folder.iterdir()) if (d / "log.csv").is_file()] \
        if folder.is_dir() else []
    order = {"assisted": 0, "recommended": 1, "unassisted": 2}
    subs.sort(key=lambda d: (order.get(d.name, 2), d.name))
    return {d.name: RunLog.load(d) for d in subs}


def plot_folder(folder: str | os.PathLike, gif: bool = True, dpi: int = 120) -> list[Path]:
    """Draw the figures of the run(s) in ``folder`` and write them into it.

    Parameters
    ----------
    folder : str or os.PathLike
        A run folder (with ``log.csv``), or a folder whose subfolders are runs (e.g.
        ``assisted/``, ``recommended/`` and ``unassisted/``, drawn together in that order).
    gif : bool, optional
        Also write the animated top view ``top_view.gif``.
    dpi : int, optional
        Resolution of the PNGs [dots per inch].

    Returns
    -------
    list of pathlib.Path
        The files written: lateral.png, torque.png, top_view.png, steering.png and
        top_view.gif (see :data:`FIGURE_FILES`).

    Raises
    ------
    FileNotFoundError
        If ``folder`` holds no run.
    """
    folder = Path(folder)
    runs = _find_runs(folder) if folder.is_dir() else {}
    if not runs:
        raise FileNotFoundError(
            f"{folder}: no run found (expected log.csv in it or in its subfolders)")
    out = []
    for name, make in (("lateral.png", plot_lateral), ("torque.png", plot_torque),
                       ("top_view.png", plot_top_view), ("steering.png", plot_steering)):
        fig = make(runs)
        replace_with(folder / name, lambda tmp, fig=fig: fig.savefig(tmp, dpi=dpi,
                                                                      format="png"))
        out.append(folder / name)
    if gif:
        out.append(animate_top_view(runs, folder / "top_view.gif"))
    return out
