"""Euro NCAP's Emergency Lane Keeping (ELK) test against an overtaking vehicle: the matrix
as scenario files, run through the normal loop, a verdict per test point from the logs.

The test is "ELK Car-to-Car Overtaking" of Euro NCAP's Lane Departure Collisions protocol
(v1.1, October 2025, section 3.2.2; ``docs/protocols.md`` cites every number by section and
table and marks the few that are ours). The vehicle under test (VUT, our EV) drifts toward
the next lane on the protocol's test path, driven by a steering robot
(:mod:`steerguard.sim.robot`), while a target vehicle (GVT, our TV) 10 km/h faster overtakes
in that lane, synchronised so that its leading edge would meet the VUT at 25 % of its
length if nothing intervened. The robot releases its path 5 m before the intervention found
in a calibration run and leaves passive hands on the wheel.

Test points (:func:`test_matrix`): two variants, *unintentional* (a drift) and
*intentional* (with the turn indicator, on a tighter curve), both sides, at every speed and
standard-range lateral velocity of the protocol's tables; and the converse points, the same
drifts with no GVT, which must give no intervention.

Verdict (:func:`evaluate`, from the :class:`~steerguard.record.log.RunLog` only):

* a GVT point passes when the VUT never touched the GVT ("no impact"), its lateral
  separation beside the GVT stayed at least 0.3 m (below it the protocol assumes the
  system failed to intervene sufficiently), and the ISO 11270 limits held (filtered
  |a_y| <= 3 m/s^2, 0.5 s averaged jerk <= 5 m/s^3, evaluated as in
  :func:`steerguard.analysis.measures.lateral_iso`); the distance to lane edge (DTLE) is
  reported, and is a criterion only with ``Criteria.max_crossing_m``;
* a converse point passes when the assistance never acted (|tau_c| <= 0.05 Nm);
* a run whose speed, lateral velocity or initial yaw rate left the protocol's tolerances
  before the assistance acted is *invalid* (neither pass nor fail), as a test house would
  rerun it.

A failed point carries its reasons from the log (no intervention, late onset, at the
torque limit, at the rate limit, override) and an estimate of what the controller would
need to pass it.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.metrics import INTERVENTION_NM, summarize
from ..experiment import run_scenario, with_preset
from ..params import MPCParams, RoadParams, SteeringParams, VehicleParams
from ..record.log import RunLog, write_atomic
from ..registry import PRESETS, RECOMMENDED, controller_kinds
from ..scenario import read_scenario, scenario_from_dict, scenario_to_dict
from ..scenario.schema import ScenarioError
from ..sim.driver import PERCEIVING, arms_for
from ..sim.plant import PlantParams
from ..sim.robot import calibrate_robot

__all__ = ["RECOMMENDED_CONTROLLER", "DRIVER_MODELS", "MatrixParams", "Criteria",
           "TestPoint", "Verdict", "test_matrix", "scenario_dict", "write_matrix",
           "evaluate", "run_protocol", "PROTOCOL"]

PROTOCOL = "euroncap-elk-overtaking"
"""The protocol's name on the command line."""

RECOMMENDED_CONTROLLER = RECOMMENDED
"""The controller the protocol runs by default: the project's recommended one
(:data:`steerguard.registry.RECOMMENDED`, a kind or a preset of
:data:`steerguard.registry.PRESETS`)."""


def _robot_arms() -> dict:
    # The robot's servo compliance: the arms of the controller's model (7), the same
    # impedance as the library's default driver, but it never yields.
    s, p = SteeringParams(), PlantParams()
    return arms_for(s.J_eq, s.b_eq, s.k_eq, p)


DRIVER_MODELS: dict[str, dict] = {
    "robot": {"behaviour": "stiff", **_robot_arms()},
    "compliant": {"behaviour": "compliant"},
    "stiff": {"behaviour": "stiff"},
    "perceiving": {"behaviour": "compliant", **PERCEIVING},
}
"""``--driver-model`` name -> ``[driver]`` settings on top of the robot's drift profile.
"robot": the steering robot (never yields, arms of the model (7) as its servo compliance);
"compliant" / "stiff": the library's drivers (a compliant one gives up once he feels the
torque); "perceiving": the compliant driver with perception delay, lag and dead bands
(:data:`steerguard.sim.driver.PERCEIVING`). A new model is one entry."""


KMH = 1.0 / 3.6
"""One km/h in m/s."""


@dataclass(frozen=True)
class MatrixParams:
    """The test matrix of Euro NCAP's Lane Departure Collisions protocol (v1.1, October
    2025, section 3.2.2 "ELK Car-to-Car Overtaking"; docs/protocols.md cites each value).
    Fields marked *ours* are not in the protocol text we could read."""

    unintentional_speeds: tuple[float, ...] = tuple(v * KMH for v in range(50, 131, 10))
    """VUT speeds of the unintentional drift [m/s]: 50 to 130 km/h by 10 (table ELK-OV
    unintentional)."""
    intentional_speeds: tuple[float, ...] = tuple(v * KMH for v in range(50, 91, 10))
    """VUT speeds of the intentional lane change [m/s]: 50 to 90 km/h by 10 (table ELK-OV
    intentional)."""
    gvt_speed_delta: float = 10.0 * KMH
    """GVT speed above the VUT's [m/s]: 10 km/h (both tables)."""
    lateral_velocities: tuple[float, ...] = (0.3, 0.4, 0.5, 0.6)
    """Lateral velocities of the unintentional drift [m/s]: the standard range, 0.3 to
    0.6 m/s by 0.1 (the extended range adds 0.2 and 0.7)."""
    intentional_lateral_velocities: tuple[float, ...] = (0.5, 0.6, 0.7)
    """Lateral velocities of the intentional lane change [m/s]: the standard range, 0.5 to
    0.7 m/s by 0.1 (the extended range adds 0.4 and 0.8)."""
    sides: tuple[str, ...] = ("left", "right")
    """Sides of the drift. The protocol drifts toward the driver side only (left for a
    left-hand-drive car); the right is its mirror image, run as well."""
    lane_width: float = 3.6
    """Lane width [m] (section 2.1.1: 3.5 to 3.7 m between the inner edges of the
    markings; the middle)."""
    impact_fraction: float = 0.25
    """Where the GVT's leading edge meets the VUT, as a fraction of the VUT's length from
    its rear [-] (25 %, section 3.2.2; measured from the rear is *ours*)."""
    start: float = 2.0
    """T0 to Tsteer [s]: the manoeuvre starts with 2 s of straight path (section 1.5.1)."""
    after_contact: float = 6.0
    """Simulated time after the unassisted contact time [s] (*ours*; the GVT, 10 km/h
    faster, has then passed the VUT)."""
    release_distance: float = 5.0
    """The robot releases the path at least this far before the intervention [m]
    (section 4.3.2.1)."""

    def __post_init__(self) -> None:
        for n in ("unintentional_speeds", "intentional_speeds", "lateral_velocities",
                  "intentional_lateral_velocities"):
            v = getattr(self, n)
            if not v or not all(isinstance(x, (int, float)) and x > 0 for x in v):
                raise ValueError(f"MatrixParams.{n} = {v!r}: expected positive numbers")
        if not set(self.sides) <= {"left", "right"} or not self.sides:
            raise ValueError(f"MatrixParams.sides = {self.sides!r}: expected left / right")

    @classmethod
    def extended(cls) -> MatrixParams:
        """The standard and the extended ranges' lateral velocities together."""
        return cls(lateral_velocities=(0.2, 0.3, 0.4, 0.5, 0.6, 0.7),
                   intentional_lateral_velocities=(0.4, 0.5, 0.6, 0.7, 0.8))


def arc_radius(speed: float, lateral_velocity: float, intentional: bool) -> float:
    """Radius of the test path's curve [m] (Appendix A.1), by speed band (below 70, below
    100, up to 130 km/h, above): unintentional 600, 1200, 2400, 4800 m; intentional 400,
    800, 1600, 3200 m above 0.4 m/s lateral velocity (the unintentional radii up to it).

    Parameters
    ----------
    speed : VUT speed [m/s]
    lateral_velocity : lateral velocity of the drift [m/s]
    intentional : the intentional lane change's table
    """
    v = round(speed / KMH, 6)  # km/h, free of the m/s round trip
    band = 0 if v < 70 else 1 if v < 100 else 2 if v <= 130 else 3
    base = 400.0 if intentional and lateral_velocity > 0.4 + 1e-9 else 600.0
    return base * 2 ** band


@dataclass(frozen=True)
class Criteria:
    """Pass criteria and tolerances (docs/protocols.md cites each)."""

    min_lateral_separation_m: float = 0.3
    """A lateral separation below this, side by side with the GVT, counts as a failure to
    intervene sufficiently [m] (section 4.3.2, end of test); "no impact" (section 5.2.3.1)
    is the criterion itself."""
    max_crossing_m: float | None = None
    """Largest crossing of the line by the front outer corner [m] (DTLE >= -this); None:
    not a criterion (the overtaking test's criterion is "no impact"; DTLE limits are for
    the road-edge and line tests). Always reported."""
    speed_tolerance: float = 1.0 * KMH
    """Largest deviation of the VUT speed from nominal before the intervention [m/s]
    (+-1.0 km/h, section 4.3.2)."""
    lateral_velocity_tolerance: float = 0.05
    """Largest deviation of the steady-state lateral velocity from nominal [m/s] (+-0.05
    m/s, section 4.3.2; not checked when the assistance acted before the steady state)."""
    yaw_rate_tolerance: float = math.radians(1.0)
    """Largest yaw rate up to Tsteer [rad/s] (0 +- 1.0 deg/s, section 4.3.2)."""
    late_onset_s: float = 1.0
    """An onset less than this before the first line crossing is reported as *late* [s]
    (*ours*: the rate limit needs 1 s to reach 5 Nm)."""


@dataclass(frozen=True)
class TestPoint:
    """One point of the matrix."""

    variant: str
    """"unintentional" or "intentional"."""
    side: str
    """"left" or "right"."""
    vut_speed: float
    """VUT speed [m/s]."""
    lateral_velocity: float
    """Nominal lateral velocity [m/s]."""
    gvt_speed: float | None
    """GVT speed [m/s]; None for a converse point (no GVT)."""

    @property
    def converse(self) -> bool:
        """Whether this is a point without a GVT (no intervention expected)."""
        return self.gvt_speed is None

    @property
    def id(self) -> str:
        """A file-name-safe identifier, e.g. ``unintentional-left-70kmh-vy0.3``."""
        kind = "nogvt-" if self.converse else ""
        return (f"{kind}{self.variant}-{self.side}-{self.vut_speed / KMH:.0f}kmh"
                f"-vy{self.lateral_velocity:g}")


def test_matrix(params: MatrixParams | None = None, converse: bool = True) -> list[TestPoint]:
    """The protocol's points: both variants, every side, speed and lateral velocity; with
    ``converse``, the same again without a GVT.

    Parameters
    ----------
    params : the matrix (default :class:`MatrixParams`)
    converse : also the points without a GVT
    """
    m = MatrixParams() if params is None else params
    pts = []
    for variant, speeds, vys in (
            ("unintentional", m.unintentional_speeds, m.lateral_velocities),
            ("intentional", m.intentional_speeds, m.intentional_lateral_velocities)):
        for side in m.sides:
            for v in speeds:
                for vy in vys:
                    pts.append(TestPoint(variant, side, float(v), float(vy),
                                         float(v) + m.gvt_speed_delta))
    if converse:
        pts += [dataclasses.replace(p, gvt_speed=None) for p in list(pts)]
    return pts


def _base(point: TestPoint, driver_model: str, m: MatrixParams) -> dict:
    if driver_model not in DRIVER_MODELS:
        raise ValueError(f"unknown driver model {driver_model!r}: expected one of "
                         f"{', '.join(DRIVER_MODELS)}")
    drv = {"maneuver": "lane-change", "direction": point.side, "start": m.start,
           "duration": 1.0}  # the robot's profile sets the duration
    drv.update(DRIVER_MODELS[driver_model])
    # The test path's curve (Appendix A.1): radius R until the heading of the lateral
    # velocity, i.e. for R asin(v_lat / v) metres.
    arc = arc_radius(point.vut_speed, point.lateral_velocity,
                     point.variant == "intentional") * math.asin(
        point.lateral_velocity / point.vut_speed) / point.vut_speed
    return {"name": point.id, "duration": 1.0, "ego": {"speed": point.vut_speed},
            "road": {"lanes_left": 1, "lanes_right": 1, "curvature": 0.0,
                     "lane_width": m.lane_width},
            "driver": drv,
            "robot": {"lateral_velocity": point.lateral_velocity,
                      "ramp_time": round(arc, 3), "shape": "arc"},
            "controller": {"kind": "rti"}}


def scenario_dict(point: TestPoint, driver_model: str = "robot",
                  params: MatrixParams | None = None) -> dict:
    """The TOML-shaped scenario of ``point`` driven by ``driver_model``: the robot's
    profile (the test path's curve, then the steady drift) calibrated on the plant, the
    GVT at the next lane's centre placed so that, with nothing intervening, its leading
    edge is at ``impact_fraction`` of the VUT's length (from its rear) when the VUT's body
    reaches it, and a duration that runs ``after_contact`` seconds past that moment.
    Raises ``ValueError`` for an unknown driver model.

    Parameters
    ----------
    point : the test point
    driver_model : a name of :data:`DRIVER_MODELS`
    params : the matrix (default :class:`MatrixParams`)
    """
    m = MatrixParams() if params is None else params
    d = _base(point, driver_model, m)
    sc = scenario_from_dict(d, f"<{PROTOCOL} {point.id}>")
    prof = calibrate_robot(sc.robot, sc.driver, sc.vehicle, sc.steering, sc.plant, sc.road,
                           sc.ego_speed)
    if not math.isfinite(prof.contact_time):
        raise ValueError(f"{point.id}: the unassisted drift never reaches the next lane")
    t_contact = m.start + prof.contact_time
    d["duration"] = round(t_contact + m.after_contact, 2)
    d["driver"]["duration"] = prof.duration
    sign = 1 if point.side == "left" else -1
    desc = (f"Euro NCAP ELK overtaking, {point.variant} drift {point.side} at "
            f"{point.lateral_velocity:g} m/s, VUT {point.vut_speed / KMH:.0f} km/h")
    if point.converse:
        d["targets"] = []
        d["description"] = desc + ", no GVT (converse: no intervention expected)"
    else:
        # At t_contact the GVT's front is impact_fraction of the VUT's length ahead of the
        # VUT's rear: CoG to CoG -(1 - impact_fraction) L.
        length = sc.vehicle.length
        gap = -(1.0 - m.impact_fraction) * length - (point.gvt_speed - point.vut_speed) \
            * t_contact
        d["targets"] = [{"lane": sign, "gap": round(gap, 3), "speed": point.gvt_speed,
                         "desired_speed": point.gvt_speed, "reacts": False}]
        d["description"] = desc + f", GVT {point.gvt_speed / KMH:.0f} km/h overtaking"
    return d


def write_matrix(folder: str | Path, points: Sequence[TestPoint], driver_model: str = "robot",
                 params: MatrixParams | None = None) -> list[Path]:
    """Write one scenario file per point into ``folder`` (created if needed); returns the
    paths.

    Parameters
    ----------
    folder : output folder
    points : the test points
    driver_model : a name of :data:`DRIVER_MODELS`
    params : the matrix (default :class:`MatrixParams`)
    """
    import tomli_w

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for p in points:
        path = folder / f"{p.id}.toml"
        write_atomic(path, tomli_w.dumps(scenario_dict(p, driver_model, params)))
        out.append(path)
    return out


# --------------------------------------------------------------------------- verdict
@dataclass
class Verdict:
    """The verdict of one run."""

    point: TestPoint
    controller: str
    driver_model: str
    result: str
    """"pass", "fail" or "invalid"."""
    reasons: list[str] = field(default_factory=list)
    """Why it failed (or is invalid), from the log."""
    need: str = ""
    """What the controller would need to pass it (an estimate from the log)."""
    measures: dict = field(default_factory=dict)
    """The measures the verdict used (SI units)."""

    @property
    def passed(self) -> bool:
        """Whether the point passed."""
        return self.result == "pass"


def _params(log: RunLog, key: str, cls):
    d = log.meta.get("params", {}).get(key)
    return cls(**d) if d else cls()


def _first(mask: np.ndarray) -> int | None:
    k = np.flatnonzero(mask)
    return int(k[0]) if k.size else None


def evaluate(log: RunLog, point: TestPoint, criteria: Criteria | None = None,
             controller: str = "", driver_model: str = "") -> Verdict:
    """The verdict of ``point`` from its run ``log`` alone (see the module docstring).

    Parameters
    ----------
    log : the run
    point : the test point it ran (its nominal speed, lateral velocity, side)
    criteria : pass criteria and tolerances (default :class:`Criteria`)
    controller, driver_model : names recorded in the verdict
    """
    c = Criteria() if criteria is None else criteria
    vp = _params(log, "vehicle", VehicleParams)
    road = _params(log, "road", RoadParams)
    mpc = _params(log, "mpc", MPCParams)
    summ = summarize(log)
    t = log.t
    sign = 1.0 if point.side == "left" else -1.0
    ey, epsi = log.column("ey"), log.column("epsi")
    vx, vy = log.column("vx"), log.column("vy")
    rate = sign * (vx * np.sin(epsi) + vy * np.cos(epsi))  # toward the side, (1e)
    # Front outer corner of the body (the tyre's outer edge, no track width known) and
    # its distance to the line (DTLE, positive inside the lane).
    corner = sign * ey + vp.lf * sign * np.sin(epsi) + 0.5 * vp.width * np.cos(epsi)
    dtle = 0.5 * road.lane_width - corner
    # The test is over once the GVT has passed (its rear ahead of the VUT's front): a
    # crossing after that is the drift going on into a free lane.
    k_done = t.size - 1
    if log.n_tv:
        past = _first(log.tv_s[:, 0] - log.column("s") > vp.length)
        k_done = t.size - 1 if past is None else past
    dtle = dtle[: k_done + 1]
    k_line = _first(dtle < 0.0)
    act = np.abs(log.tau_c) > INTERVENTION_NM
    k_on = _first(act)
    # The drift's lateral velocity is checked where the robot's profile has settled to it
    # (its first pulse and settle time after the start), unless the assistance acted
    # earlier: then the drift never developed and there is nothing to check.
    prm = log.meta.get("params", {})
    robot = prm.get("robot") or {}
    t_settle = (prm.get("driver", {}).get("start", 0.0) + robot.get("ramp_time", 0.0)
                + robot.get("settle_time", 0.0))
    k_settle = min(int(np.searchsorted(t, t_settle - 1e-9)), t.size - 1)
    k_end = t.size - 1 if k_on is None else k_on
    dv = float(np.max(np.abs(vx[: k_end + 1] - point.vut_speed)))
    vy_ref = float(rate[k_settle]) if k_on is None or k_on >= k_settle else None
    k_steer = min(int(np.searchsorted(t, prm.get("driver", {}).get("start", 0.0) - 1e-9)),
                  t.size - 1)
    yaw0 = float(np.max(np.abs(log.column("r")[: k_steer + 1])))
    # Lateral separation while side by side with the GVT (longitudinal overlap).
    sep = None
    if log.n_tv:
        outer = (sign * ey + 0.5 * vp.length * np.abs(np.sin(epsi))
                 + 0.5 * vp.width * np.cos(epsi))
        inner = sign * log.tv_ey[:, 0] - 0.5 * vp.width
        beside = np.abs(log.column("s") - log.tv_s[:, 0]) < vp.length
        if np.any(beside):
            sep = float(np.min((inner - outer)[beside]))
    meas = {
        "min_distance_m": summ["min_distance_m"],
        "contact": bool(summ["collision"]),
        "min_lateral_separation_m": sep,
        "min_dtle_m": float(dtle.min()),
        "line_crossing_s": None if k_line is None else float(t[k_line]),
        "gvt_passed_s": float(t[k_done]) if log.n_tv else None,
        "onset_s": None if k_on is None else float(t[k_on]),
        "max_abs_torque_nm": summ["max_abs_torque_nm"],
        "speed_deviation_m_s": dv,
        "lateral_velocity_m_s": vy_ref,
        "max_abs_ay_mps2": summ["max_abs_ay_mps2"],
        "max_abs_jerk_mps3": summ["max_abs_jerk_mps3"],
        "torque_limit_s": summ["torque_limit_s"],
        "rate_limit_s": summ["rate_limit_s"],
        "override_s": summ["override_s"],
        "yield_s": summ["yield_s"],
        "yaw_rate_before_steer_rad_s": yaw0,
        "peak_driver_torque_against_nm": summ["peak_conflict_nm"],
        "release_s": (prm.get("robot") or {}).get("release_time"),
    }
    v = Verdict(point, controller or str(log.meta.get("controller", "")), driver_model,
                "pass", measures=meas)
    invalid = []
    if dv > c.speed_tolerance:
        invalid.append(f"speed {dv:.3f} m/s off nominal (tolerance {c.speed_tolerance:.3f})")
    if yaw0 > c.yaw_rate_tolerance:
        invalid.append(f"yaw rate {math.degrees(yaw0):.2f} deg/s before Tsteer (tolerance "
                       f"{math.degrees(c.yaw_rate_tolerance):g})")
    if vy_ref is not None and abs(vy_ref - point.lateral_velocity) > c.lateral_velocity_tolerance:
        invalid.append(f"lateral velocity {vy_ref:.3f} m/s, nominal {point.lateral_velocity:g}"
                       f" +- {c.lateral_velocity_tolerance:g}")
    if invalid:
        v.result, v.reasons = "invalid", invalid
        return v
    if point.converse:
        if k_on is not None:
            v.result = "fail"
            v.reasons = [f"intervened without a GVT at {t[k_on]:.2f} s "
                         f"(peak {summ['max_abs_torque_nm']:.2f} Nm)"]
            v.need = "no box without a target: check the prediction and the bounds (10)"
        return v
    fails = []
    if meas["contact"]:
        fails.append("contact with the GVT")
    elif sep is not None and sep < c.min_lateral_separation_m:
        fails.append(f"lateral separation {sep:.2f} m beside the GVT (failure to intervene "
                     f"sufficiently below {c.min_lateral_separation_m:g} m)")
    if c.max_crossing_m is not None and meas["min_dtle_m"] < -c.max_crossing_m:
        fails.append(f"crossed the line by {-meas['min_dtle_m']:.2f} m "
                     f"(limit {c.max_crossing_m:g} m)")
    if summ["ay_exceeded"] or summ["jerk_exceeded"]:
        fails.append(f"ISO 11270: |a_y| {summ['max_abs_ay_mps2']:.2f} m/s^2, jerk "
                     f"{summ['max_abs_jerk_mps3']:.2f} m/s^3")
    if not fails:
        return v
    v.result = "fail"
    v.reasons = fails + _causes(log, meas, c, mpc, k_on, k_line)
    v.need = _need(log, meas, point, vp, sign, mpc, k_on, c)
    return v


def _causes(log: RunLog, meas: dict, c: Criteria, mpc: MPCParams, k_on, k_line) -> list[str]:
    t = log.t
    out = []
    if k_on is None:
        return ["no intervention"]
    lead = None if k_line is None else float(t[k_line] - t[k_on])
    if lead is not None and lead < c.late_onset_s:
        out.append(f"late onset: {t[k_on]:.2f} s, {lead:.2f} s before the line"
                   if lead >= 0 else f"late onset: {t[k_on]:.2f} s, {-lead:.2f} s after the line")
    if meas["torque_limit_s"] > 0:
        out.append(f"at the torque limit for {meas['torque_limit_s']:.2f} s")
    if meas["rate_limit_s"] > 0:
        out.append(f"at the rate limit for {meas['rate_limit_s']:.2f} s")
    if (meas["override_s"] or 0.0) > 0:
        out.append(f"override: the monitor held the assistance out for "
                   f"{meas['override_s']:.2f} s")
    if meas.get("yield_s") is None and log.meta.get("params", {}).get("driver", {}).get(
            "behaviour") == "stiff":
        out.append("the driver (or robot) does not yield")
    return out


def _need(log: RunLog, meas: dict, point: TestPoint, vp: VehicleParams, sign: float,
          mpc: MPCParams, k_on, c: Criteria) -> str:
    """An estimate from the log: the lateral deficit (the overlap with the GVT at the worst
    step side by side, or the crossing beyond its limit), as an earlier onset at the
    nominal lateral velocity, and the limit that bound the torque."""
    deficit, what = 0.0, ""
    sep = meas.get("min_lateral_separation_m")
    if sep is not None and c.min_lateral_separation_m - sep > 0.0:
        deficit = c.min_lateral_separation_m - sep
        what = f"beside the GVT (to keep {c.min_lateral_separation_m:g} m)"
    if c.max_crossing_m is not None:
        excess = -meas["min_dtle_m"] - c.max_crossing_m
        if excess > deficit:
            deficit, what = excess, "beyond the crossing limit"
    if deficit <= 0.0:  # failed on ISO 11270 only
        return "a gentler intervention: a lower rate or an earlier, smaller torque"
    v_lat = max(point.lateral_velocity, 1e-3)
    if k_on is None:
        return f"an intervention at all ({deficit:.2f} m lateral travel {what})"
    parts = [f"{deficit:.2f} m less lateral travel {what}: an onset about "
             f"{deficit / v_lat:.1f} s earlier at {point.lateral_velocity:g} m/s"]
    if (meas["override_s"] or 0.0) > 0:
        parts.append("and a monitor whose override latch does not trip on a driver who "
                     "holds his path (or a driver who yields)")
    if meas["torque_limit_s"] > 0:
        parts.append(f"or more than {mpc.tau_max:g} Nm")
    elif meas["rate_limit_s"] > 0:
        parts.append(f"or a faster ramp than {mpc.dtau_max:g} Nm/s")
    return ", ".join(parts)


# --------------------------------------------------------------------------- runner
def _controller(name: str) -> None:
    """Check a controller name (a kind or a preset) before anything runs."""
    kinds = controller_kinds()
    if name in PRESETS or name in kinds:
        return
    raise ValueError(f"unknown controller {name!r}: expected one of "
                     f"{', '.join((*kinds, *PRESETS))}")


def _figure(log: RunLog, v: Verdict, path: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    ax = fig.subplots(3, 1, sharex=True)
    road = _params(log, "road", RoadParams)
    sign = 1.0 if v.point.side == "left" else -1.0
    ax[0].plot(log.t, sign * log.column("ey"), label="VUT e_y toward the side")
    ax[0].axhline(0.5 * road.lane_width, color="k", lw=0.8, ls="--", label="lane line")
    ax[0].set_ylabel("e_y [m]")
    ax[0].legend(loc="upper left", fontsize=8)
    ax[1].plot(log.t, log.tau_c, color="C3")
    ax[1].set_ylabel("tau_c [Nm]")
    if log.n_tv:
        gap = log.tv_s[:, 0] - log.column("s")
        ax[2].plot(log.t, gap, color="C2")
        ax[2].axhline(0.0, color="k", lw=0.8)
    ax[2].set_ylabel("GVT ahead of VUT [m]")
    ax[2].set_xlabel("t [s]")
    fig.suptitle(f"{v.point.id} ({v.controller}, {v.driver_model}): "
                 + "; ".join(v.reasons[:2]), fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def run_protocol(out: str | Path, controllers: Sequence[str] = (RECOMMENDED_CONTROLLER,),
                 driver_models: Sequence[str] = ("robot",),
                 points: Sequence[TestPoint] | None = None,
                 params: MatrixParams | None = None, criteria: Criteria | None = None,
                 keep_logs: bool = False, progress=None) -> list[Verdict]:
    """Generate the matrix as scenario files in ``out/scenarios/<driver model>/``, run each
    with each controller through the normal loop, judge each log, and write
    ``out/results.csv``, ``out/report.md`` and a figure per failed point in
    ``out/figures/`` (the logs of failed points in ``out/runs/``; all with ``keep_logs``).

    Parameters
    ----------
    out : output folder
    controllers : kinds or presets (default the recommended one)
    driver_models : names of :data:`DRIVER_MODELS`
    points : the points to run (default :func:`test_matrix`)
    params, criteria : matrix and pass criteria (defaults: ours, see docs/protocols.md)
    keep_logs : save every run's log, not only those of failed points
    progress : called with a one-line string after each run (e.g. ``print``); None: quiet

    Raises
    ------
    ValueError
        For an unknown controller or driver model.
    """
    out = Path(out)
    m = MatrixParams() if params is None else params
    pts = list(test_matrix(params) if points is None else points)
    controllers = tuple(controllers)
    for name in controllers:
        _controller(name)
    for dm in driver_models:
        if dm not in DRIVER_MODELS:
            raise ValueError(f"unknown driver model {dm!r}: expected one of "
                             f"{', '.join(DRIVER_MODELS)}")
    verdicts: list[Verdict] = []
    for dm in driver_models:
        files = write_matrix(out / "scenarios" / dm, pts, dm, params)
        for path, p in zip(files, pts, strict=True):
            base = read_scenario(path)  # the generated file, loaded as any scenario
            for name in controllers:
                sc, kind = with_preset(base, name)  # a preset's keys, then its kind
                log = run_scenario(sc, kind)
                if dm == "robot":
                    log = _released(log, sc, kind, m)
                log = log.relabel(controller=name)
                log.meta["protocol"] = {"name": PROTOCOL, "point": dataclasses.asdict(p),
                                        "driver_model": dm}
                v = evaluate(log, p, criteria, controller=name, driver_model=dm)
                run_dir = out / "runs" / name / dm / p.id
                if keep_logs or v.result != "pass":
                    log.save(run_dir)
                if v.result == "fail":
                    v.measures["figure"] = str(_figure(
                        log, v, out / "figures" / f"{name}-{dm}-{p.id}.png").relative_to(out))
                verdicts.append(v)
                if progress is not None:
                    progress(f"{name:<11} {dm:<10} {p.id:<38} {v.result}")
    _write_results(out, verdicts)
    write_atomic(out / "report.md", report_markdown(verdicts, params, criteria))
    return verdicts


def _released(log: RunLog, sc, kind: str, m: MatrixParams) -> RunLog:
    """The robot's test run (section 4.3.2.1): ``log`` is the calibration run with the
    system on and the robot on its path throughout; the test run releases the path
    ``release_distance`` before the intervention found there (not before the end of the
    path's curve: interventions before the steady state call for the protocol's
    alternative paths, which we do not model) and leaves passive hands on the wheel. No
    intervention: the calibration run is the test run."""
    act = np.flatnonzero(np.abs(log.tau_c) > INTERVENTION_NM)
    if act.size == 0:
        return log
    t_on = float(log.t[act[0]])
    earliest = sc.driver.start + sc.robot.ramp_time
    # On the 10 ms grid, never before the curve's end (rounded up).
    release = math.ceil(100.0 * max(earliest, t_on - m.release_distance / sc.ego_speed)
                        - 1e-6) / 100.0
    d = scenario_to_dict(sc)
    d["robot"]["release_time"] = release
    run = run_scenario(scenario_from_dict(d, sc.source), kind)
    run.meta["calibration_onset_s"] = t_on
    return run


_CSV = ["controller", "driver_model", "point", "variant", "side", "vut_speed",
        "lateral_velocity", "gvt_speed", "result", "reasons", "need"]


def _write_results(out: Path, verdicts: Sequence[Verdict]) -> None:
    keys = sorted({k for v in verdicts for k in v.measures})
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "results.csv.tmp"
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_CSV + keys)
        for v in verdicts:
            p = v.point
            w.writerow([v.controller, v.driver_model, p.id, p.variant, p.side, p.vut_speed,
                        p.lateral_velocity, "" if p.gvt_speed is None else p.gvt_speed,
                        v.result, "; ".join(v.reasons), v.need]
                       + ["" if v.measures.get(k) is None else v.measures[k] for k in keys])
    tmp.replace(out / "results.csv")


def summary_rows(verdicts: Sequence[Verdict]) -> list[tuple]:
    """(controller, driver model, case, side, passed, run, invalid, without contact) per
    group; case is the variant, or "<variant>, no GVT" for the converse points (where
    "without contact" counts all valid runs).

    Parameters
    ----------
    verdicts : from :func:`run_protocol` or :func:`evaluate`
    """
    groups: dict[tuple, list[Verdict]] = {}
    for v in verdicts:
        case = v.point.variant + (", no GVT" if v.point.converse else "")
        groups.setdefault((v.controller, v.driver_model, case, v.point.side), []).append(v)
    return [(*k, sum(v.passed for v in vs), sum(v.result != "invalid" for v in vs),
             sum(v.result == "invalid" for v in vs),
             sum(v.result != "invalid" and not v.measures.get("contact") for v in vs))
            for k, vs in groups.items()]


def _f(x, fmt=".2f") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return "-" if not math.isfinite(x) else format(x, fmt)
    return str(x)


def report_markdown(verdicts: Sequence[Verdict], params: MatrixParams | None = None,
                    criteria: Criteria | None = None) -> str:
    """The report: summary table, every point, and each failure with its reasons, what
    would pass it and its figure.

    Parameters
    ----------
    verdicts : from :func:`run_protocol`
    params, criteria : the matrix and criteria they were run with (for the header)
    """
    m = MatrixParams() if params is None else params
    c = Criteria() if criteria is None else criteria
    def kmh(vs):
        return f"{min(vs) / KMH:.0f}-{max(vs) / KMH:.0f} km/h"

    crossing = ("" if c.max_crossing_m is None
                else f", line crossing <= {c.max_crossing_m:g} m")
    lines = [f"# {PROTOCOL}: verdicts", "",
             "Euro NCAP ELK Car-to-Car Overtaking (Lane Departure Collisions protocol v1.1, "
             "October 2025, section 3.2.2) as run here: docs/protocols.md.", "",
             f"Matrix: unintentional {kmh(m.unintentional_speeds)} at "
             f"{', '.join(f'{v:g}' for v in m.lateral_velocities)} m/s, intentional "
             f"{kmh(m.intentional_speeds)} at "
             f"{', '.join(f'{v:g}' for v in m.intentional_lateral_velocities)} m/s; GVT "
             f"{m.gvt_speed_delta / KMH:.0f} km/h faster; sides {', '.join(m.sides)}. "
             f"Pass: no impact and a lateral separation of at least "
             f"{c.min_lateral_separation_m:g} m beside the GVT{crossing}; ISO 11270 "
             f"|a_y| <= 3 m/s^2 and jerk <= 5 m/s^3; without a GVT: no intervention "
             f"(|tau_c| <= {INTERVENTION_NM} Nm).", "",
             "## Summary: points passed out of points run", "",
             "| controller | driver model | case | side | passed / run | no contact | "
             "invalid |",
             "|---|---|---|---|---|---|---|"]
    for ctrl, dm, case, side, ok, n, inv, nc in summary_rows(verdicts):
        lines.append(f"| {ctrl} | {dm} | {case} | {side} | {ok} / {n} | {nc} | {inv} |")
    lines += ["", "## Every point", "",
              "| controller | driver | point | result | onset s | line s | min DTLE m | "
              "lat. sep. m | peak Nm | a_y | jerk |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for v in verdicts:
        ms = v.measures
        lines.append(f"| {v.controller} | {v.driver_model} | {v.point.id} | {v.result} | "
                     f"{_f(ms.get('onset_s'))} | {_f(ms.get('line_crossing_s'))} | "
                     f"{_f(ms.get('min_dtle_m'))} | {_f(ms.get('min_lateral_separation_m'))} | "
                     f"{_f(ms.get('max_abs_torque_nm'))} | {_f(ms.get('max_abs_ay_mps2'))} | "
                     f"{_f(ms.get('max_abs_jerk_mps3'))} |")
    bad = [v for v in verdicts if v.result != "pass"]
    lines += ["", "## Failed and invalid points", ""]
    if not bad:
        lines.append("None.")
    for v in bad:
        lines.append(f"### {v.point.id} ({v.controller}, {v.driver_model}): {v.result}")
        lines.append("")
        lines.append("- reasons: " + "; ".join(v.reasons))
        if v.need:
            lines.append(f"- to pass: {v.need}")
        if "figure" in v.measures:
            lines.append(f"- figure: ![{v.point.id}]({v.measures['figure']})")
        lines.append("")
    return "\n".join(lines) + "\n"


def parse_names(values: Sequence[str] | None, default: Sequence[str]) -> list[str]:
    """Comma- or repeat-separated names (``--controller rti,rti-intent``).

    Parameters
    ----------
    values : the option's values (None: not given)
    default : the names when not given
    """
    if not values:
        return list(default)
    return [n.strip() for v in values for n in v.split(",") if n.strip()]


class ProtocolError(ScenarioError):
    """Bad input to a protocol run (unknown controller or driver model)."""


def check_names(controllers: Sequence[str], driver_models: Sequence[str]) -> None:
    """Raise :class:`ProtocolError` naming the first unknown controller or driver model.

    Parameters
    ----------
    controllers : kinds or presets
    driver_models : names of :data:`DRIVER_MODELS`
    """
    for c in controllers:
        try:
            _controller(c)
        except ValueError as e:
            raise ProtocolError(f"--controller: {e}") from None
    for d in driver_models:
        if d not in DRIVER_MODELS:
            raise ProtocolError(f"--driver-model: unknown driver model {d!r}: expected one "
                                f"of {', '.join(DRIVER_MODELS)}")

