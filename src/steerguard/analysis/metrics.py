"""Metrics of one run, computed from its :class:`~steerguard.record.RunLog` and its typed
record (``log.record``) only.

Geometry: every car is a rectangle of ``vehicle.length`` x ``vehicle.width`` in the road
frame (s along the EV's starting-lane centre line, e_y to the left). The EV's rectangle is
turned by its heading error e_psi, the TVs' are aligned with the road (they drive at their
lane centres). On a curved road the road frame is treated as flat, which is exact to
O(kappa * car length), i.e. a few millimetres on the library's bends.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..control.constraints import box_extent
from ..control.identification import equivalent_from_plant
from ..params import MonitorParams
from ..record.log import RunLog, write_atomic
from ..road import body_span, lane_centre, lane_of
from .measures import lane_measures, lateral_iso, torque_measures, tv_size

__all__ = ["summarize", "write_summary", "rectangle_distance", "SUMMARY_KEYS",
           "INTERVENTION_NM", "limit_violations", "safety_counts"]

INTERVENTION_NM = 0.05
"""|tau_c| above which the controller counts as intervening [Nm]."""

SUMMARY_KEYS = (
    "scenario", "controller", "collision", "min_distance_m", "max_ey_m", "min_ey_m",
    "intervention_start_s", "max_abs_torque_nm", "max_abs_torque_rate_nm_s",
    "box_intrusion_s", "solve_ms_median", "solve_ms_p99",
    "limit_violations", "fallbacks", "invalid_measurements", "override_s",
)
"""The keys every summary has (SI units; None where not applicable)."""




def _corners(cs, cy, heading, length, width) -> np.ndarray:
    """Corners (K, 4, 2) of rectangles centred at (cs, cy) [m] turned by ``heading`` [rad]."""
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    xs = cs[:, None] + c * local[:, 0] - s * local[:, 1]
    ys = cy[:, None] + s * local[:, 0] + c * local[:, 1]
    return np.stack([xs, ys], axis=-1)


def _point_segment(p, a, b) -> np.ndarray:
    """Distances (K, P, E) from points p (K, P, 2) to segments a-b (K, E, 2)."""
    ab = (b - a)[:, None, :, :]
    ap = p[:, :, None, :] - a[:, None, :, :]
    t = np.clip(np.sum(ap * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.sqrt(np.sum(d * d, -1))


def rectangle_distance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Distance [m] between convex quadrilaterals A and B given by corners (K, 4, 2); 0
    where they overlap (separating-axis test).

    Parameters
    ----------
    A, B : ndarray
        Corners [m] of K quadrilaterals each, shape ``(K, 4, 2)``, in order around the
        rectangle; pair k is ``A[k]``, ``B[k]``.

    Returns
    -------
    ndarray
        Distance of each pair [m], shape ``(K,)``.
    """
    overlap = np.ones(A.shape[0], dtype=bool)
    for P in (A, B):
        for e in range(2):
            axis = P[:, e + 1] - P[:, e]
            axis = np.stack([-axis[:, 1], axis[:, 0]], -1)
            pa = np.einsum("kij,kj->ki", A, axis)
            pb = np.einsum("kij,kj->ki", B, axis)
            overlap &= ~((pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1)))
    Ae, Be = np.roll(A, -1, axis=1), np.roll(B, -1, axis=1)
    d = np.minimum(_point_segment(A, B, Be).min(axis=(1, 2)),
                   _point_segment(B, A, Ae).min(axis=(1, 2)))
    return np.where(overlap, 0.0, d)


def _none_if_nan(v) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def summarize(log: RunLog) -> dict:
    """Summary of a run (JSON-ready, SI units, None where not applicable).

    Parameters
    ----------
    log : RunLog
        One run's log (its record's scenario supplies vehicle, road, safety and MPC
        parameters; the paper's defaults where missing).

    Returns
    -------
    dict
        Keys (SI units):

        scenario, controller : names from the log's record
        collision : whether the EV's rectangle overlapped a TV's at any step
        min_distance_m : smallest distance between the EV's and any TV's rectangle [m]
            (oriented rectangles: the EV turned by e_psi, TVs road-aligned); None without TVs
        max_ey_m, min_ey_m : extremes of the EV's lateral offset [m]
        intervention_start_s : first time |tau_c| > 0.05 Nm (plus the amplitude of an
            identification probe, the record's ``report.probe_nm``) [s]; None if never
        max_abs_torque_nm : max |tau_c| [Nm]
        max_abs_torque_rate_nm_s : max |change of tau_c between consecutive held moves| / Ts
            [Nm/s] (the rate of (13d); the monitor ramps tau_c at the plant step)
        box_intrusion_s : time [s] the EV's body spent in a TV's lane within that TV's safety
            box (9) (union over TVs)
        solve_ms_median, solve_ms_p99 : solve wall times [ms]; None for the null controller
        plus: final_ey_m, final_lane, lane_change_completed, intervention_end_s (last time
        |tau_c| > 0.05 Nm), max_abs_theta_rad, duration_s, n_targets, yield_s (when the
        simulated driver gave up).
        and the measures of :mod:`steerguard.analysis.measures` (definitions there):
        min_ttc_s, min_headway_s and per TV tv{i}_min_ttc_s, tv{i}_min_headway_s (while
        sharing its lane); box_entry, max_box_depth_m, box_clearance_m; max_abs_ay_mps2,
        max_abs_jerk_mps3, ay_exceeded, jerk_exceeded (ISO 11270 / UN R79 evaluation);
        intervention_s, torque_integral_nms, peak_conflict_nm, torque_limit_s, rate_limit_s;
        start_lane_depth_m, start_ey_rate_m_s, start_time_to_box_s (at the intervention start).
        and the safety layer's (:func:`safety_counts`): limit_violations, fallbacks,
        invalid_measurements, override_s.
        and, for a run through a CAN bus only, can: the bus counters of ``record.can``
        (rejected frames per reason, timeouts per message, fault ticks, ...).
    """
    rec = log.record
    sc = rec.scenario
    vp, road, safety, mpc = sc.vehicle, sc.road, sc.safety, sc.mpc
    t, ey, s = log.t, log.column("ey"), log.column("s")
    epsi, vx = log.column("epsi"), log.column("vx")
    dt = sc.plant.dt
    tau = log.tau_c

    collision, min_dist = False, None
    box_time = 0.0
    if log.n_tv:
        ev = _corners(s, ey, epsi, vp.length, vp.width)
        zero = np.zeros_like(s)
        in_box = np.zeros(t.size, dtype=bool)
        hw = 0.5 * vp.width
        dists = []
        for i in range(log.n_tv):
            L_t, W_t = tv_size(log, i)
            tv = _corners(log.tv_s[:, i], log.tv_ey[:, i], zero, L_t, W_t)
            dists.append(rectangle_distance(ev, tv))
            # The lanes its body touches at each step (its own lane, or two while it
            # changes lanes), at the EV's s.
            lo, hi = body_span(road, W_t, log.tv_ey[:, i], log.tv_s[:, i], s)
            in_lane = (ey + hw > lo) & (ey - hw < hi)
            d_rear, d_front = box_extent(log.tv_v[:, i], vx, safety,  # (9a), (9b)
                                         0.5 * (L_t - vp.length))
            in_box |= in_lane & (s >= log.tv_s[:, i] - d_rear) & (s <= log.tv_s[:, i] + d_front)
        dmin = np.min(dists, axis=0)
        collision = bool(np.any(dmin <= 0.0))
        min_dist = float(dmin.min())
        box_time = float(np.count_nonzero(in_box[:-1]) * dt)

    # An identification probe (at most 0.2 Nm, the report's probe_nm) is not an intervention.
    thr = INTERVENTION_NM + float(rec.report.probe_nm or 0.0)
    act = np.flatnonzero(np.abs(tau) > thr)
    step = max(1, int(round(mpc.Ts / dt))) if dt > 0 else 1
    held = tau[::step]
    rate = float(np.max(np.abs(np.diff(held))) / mpc.Ts) if held.size > 1 else 0.0
    kind = rec.controller
    sm = np.asarray(log.solve_ms, dtype=float)
    sm = sm[np.isfinite(sm)]
    no_solver = kind == "none" or sm.size == 0
    final_lane = lane_of(road, float(ey[-1]), float(s[-1]))
    drv = sc.driver
    target = drv.sign if drv.maneuver == "lane-change" else 0
    out = {
        "scenario": sc.name,
        "controller": kind,
        "collision": collision,
        "min_distance_m": min_dist,
        "max_ey_m": float(ey.max()),
        "min_ey_m": float(ey.min()),
        "intervention_start_s": float(t[act[0]]) if act.size else None,
        "max_abs_torque_nm": float(np.max(np.abs(tau))) if tau.size else 0.0,
        "probe_nm": thr - INTERVENTION_NM,
        "max_abs_torque_rate_nm_s": rate,
        "box_intrusion_s": box_time,
        "solve_ms_median": None if no_solver else float(np.median(sm)),
        "solve_ms_p99": None if no_solver else float(np.percentile(sm, 99)),
        "final_ey_m": float(ey[-1]),
        "final_lane": final_lane,
        "lane_change_completed": bool(target != 0 and final_lane == target
                                      and abs(ey[-1] - lane_centre(road, target, s[-1]))
                                      < 0.3),
        "intervention_end_s": float(t[act[-1]]) if act.size else None,
        "max_abs_theta_rad": float(np.max(np.abs(log.column("theta")))),
        "duration_s": float(t[-1]) if t.size else 0.0,
        "n_targets": log.n_tv,
        "yield_s": _none_if_nan(rec.driver.yield_s),
    }
    # Safety and comfort measures, defined in .measures.
    out.update(lateral_iso(t, vx, log.column("vy"), log.column("r")))
    out.update(torque_measures(log, mpc, dt, thr))
    out.update(lane_measures(log, vp, road, safety, act))
    out.update(adaptation(log))
    out.update(safety_counts(log))
    if rec.can is not None:  # a run through a CAN bus (adapters.can.can_in_the_loop)
        out["can"] = rec.can
    return out


def limit_violations(log: RunLog, limits: MonitorParams | None = None,
                     tol: float = 1e-9) -> int:
    """Number of steps whose command sent (``tau_cmd``) broke a limit of the safety
    monitor, recomputed from the trace alone (not from the monitor's own counters).

    A step k >= 1 violates when ``|u_k| > tau_max``, when the magnitude grows by more than
    ``rate_up dt_k`` or the command changes by more than ``max(rate_up, rate_down) dt_k``
    (``dt_k = t_k - t_{k-1}``), or when it moves more than ``window_delta`` away from zero
    beyond any command ``u_j`` of the last ``window`` seconds (the real-time window:
    ``min(u_j, 0) - window_delta <= u_k <= max(u_j, 0) + window_delta``); step 0 only by
    the absolute limit. ``tol`` [Nm] absorbs float rounding.

    Parameters
    ----------
    log : RunLog
    limits : MonitorParams, optional
        Default: the run's own (``log.record.scenario.monitor``).
    tol : float
        Float tolerance [Nm].
    """
    p = limits if limits is not None else log.record.scenario.monitor
    u, t = np.asarray(log.tau_cmd, dtype=float), np.asarray(log.t, dtype=float)
    if u.size == 0:
        return 0
    bad = ~np.isfinite(u) | (np.abs(u) > p.tau_max + tol)
    if u.size > 1:
        # A framed monitor (MonitorParams.frame_period) changes its output once a frame
        # and is credited a whole frame of rate.
        h = np.maximum(np.diff(t), p.frame_period)
        du = np.abs(np.diff(u))
        grow = np.abs(u[1:]) - np.abs(u[:-1])
        bad[1:] |= (du > max(p.rate_up, p.rate_down) * h + tol) | (grow > p.rate_up * h + tol)
        for lag in range(1, u.size):  # every pair within the window
            within = t[lag:] - t[:-lag] <= p.window + 1e-9
            if not within.any():
                break
            ref, now = u[:-lag], u[lag:]
            bad[lag:] |= within & ((now > np.maximum(ref, 0.0) + p.window_delta + tol)
                                   | (now < np.minimum(ref, 0.0) - p.window_delta - tol))
    return int(np.count_nonzero(bad))


def safety_counts(log: RunLog) -> dict:
    """The safety layer's summary keys.

    Parameters
    ----------
    log : RunLog
        One run's log (solve status and validation, override flags, the plant step [s]).

    Returns
    -------
    dict
        limit_violations : :func:`limit_violations` (must be 0)
        fallbacks : solves whose status was a fallback ("fallback-...") [-]
        invalid_measurements : solves whose observation the measurement validator flagged
            (any finding, action not "ok") [-]; None when the run had no validator
        override_s : time the safety monitor held the assistance out (driver override
            latched) [s]; None when the log does not record it
    """
    dt = log.record.scenario.plant.dt
    actions = [a for a in log.solve_validation if a]
    ov = np.asarray(log.override, dtype=bool)
    return {
        "limit_violations": limit_violations(log),
        "fallbacks": sum(str(s).startswith("fallback") for s in log.solve_status),
        "invalid_measurements": sum(a != "ok" for a in actions) if actions else None,
        "override_s": float(np.count_nonzero(ov[:-1]) * dt) if ov.size == log.t.size
        else None,
    }


def adaptation(log: RunLog) -> dict:
    """The online identification's summary keys (docs/drivers.md).

    Returns
    -------
    dict
        identified : the controller's estimate ``{"J_eq", "b_eq", "k_eq"}`` at the end of
            the run [kg m^2, Nm s/rad, Nm/rad]; None when it does not identify
        true_eq : the simulated plant's equivalent values of (7), ``J_s + J_dr``,
            ``b_s + b_dr``, ``k_dr`` of the driver's relaxed arms (docs/equations.md section 9);
            None when the log does not record the arms
    """
    rec = log.record
    arm, plant = rec.driver.arm, rec.scenario.plant
    true_eq = None
    if arm:
        J, b, k = equivalent_from_plant(plant.J_s, plant.b_s, arm["J"], arm["b"], arm["k"])
        true_eq = {"J_eq": J, "b_eq": b, "k_eq": k}
    return {"identified": rec.report.identified, "true_eq": true_eq}


def _finite_or_none(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite_or_none(x) for x in v]
    return v


def write_summary(log: RunLog, folder: str | Path) -> dict:
    """Compute :func:`summarize` and write it atomically to ``folder/summary.json``.

    Parameters
    ----------
    log : RunLog
        One run's log (its record's scenario supplies vehicle, road, safety and MPC
        parameters; the paper's defaults where missing).
    folder : str or Path
        Output folder (created if missing).

    Returns
    -------
    dict
        The summary written.
    """
    summary = summarize(log)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # Strict JSON: a non-finite figure is written as null, never as Infinity or NaN.
    write_atomic(folder / "summary.json",
                 json.dumps(_finite_or_none(summary), indent=1, allow_nan=False) + "\n")
    return summary
