"""Scenarios: a frozen :class:`Scenario` and its TOML schema, validated on load.

Schema (units SI; every key not marked *required* is optional; unknown keys are errors)::

    name = "paper"             # required, str
    duration = 12.0            # required, s, > 0
    description = "..."        # str
    [road]                     # RoadParams: lane_width (m), lanes_left, lanes_right (int),
                               #             curvature (1/m; 0 with a profile)
    [road.profile]             # RoadProfile: the road along the arc length s of the
    s = [-20.0, 0.0, 50.0]     #   reference line (m, strictly increasing, s[0] <= 0);
    kappa = [0.0, 0.0, 0.01]   #   its curvature at each s (1/m); the lane boundaries
    boundaries = [[...], ...]  #   (m, lanes_right + lanes_left + 2 rows, right to left,
                               #   each len(s) values); lane j spans rows j + lanes_right
                               #   and j + lanes_right + 1; linear in s, clamped at the ends
    [ego]
    speed = 10.6               # required, m/s, > 0
    [driver]                   # DriverParams
    model = "paper"            # the driver model: "paper" (default, the keys below), or
                               #   "two-point", "preview", "neuromuscular": the shared keys
                               #   (maneuver, direction, start, duration, J, b, k,
                               #   align_comp) and the fields of the model's record
                               #   (params.TwoPointDriverParams, ...); a key of another
                               #   model is an error (docs/drivers.md, "The library")
    maneuver = "lane-change"   # required: "lane-change" or "keep-lane"
    direction = "left"         # "left" / "right"; required for a lane change
    start = 2.0                # s; required for a lane change
    duration = 5.0             # s; required for a lane change
    behaviour = "compliant"    # "compliant" or "stiff"
    resist_torque = 0.0        # Nm; > 0: once he feels the assistance he pushes against it
                               #   with this torque and does not yield
    # also: amplitude (rad), threshold (Nm), reaction_time (s), blend_time (s), stiff_gain,
    # stiff_damping, lk_bandwidth (rad/s), lk_damping, align_comp, J (kg m^2), b (Nm s/rad),
    # k (Nm/rad) of the arms, cocontraction (1/Nm), cocontraction_time (s)
    [[targets]]                # any number; TargetSpec
    lane = 1                   # required, int, an existing lane relative to the EV's
    gap = -48.2                # required, m, CoG to CoG at t = 0; negative = behind
    speed = 20.0               # required, m/s, >= 0
    desired_speed = 20.0       # m/s; defaults to speed
    reacts = true              # bool
    [robot]                    # RobotParams (sim.robot): a steering robot's drift profile
    lateral_velocity = 0.5     #   replaces the lane change's sine (m/s; also ramp_time,
                               #   settle_time, release_time in s, shape "arc" or
                               #   "half-sine"); needs a [driver] lane change
    [controller]
    kind = "rti"               # "rti", "exact", "none" or "angle-mpc" (baseline)
    identify = false           # identify J_eq, b_eq, k_eq online (docs/drivers.md)
    prediction = "paper"       # "paper" (the paper's (7)) or "intent" (driver torque carried)
    probe = 0.0                # Nm, 0..0.2: two-tone identification probe (with identify)
    # parameter overrides, each a table mapping to the dataclass's fields:
    [vehicle] [steering] [idm] [mpc] [safety] [plant]
    [monitor]                  # MonitorParams of the EPS-side safety monitor (control.guard)
    [validation]               # ValidationParams of the measurement validator
    [faults]                   # FaultParams (sim.sensors); every key defaults to "no fault"
    seed = 1                   # int >= 0, seed of the fault generators
    ey_noise = 0.05            # m, std of the noise on the measured e_y
    epsi_noise = 0.005         # rad, on e_psi
    theta_noise = 0.005        # rad, on the wheel angle
    tv_range_noise = 0.5       # m, on each TV's measured s
    delay = 0.1                # s, measurement delay (uncompensated)
    dropout = 0.1              # probability that a measurement update is lost (the
                               #   controller gets the previous one again, TVs aged)
    nan_rate = 0.01            # probability that one measured value is NaN
    solver_fail_rate = 0.05    # probability that a solve is made to fail
    eps_gain = 0.8             # the EPS applies this fraction of the command (0..1.5)
    tv_late = 1.0              # s, TVs are invisible to the sensors for the first tv_late s
    [replay]                   # ReplayParams: recorded traffic, replayed (sim.replay);
    reactive = false           #   not with [[targets]]; true: a vehicle the EV's body
                               #   enters the lane of, ahead of it, is driven by the IDM
    [[replay.vehicles]]        # RecordedVehicle, any number
    id = 31                    # required, int, unique (the source's id)
    length = 4.8               # required, m
    width = 1.9                # required, m
    static = false             # a static obstacle: one sample, never moves
    t = [0.0, 0.1]             # required, s, strictly increasing
    s = [12.0, 14.5]           # required, m along the reference line
    ey = [3.5, 3.5]            # required, m, positive to the left
    v = [25.0, 25.0]           # required, m/s along the road
    heading = [0.0, 0.0]       # rad relative to the reference line (optional)

Errors are :class:`ScenarioError` (a ``ValueError``) with the file, the key and what was
expected, e.g. ``paper.toml: targets.0.lane = 2: expected an existing lane (-0 .. 1)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..params import (
    DRIVER_SHARED_KEYS,
    EGO_SPEED_RANGE,
    MAX_DURATION,
    PLANT_RATE_STEP,
    DriverParams,
    FaultParams,
    IDMParams,
    MonitorParams,
    MPCParams,
    PlantParams,
    RecordedVehicle,
    ReplayParams,
    RoadParams,
    RoadProfile,
    RobotParams,
    SafetyParams,
    SteeringParams,
    TargetSpec,
    ValidationParams,
    VehicleParams,
    monitor_profile,
)
from ..registry import controller_kinds, driver_model_names, driver_record, driver_records
from ..road import has_lane, lane_span

__all__ = [
    "Scenario",
    "ScenarioError",
    "scenario_from_dict",
    "scenario_to_dict",
    "read_scenario",
]

PREDICTIONS = ("paper", "intent")

# Parameter sections: TOML table name -> Scenario field / dataclass.
_PARAM_SECTIONS: tuple[tuple[str, type], ...] = (
    ("road", RoadParams),
    ("vehicle", VehicleParams),
    ("steering", SteeringParams),
    ("idm", IDMParams),
    ("mpc", MPCParams),
    ("safety", SafetyParams),
    ("plant", PlantParams),
    ("monitor", MonitorParams),
    ("validation", ValidationParams),
    ("faults", FaultParams),
)


class ScenarioError(ValueError):
    """A scenario that does not follow the schema; the message names file, key, expectation."""


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment: road, EV, driver, traffic, parameters, duration."""

    name: str
    """Scenario name."""
    duration: float
    """Simulated time [s]."""
    ego_speed: float
    """EV speed, held by the driver [m/s]."""
    driver: DriverParams = field(default_factory=DriverParams)
    """The simulated driver."""
    driver_model: Any = None
    """The record of his model's own ``[driver]`` keys (e.g.
    :class:`~steerguard.params.TwoPointDriverParams`); None for the paper's driver."""
    targets: tuple[TargetSpec, ...] = ()
    """Target vehicles at t = 0."""
    controller: str = "rti"
    """Controller kind: "rti", "exact", "none" or "angle-mpc"."""
    identify: bool = False
    """Whether the controller identifies J_eq, b_eq, k_eq online ([controller] identify)."""
    prediction: str = "paper"
    """Prediction model: "paper" or "intent" ([controller] prediction)."""
    probe: float = 0.0
    """Amplitude of the identification probe [Nm], 0 to 0.2 ([controller] probe; used with
    ``identify``; 0: off)."""
    road: RoadParams = field(default_factory=RoadParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    steering: SteeringParams = field(default_factory=SteeringParams)
    idm: IDMParams = field(default_factory=IDMParams)
    mpc: MPCParams = field(default_factory=MPCParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    plant: PlantParams = field(default_factory=PlantParams)
    monitor: MonitorParams = field(default_factory=MonitorParams)
    """Limits of the EPS-side safety monitor every command passes through."""
    validation: ValidationParams = field(default_factory=ValidationParams)
    """Ranges of the measurement validation in front of the controller."""
    faults: FaultParams = field(default_factory=FaultParams)
    """Faults injected into sensors, solver and EPS (default: none)."""
    robot: RobotParams | None = None
    """A steering robot's profile as the driver's lane-change intent ([robot]; None: the
    driver's own sine)."""
    replay: ReplayParams | None = None
    """Recorded traffic replayed along the road ([replay]; None: none)."""
    description: str = ""
    """One line on what the scenario shows."""
    source: str = ""
    """Where it was loaded from (a path or "<dict>"); not part of the schema."""

    def _check_ranges(self, src: str) -> None:
        """What the plant and the OCP can hold: the ranges of MAX_DURATION,
        EGO_SPEED_RANGE and PLANT_RATE_STEP (their docstrings give the reasons)."""
        T_mpc, dt = self.mpc.T_mpc, self.plant.dt
        if not T_mpc <= self.duration <= MAX_DURATION:
            raise ScenarioError(f"{src}: duration = {self.duration!r}: expected {T_mpc:g} s "
                                f"(one solve, mpc.T_mpc) to {MAX_DURATION:g} s (one manoeuvre)")
        lo, hi = EGO_SPEED_RANGE
        if not lo <= self.ego_speed <= hi:
            raise ScenarioError(f"{src}: ego.speed = {self.ego_speed!r}: expected {lo:g} to "
                                f"{hi:g} m/s (where the assistance acts and the dynamic "
                                "bicycle model holds at the plant step)")
        for key, v in (("Ts", self.mpc.Ts), ("T_mpc", T_mpc)):
            n = v / dt
            if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
                raise ScenarioError(f"{src}: mpc.{key} = {v!r}: expected a whole multiple of "
                                    f"the plant step plant.dt = {dt:g} s (each move is held "
                                    "for whole plant steps)")
        vp, vx = self.vehicle, self.ego_speed
        rate = (2.0 * (vp.Cf + vp.Cr) / (vp.m * vx)
                + 2.0 * (vp.Cf * vp.lf ** 2 + vp.Cr * vp.lr ** 2) / (vp.I * vx))
        if rate * dt > PLANT_RATE_STEP:
            raise ScenarioError(f"{src}: plant.dt = {dt!r}: expected at most "
                                f"{PLANT_RATE_STEP / rate:.3g} s, the step that resolves the "
                                f"lateral dynamics ({rate:.3g} 1/s at ego.speed = {vx:g} m/s; "
                                "PLANT_RATE_STEP)")

    def __post_init__(self) -> None:
        src = self.source or "<scenario>"
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ScenarioError(f"{src}: duration = {self.duration!r}: expected a positive time")
        if not (math.isfinite(self.ego_speed) and self.ego_speed > 0):
            raise ScenarioError(f"{src}: ego.speed = {self.ego_speed!r}: expected a positive "
                                "speed in m/s")
        self._check_ranges(src)
        if self.controller not in controller_kinds():
            raise ScenarioError(f"{src}: controller.kind = {self.controller!r}: expected one "
                                f"of {controller_kinds()}")
        if self.prediction not in PREDICTIONS:
            raise ScenarioError(f"{src}: controller.prediction = {self.prediction!r}: expected "
                                f"one of {PREDICTIONS}")
        if not (math.isfinite(self.probe) and 0.0 <= self.probe <= 0.2):
            raise ScenarioError(f"{src}: controller.probe = {self.probe!r}: expected a torque "
                                "from 0 to 0.2 Nm")
        if self.road.profile is not None:
            r, left = lane_span(self.road, 0, 0.0)
            half = 0.5 * self.vehicle.width
            if not r + half <= 0.0 <= left - half:
                raise ScenarioError(f"{src}: road.profile.boundaries: the starting lane spans "
                                    f"{r:.3g} to {left:.3g} m at s = 0; expected it to hold "
                                    f"the EV at e_y = 0 (width {self.vehicle.width:g} m)")
        lo, hi = -self.road.lanes_right, self.road.lanes_left
        for i, t in enumerate(self.targets):
            if not has_lane(self.road, t.lane):
                raise ScenarioError(f"{src}: targets.{i}.lane = {t.lane}: expected an existing "
                                    f"lane, from {lo} to {hi} (see [road] lanes_left/right)")
            if t.lane == 0 and abs(t.gap) < self.vehicle.length:
                raise ScenarioError(f"{src}: targets.{i}.gap = {t.gap}: overlaps the EV; "
                                    f"expected |gap| >= the car length {self.vehicle.length} m")
            for j, o in enumerate(self.targets[:i]):
                if o.lane == t.lane and abs(o.gap - t.gap) < self.vehicle.length:
                    raise ScenarioError(f"{src}: targets.{i}.gap = {t.gap}: overlaps "
                                        f"targets.{j}; expected at least a car length apart")
        if self.replay is not None and self.replay.vehicles and self.targets:
            raise ScenarioError(f"{src}: replay.vehicles: with [[targets]]: expected either "
                                "recorded vehicles or IDM targets, not both")
        d = self.driver
        if self.robot is not None and d.maneuver != "lane-change":
            raise ScenarioError(f"{src}: robot: expected a [driver] lane change "
                                f"(maneuver = \"lane-change\"), got {d.maneuver!r}")
        if d.maneuver == "lane-change" and not has_lane(self.road, d.sign):
            raise ScenarioError(f"{src}: driver.direction = {d.direction!r}: the road has no "
                                f"lane there (lanes_left = {hi}, lanes_right = {-lo})")


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (a message stays one short line, and a
    deeply nested value cannot overflow the recursion of ``repr``)."""
    try:
        r = repr(value)
    except RecursionError:
        r = f"<{type(value).__name__} nested too deeply>"
    r = r.replace("\n", " ")
    return r if len(r) <= limit else r[:limit - 3] + "..."


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, str(tp))


def _coerce(src: str, key: str, value: Any, tp: Any) -> Any:
    """Check ``value`` against the field type ``tp`` (float accepts integers)."""
    args = typing.get_args(tp)
    if args and type(None) in args:  # Optional[X]: TOML has no null, so it is just X
        tp = next(a for a in args if a is not type(None))
    ok = (isinstance(value, bool) if tp is bool else
          isinstance(value, int) and not isinstance(value, bool) if tp is int else
          isinstance(value, (int, float)) and not isinstance(value, bool) if tp is float else
          isinstance(value, str) if tp is str else True)
    if not ok:
        raise ScenarioError(f"{src}: {key} = {short_repr(value)}: expected {_type_name(tp)}")
    return float(value) if tp is float else value


@functools.cache
def _type_hints(cls: type) -> dict:
    """The resolved field types of dataclass ``cls`` (resolving them is costly: once)."""
    return typing.get_type_hints(cls)


def _build(cls: type, table: Any, src: str, prefix: str, required: tuple[str, ...] = ()):
    """Make dataclass ``cls`` from a TOML table, naming the key on any error."""
    names = [f.name for f in fields(cls)]
    check_top(table, src, names, required, ScenarioError, prefix)
    hints = _type_hints(cls)
    kw = {k: _coerce(src, f"{prefix}.{k}", v, hints[k]) for k, v in table.items()}
    try:
        return cls(**kw)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as e:
        # The dataclasses say "Cls.field = value: expected ..."; name the key instead.
        msg = str(e)
        for n in names:
            if msg.startswith((f"{cls.__name__}.{n} ", f"{cls.__name__}.{n}:")):
                msg = f"{prefix}.{n}" + msg[len(cls.__name__) + 1 + len(n):]
                break
        raise ScenarioError(f"{src}: {msg}") from None


_TOP = {"name", "duration", "description", "ego", "driver", "targets", "controller", "robot",
        "replay", *(s for s, _ in _PARAM_SECTIONS)}


def check_top(d: Any, src: str, allowed, required: tuple[str, ...],
              error: type[Exception], prefix: str = "") -> None:
    """Check a table of a TOML-shaped file (its top level, or the table ``prefix``): a
    table, with no unknown key and every required one.

    Parameters
    ----------
    d : Any
        The parsed file.
    src : str
        Its name, for the message.
    allowed : set or sequence of str
        The keys it may have (a set is listed sorted in the message, a sequence in order).
    required : tuple of str
        The keys it must have.
    error : type
        The exception raised, naming ``src`` and the key.
    prefix : str
        The table's dotted name; "" for the top level.
    """
    at = f"{prefix}." if prefix else ""
    if not isinstance(d, dict):
        raise error(f"{src}: {prefix} = {short_repr(d)}: expected a table" if prefix
                    else f"{src}: expected a table at the top level")
    unknown = [k for k in d if k not in allowed]
    if unknown:
        names = sorted(allowed) if isinstance(allowed, (set, frozenset)) else allowed
        raise error(f"{src}: {at}{unknown[0]}: unknown key; expected one of "
                    f"{', '.join(names)}")
    for r in required:
        if r not in d:
            raise error(f"{src}: {at}{r}: missing key")


def scenario_from_dict(d: dict, source: str = "<dict>") -> Scenario:
    """Build and validate a :class:`Scenario` from a dict shaped like the TOML schema.

    Parameters
    ----------
    d : dict
        The scenario's tables, as parsed from TOML (SI units).
    source : str, optional
        Where ``d`` came from (a file name), for the error messages.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming ``source``, the (dotted) key and what was expected.
    """
    src = str(source)
    check_top(d, src, _TOP, (), ScenarioError)
    for r in ("name", "duration", "ego"):
        if r not in d:
            raise ScenarioError(f"{src}: {r}: missing key" + (" (a table [ego] with speed)"
                                                              if r == "ego" else ""))
    name = _coerce(src, "name", d["name"], str)
    duration = _coerce(src, "duration", d["duration"], float)
    description = _coerce(src, "description", d.get("description", ""), str)

    ego = d["ego"]
    if not isinstance(ego, dict):
        raise ScenarioError(f"{src}: ego = {short_repr(ego)}: expected a table")
    if set(ego) - {"speed"}:
        raise ScenarioError(f"{src}: ego.{sorted(set(ego) - {'speed'})[0]}: unknown key; "
                            "expected speed")
    if "speed" not in ego:
        raise ScenarioError(f"{src}: ego.speed: missing key")
    speed = _coerce(src, "ego.speed", ego["speed"], float)
    if not speed > 0:
        raise ScenarioError(f"{src}: ego.speed = {ego['speed']!r}: expected a positive speed "
                            "in m/s")

    driver, driver_model = _driver(d.get("driver", {"maneuver": "keep-lane"}), src)

    raw_targets = d.get("targets", [])
    if not isinstance(raw_targets, list):
        raise ScenarioError(f"{src}: targets: expected an array of tables [[targets]]")
    targets = tuple(_build(TargetSpec, t, src, f"targets.{i}", ("lane", "gap", "speed"))
                    for i, t in enumerate(raw_targets))

    ctl = d.get("controller", {})
    ctl_keys = {"kind", "identify", "prediction", "probe"}
    if not isinstance(ctl, dict) or set(ctl) - ctl_keys:
        bad = sorted(set(ctl) - ctl_keys)[0] if isinstance(ctl, dict) else ""
        raise ScenarioError(f"{src}: controller{'.' + bad if bad else ''}: unknown key; "
                            "expected a table with kind, identify, prediction, probe")
    kind = _coerce(src, "controller.kind", ctl.get("kind", "rti"), str)
    identify = _coerce(src, "controller.identify", ctl.get("identify", False), bool)
    prediction = _coerce(src, "controller.prediction", ctl.get("prediction", "paper"), str)
    probe = _coerce(src, "controller.probe", ctl.get("probe", 0.0), float)

    params = {sec: _build(cls, _with_profile(cls, d.get(sec, {}), src), src, sec)
              for sec, cls in _PARAM_SECTIONS}
    robot = _build(RobotParams, d["robot"], src, "robot") if "robot" in d else None
    replay = _replay(d["replay"], src) if "replay" in d else None
    return Scenario(name=name, duration=duration, ego_speed=speed, driver=driver,
                    driver_model=driver_model, targets=targets, controller=kind,
                    identify=identify, prediction=prediction, probe=probe, robot=robot,
                    replay=replay,
                    description=description, source=src,
                    **params)


_SAMPLED = ("t", "s", "ey", "v", "heading")


def _replay(table: Any, src: str) -> ReplayParams:
    """The ``[replay]`` table: recorded vehicles, each a :class:`RecordedVehicle`."""
    check_top(table, src, ("reactive", "vehicles"), (), ScenarioError, "replay")
    reactive = _coerce(src, "replay.reactive", table.get("reactive", False), bool)
    raw = table.get("vehicles", [])
    if not isinstance(raw, list):
        raise ScenarioError(f"{src}: replay.vehicles: expected an array of tables "
                            "[[replay.vehicles]]")
    names = [f.name for f in fields(RecordedVehicle)]
    vehicles = []
    for i, v in enumerate(raw):
        key = f"replay.vehicles.{i}"
        check_top(v, src, names, ("id", "length", "width", "t", "s", "ey", "v"),
                  ScenarioError, key)
        kw = {}
        for k, x in v.items():
            if k in _SAMPLED:
                if not isinstance(x, list) or not all(
                        isinstance(e, (int, float)) and not isinstance(e, bool) for e in x):
                    raise ScenarioError(f"{src}: {key}.{k}: expected an array of numbers")
                kw[k] = tuple(float(e) for e in x)
            else:
                kw[k] = _coerce(src, f"{key}.{k}", x, {"id": int, "static": bool}.get(k, float))
        try:
            vehicles.append(RecordedVehicle(**kw))
        except ValueError as e:
            raise ScenarioError(f"{src}: {key}: {e}") from None
    try:
        return ReplayParams(vehicles=tuple(vehicles), reactive=reactive)
    except ValueError as e:
        raise ScenarioError(f"{src}: replay: {e}") from None


def _with_profile(cls: type, table: Any, src: str) -> Any:
    """``[monitor] profile = "vw-mqb"``: that profile's limits, then the table's own keys;
    ``[road.profile]``: the :class:`RoadProfile` it describes."""
    if cls is RoadParams and isinstance(table, dict) and "profile" in table:
        return {**table, "profile": _road_profile(table["profile"], src)}
    if cls is not MonitorParams or not isinstance(table, dict) or "profile" not in table:
        return table
    try:
        base = monitor_profile(table["profile"])
    except ValueError as e:
        raise ScenarioError(f"{src}: monitor.profile: {e}") from None
    return {**dataclasses.asdict(base), **table}


_PROFILE_KEYS = ("s", "kappa", "boundaries")


def _road_profile(prof: Any, src: str) -> RoadProfile:
    """The ``[road.profile]`` table as a :class:`RoadProfile`, naming the key on any error."""
    if not isinstance(prof, dict):
        raise ScenarioError(f"{src}: road.profile = {short_repr(prof)}: expected a table "
                            "[road.profile] with s, kappa, boundaries")
    check_top(prof, src, _PROFILE_KEYS, _PROFILE_KEYS, ScenarioError, "road.profile")

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    for k in ("s", "kappa"):
        v = prof[k]
        if not isinstance(v, list) or not all(number(x) for x in v):
            raise ScenarioError(f"{src}: road.profile.{k} = {short_repr(v)}: expected an "
                                "array of numbers")
    b = prof["boundaries"]
    if not isinstance(b, list) or not all(isinstance(r, list) and all(number(x) for x in r)
                                          for r in b):
        raise ScenarioError(f"{src}: road.profile.boundaries = {short_repr(b)}: expected an "
                            "array of arrays of numbers (one row per lane boundary, m)")
    try:
        return RoadProfile(s=tuple(prof["s"]), kappa=tuple(prof["kappa"]),
                           boundaries=tuple(tuple(r) for r in b))
    except ValueError as e:
        msg = str(e)
        if msg.startswith("RoadProfile"):
            msg = "road.profile" + msg[len("RoadProfile"):]
        raise ScenarioError(f"{src}: {msg}") from None


def driver_keys(model: str) -> tuple[str, ...]:
    """The ``[driver]`` keys driver model ``model`` takes: every :class:`DriverParams`
    field for the paper's driver; else the shared keys (the manoeuvre and the relaxed arms,
    :data:`~steerguard.params.DRIVER_SHARED_KEYS`) and the fields of its record.

    Parameters
    ----------
    model : str
        A driver model's name.
    """
    if model == "paper":
        return tuple(f.name for f in fields(DriverParams))
    rec = driver_record(model)
    return DRIVER_SHARED_KEYS + (tuple(f.name for f in fields(rec)) if rec else ())


def _owner(key: str, but: str) -> str | None:
    """A driver model other than ``but`` that has ``key``, if any."""
    return next((m for m in ("paper", *driver_records())
                 if m != but and key in driver_keys(m)), None)


def _driver(drv: Any, src: str) -> tuple[DriverParams, Any]:
    """The ``[driver]`` table: :class:`DriverParams` (the paper's driver, or the shared
    keys of another model) and the record of the model's own keys (None for the paper's
    driver and for a model registered without a record)."""
    if not isinstance(drv, dict):
        raise ScenarioError(f"{src}: driver = {drv!r}: expected a table")
    model = _coerce(src, "driver.model", drv.get("model", "paper"), str)
    if model not in driver_model_names():
        raise ScenarioError(f"{src}: driver.model = {model!r}: expected one of "
                            f"{', '.join(driver_model_names())}")
    allowed = driver_keys(model)
    for k in drv:
        if k not in allowed:
            owner = _owner(k, model)
            if owner is None:
                continue  # an unknown key: _build names it
            raise ScenarioError(f"{src}: driver.{k}: a key of the {owner!r} driver model, "
                                f"not of driver.model = {model!r}; expected one of "
                                f"{', '.join(allowed)}")
    # The paper's driver needs his manoeuvre; a lane change needs its timing.
    required = ("maneuver",) if model == "paper" else ()
    if drv.get("maneuver") == "lane-change":
        required += ("direction", "start", "duration")
    if model == "paper":
        return _build(DriverParams, drv, src, "driver", required), None
    rec = driver_record(model)
    own = () if rec is None else tuple(f.name for f in fields(rec))
    shared = {k: v for k, v in drv.items() if k not in own}
    driver = _build(DriverParams, shared, src, "driver", required)
    if rec is None:
        return driver, None
    # Unknown keys were named by _build above (they are not DriverParams fields either).
    return driver, _build(rec, {k: v for k, v in drv.items() if k in own}, src, "driver")


def _table(obj) -> dict:
    return {k: v for k, v in dataclasses.asdict(obj).items() if v is not None}


def scenario_to_dict(sc: Scenario) -> dict:
    """The TOML-shaped dict of ``sc`` (every parameter written out); the inverse of
    :func:`scenario_from_dict` up to ``source``.

    Parameters
    ----------
    sc : Scenario
        The scenario to write out.

    Returns
    -------
    dict
        Tables and values of the TOML schema (SI units).
    """
    out: dict = {"name": sc.name, "duration": sc.duration}
    if sc.description:
        out["description"] = sc.description
    out["ego"] = {"speed": sc.ego_speed}
    out["driver"] = _table(sc.driver)
    if sc.driver.model != "paper":  # the shared keys and the model's own
        out["driver"] = {k: v for k, v in out["driver"].items() if k in DRIVER_SHARED_KEYS}
        if sc.driver_model is not None:
            out["driver"].update(_table(sc.driver_model))
    out["targets"] = [_table(t) for t in sc.targets]
    out["controller"] = {"kind": sc.controller, "identify": sc.identify,
                         "prediction": sc.prediction}
    if sc.probe:  # written only when on, so older files round-trip unchanged
        out["controller"]["probe"] = sc.probe
    for sec, _ in _PARAM_SECTIONS:
        out[sec] = _table(getattr(sc, sec))
    if sc.road.profile is not None:  # TOML arrays
        pr = sc.road.profile
        out["road"]["profile"] = {"s": list(pr.s), "kappa": list(pr.kappa),
                                  "boundaries": [list(r) for r in pr.boundaries]}
    if sc.robot is not None:  # written only when set, so older files round-trip unchanged
        out["robot"] = _table(sc.robot)
    if sc.replay is not None:  # likewise
        # Fields read directly (numbers and tuples of numbers): dataclasses.asdict would
        # deep-copy every sample, 30 ms for a 26-vehicle scene's record.
        out["replay"] = {"reactive": sc.replay.reactive, "vehicles": [
            {f.name: (list(x) if isinstance(x, tuple) else x)
             for f in dataclasses.fields(v) if (x := getattr(v, f.name)) != ()}
            for v in sc.replay.vehicles]}
    return out


MAX_NESTING = 8
"""Deepest nesting of arrays and tables a scenario or sweep file may have [-] (the schema
needs 4: ``controllers`` > a variant > ``set`` > a list value)."""

MAX_FILE_BYTES = 1_000_000
"""Largest scenario or sweep file read [bytes] (the shipped ones are below 5 kB)."""


def _depth(d: Any) -> int:
    """Nesting depth of arrays and tables in ``d``, without recursion."""
    deepest, stack = 0, [(d, 0)]
    while stack:
        v, n = stack.pop()
        if isinstance(v, dict | list):
            if n + 1 > MAX_NESTING:
                return n + 1
            deepest = max(deepest, n + 1)
            stack.extend((x, n + 1) for x in (v.values() if isinstance(v, dict) else v))
    return deepest


def read_toml(path: str | Path, error: type[Exception] = ValueError) -> dict:
    """Parse a TOML file; an unreadable file, one that is not UTF-8, bad TOML or nesting
    deeper than :data:`MAX_NESTING` raises ``error`` naming the file.

    Parameters
    ----------
    path : str or Path
        TOML file.
    error : type of Exception, optional
        Exception class raised on failure.

    Returns
    -------
    dict
    """
    path = Path(path)
    try:
        if path.is_file() and path.stat().st_size > MAX_FILE_BYTES:
            raise error(f"{path}: {path.stat().st_size} bytes: expected a scenario or sweep "
                        f"file of at most {MAX_FILE_BYTES} bytes")
        text = path.read_bytes().decode("utf-8")
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start}): expected a TOML file") from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {str(e).splitlines()[0]}") from None
    except RecursionError:
        raise error(f"{path}: arrays or tables nested too deeply: expected at most "
                    f"{MAX_NESTING} levels") from None
    if _depth(d) > MAX_NESTING:
        raise error(f"{path}: arrays or tables nested too deeply: expected at most "
                    f"{MAX_NESTING} levels")
    return d


def read_scenario(path: str | Path) -> Scenario:
    """Load and validate one TOML scenario file.

    Parameters
    ----------
    path : str or Path
        Scenario TOML file.

    Returns
    -------
    Scenario
        The validated scenario, its ``source`` the path; a ScenarioError names the file,
        the key and what was expected.
    """
    return scenario_from_dict(read_toml(path, ScenarioError), str(path))
