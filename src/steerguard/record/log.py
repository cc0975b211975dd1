"""The one log type of a run: the only input of metrics and plots (docs/architecture.md, habit 7).

A :class:`RunLog` holds the fine-step trace, the controller's open-loop plans and the run's
metadata. :meth:`RunLog.save` writes ``log.csv``, ``plans.csv`` and ``meta.json`` into a
folder; :meth:`RunLog.load` reads them back. The summary (``summary.json``) is computed from
a log by :mod:`steerguard.analysis.metrics` and written beside it.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..scenario.schema import Scenario, ScenarioError, scenario_from_dict, scenario_to_dict
from ..state import NX, STATE_FIELDS, ControllerReport, DriverReport
from . import files as _files

_SECTIONS = ("vehicle", "steering", "mpc", "road", "safety", "idm", "plant", "driver",
             "monitor", "validation", "faults")

__all__ = ["RunLog", "RunRecord", "TRACE_COLUMNS", "PLAN_COLUMNS", "write_atomic"]

_STATE_NAMES = [f.name for f in STATE_FIELDS]  # vx vy r epsi ey s theta theta_dot
TRACE_COLUMNS = ["t", *_STATE_NAMES, "tau_c", "tau_cmd", "tau_d", "delta"]
"""Columns of log.csv before the optional ``override`` column (1 while the safety monitor
held the assistance out) and the per-TV columns tv{i}_s, tv{i}_ey, tv{i}_v (SI units):
``tau_c`` is the torque the EPS applied, ``tau_cmd`` the command sent, i.e. the safety
monitor's output."""
PLAN_COLUMNS = ["t", "i", "u", *_STATE_NAMES, "ey_min", "ey_max"]
"""Columns of plans.csv: one row per solve (``t``) and prediction index ``i`` = 0..N."""


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through an exclusively created temporary file, so a crash
    never leaves half a file where a result was and no planted link is written through
    (:func:`steerguard.record.files.write_atomic`).

    Parameters
    ----------
    path : Path
        File to write (its folder must exist).
    text : str
        Its whole content.
    """
    _files.write_atomic(path, text)


@dataclass(frozen=True)
class RunRecord:
    """What ran: the scenario, the controller's name and report, what the world's parts
    did, and the timings. The typed form of a log's ``meta``."""

    scenario: Scenario
    """The scenario that ran (its parameter records are the parameters used)."""
    controller: str
    """The name the controller ran under: its kind, or a preset's or sweep variant's name."""
    report: ControllerReport
    """What the controller is (its kind) and ended with."""
    driver: DriverReport
    """What the simulated driver did."""
    monitor: dict
    """The EPS safety monitor's own counters (for diagnosis)."""
    sensors_dropped: int = 0
    """Measurement updates lost to the dropout fault [-]."""
    tv_lanes: tuple[int, ...] = ()
    """Each TV's lane [-]."""
    final_lane: int = 0
    """The lane the EV ended in [-]."""
    wall_s: float = 0.0
    """Wall time of the closed loop [s]."""
    traffic: str = "ours"
    """Who drove the TVs ("ours", "sumo")."""
    can: dict | None = None
    """The CAN bus counters of a run through a bus; None otherwise."""
    tv_length: tuple[float, ...] = ()
    """Each TV's length [m] (empty: the EV's, ``VehicleParams.length``)."""
    tv_width: tuple[float, ...] = ()
    """Each TV's width [m] (empty: the EV's, ``VehicleParams.width``)."""

    @property
    def realtime_factor(self) -> float | None:
        """Simulated seconds per wall second [-]."""
        return self.scenario.duration / self.wall_s if self.wall_s > 0 else None

    def to_dict(self) -> dict:
        """The JSON form saved as ``meta.json`` (and read by :meth:`from_dict`)."""
        sc = self.scenario
        params = {sec: asdict(getattr(sc, sec)) for sec in _SECTIONS}
        params["robot"] = None if sc.robot is None else asdict(sc.robot)
        rep, drv = self.report, self.driver
        out = {
            "scenario": sc.name, "controller": self.controller,
            "controller_kind": rep.kind, "dt": sc.plant.dt, "duration": sc.duration,
            "ego_speed": sc.ego_speed, "targets": [asdict(t) for t in sc.targets],
            "params": params, "monitor": dict(self.monitor),
            "sensors": {"dropped": self.sensors_dropped},
            "driver": {"amplitude_rad": drv.amplitude_rad, "felt_s": drv.felt_s,
                       "yield_s": drv.yield_s, "resist_s": drv.resist_s,
                       "target_lane": drv.target_lane, "arm": drv.arm,
                       "max_arm_stiffness": drv.max_arm_stiffness},
            "identified": rep.identified, "prediction": rep.prediction,
            "probe_nm": float(rep.probe_nm or 0.0), "model_history": rep.history,
            "source": sc.source, "wall_s": self.wall_s,
            "realtime_factor": self.realtime_factor, "tv_lanes": list(self.tv_lanes),
            "final_lane": self.final_lane, "traffic": self.traffic,
            "scenario_file": scenario_to_dict(sc),
        }
        if self.can is not None:
            out["can"] = self.can
        if self.tv_length or self.tv_width:
            out["tv_length"], out["tv_width"] = list(self.tv_length), list(self.tv_width)
        return out

    @classmethod
    def from_dict(cls, meta: dict) -> RunRecord:
        """The record of a saved ``meta.json``.

        Parameters
        ----------
        meta : dict
            As written by :meth:`to_dict`.
        """
        src = str(meta.get("source", "") or "<run>")
        d = meta.get("scenario_file")
        try:
            sc = scenario_from_dict(d if d is not None else _legacy_scenario(meta), src)
        except ScenarioError:  # a hand-made or damaged meta: the defaults
            sc = scenario_from_dict(_legacy_scenario({}), src)
        drv = meta.get("driver", {})
        rep = ControllerReport(str(meta.get("controller_kind", meta.get("controller", ""))),
                               prediction=meta.get("prediction"),
                               identified=meta.get("identified"),
                               probe_nm=float(meta.get("probe_nm", 0.0) or 0.0),
                               history=meta.get("model_history"))
        return cls(sc, str(meta.get("controller", "")), rep,
                   DriverReport(**{k: drv.get(k) for k in DriverReport.__dataclass_fields__}),
                   dict(meta.get("monitor", {})),
                   int(meta.get("sensors", {}).get("dropped", 0)),
                   tuple(meta.get("tv_lanes", ())), int(meta.get("final_lane", 0)),
                   float(meta.get("wall_s", 0.0)), str(meta.get("traffic", "ours")),
                   meta.get("can"),
                   tuple(float(v) for v in meta.get("tv_length", ())),
                   tuple(float(v) for v in meta.get("tv_width", ())))


def _legacy_scenario(meta: dict) -> dict:
    """The TOML-shaped scenario of a meta.json without ``scenario_file`` (a log written
    before the typed record, or a hand-made one): its parameter tables, defaults elsewhere."""
    p = meta.get("params") or {}

    def table(d) -> dict:
        return {k: v for k, v in (d or {}).items() if v is not None}

    d = {"name": str(meta.get("scenario") or "run"),
         "duration": float(meta.get("duration") or 1.0),
         "ego": {"speed": float(meta.get("ego_speed") or 10.0)},
         "driver": table(p.get("driver")) or {"maneuver": "keep-lane"},
         "targets": [table(t) for t in meta.get("targets", [])]}
    for sec in _SECTIONS:
        if sec != "driver" and p.get(sec):
            d[sec] = table(p[sec])
    if "dt" in meta and "plant" not in d:
        d["plant"] = {"dt": float(meta["dt"])}
    return d


@dataclass
class RunLog:
    """Trace of one closed-loop run.

    Arrays are per fine step k (length K) unless said otherwise.
    """

    t: np.ndarray
    """Time [s], (K,)."""
    x: np.ndarray
    """True augmented state laid out as steerguard.state.X, (K, NX)."""
    tau_c: np.ndarray
    """Corrective torque applied to the column [Nm], (K,)."""
    tau_cmd: np.ndarray
    """Corrective torque commanded (after the safety monitor) [Nm], (K,)."""
    tau_d: np.ndarray
    """Driver torque [Nm], (K,)."""
    delta: np.ndarray
    """Road-wheel angle [rad], (K,)."""
    tv_s: np.ndarray
    """TV arc length along the EV's starting-lane centre line [m], (K, n_tv)."""
    tv_ey: np.ndarray
    """TV lateral offset from the EV's starting-lane centre [m], (K, n_tv)."""
    tv_v: np.ndarray
    """TV speed [m/s], (K, n_tv)."""
    plan_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Solve times [s], (S,)."""
    plan_u: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """Planned torques [Nm], (S, N)."""
    plan_x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, NX)))
    """Predicted states, (S, N+1, NX)."""
    plan_ey_min: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """Lower bounds used [m], (S, N+1)."""
    plan_ey_max: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """Upper bounds used [m], (S, N+1)."""
    solve_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Solve wall time [ms], (S,)."""
    solve_status: list[str] = field(default_factory=list)
    """Status of each solve, (S,)."""
    meta: dict = field(default_factory=dict)
    """The JSON form of ``record`` (as saved in meta.json); a hand-made log may give only
    this."""
    override: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """Whether the safety monitor held the assistance out (driver override latched), (K,);
    empty when not recorded. Saved as the ``override`` column of log.csv (0 / 1)."""
    solve_validation: list[str] = field(default_factory=list)
    """The measurement validator's action per solve ("ok", "hold", "fade-out", ...; ""
    without a validator), (S,)."""

    record: RunRecord | None = None
    """What ran (scenario, controller, driver, timings). A log made by hand from ``meta``
    alone gets one from it (its parameter tables, defaults elsewhere)."""

    def __post_init__(self) -> None:
        if self.record is None:
            self.record = RunRecord.from_dict(self.meta)
        elif not self.meta:
            self.meta = self.record.to_dict()

    def relabel(self, **changes) -> RunLog:
        """This log with its record's fields changed (e.g. ``controller=``, ``traffic=``,
        ``can=``), ``meta`` rebuilt from it.

        Parameters
        ----------
        **changes
            Fields of :class:`RunRecord`.
        """
        rec = replace(self.record, **changes)
        return replace(self, record=rec, meta=rec.to_dict())

    @property
    def n_tv(self) -> int:
        """Number of target vehicles."""
        return int(self.tv_s.shape[1]) if self.tv_s.ndim == 2 else 0

    def column(self, name: str) -> np.ndarray:
        """One named trace column (a state name, tau_c, tau_cmd, tau_d, delta, t).

        Parameters
        ----------
        name : str
            A state name of :data:`~steerguard.state.STATE_FIELDS` (``"vx"``, ``"ey"``,
            ...) or a trace attribute (``"t"`` [s], ``"tau_c"``, ``"tau_cmd"``,
            ``"tau_d"`` [Nm], ``"delta"`` [rad]).

        Returns
        -------
        ndarray
            One value per logged fine step, in SI units.
        """
        if name in _STATE_NAMES:
            return self.x[:, _STATE_NAMES.index(name)]
        return getattr(self, name)

    # ----------------------------------------------------------------- save / load
    def save(self, folder: str | os.PathLike) -> Path:
        """Write log.csv, plans.csv and meta.json into ``folder`` (created if needed).

        Parameters
        ----------
        folder : str or os.PathLike
            Output folder.

        Returns
        -------
        Path
            ``folder``.
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        cols = list(TRACE_COLUMNS)
        data = [self.t, *self.x.T, self.tau_c, self.tau_cmd, self.tau_d, self.delta]
        if self.override.size == self.t.size:
            cols.append("override")
            data.append(self.override.astype(float))
        for i in range(self.n_tv):
            cols += [f"tv{i}_s", f"tv{i}_ey", f"tv{i}_v"]
            data += [self.tv_s[:, i], self.tv_ey[:, i], self.tv_v[:, i]]
        table = np.column_stack(data) if data else np.zeros((0, 0))
        _write_csv(folder / "log.csv", cols, table)

        rows = []
        S = len(self.plan_t)
        for j in range(S):
            N = self.plan_u.shape[1]
            for i in range(N + 1):
                u = self.plan_u[j, i] if i < N else float("nan")
                rows.append([self.plan_t[j], i, u, *self.plan_x[j, i],
                             self.plan_ey_min[j, i], self.plan_ey_max[j, i]])
        _write_csv(folder / "plans.csv", PLAN_COLUMNS, np.array(rows, dtype=float).reshape(
            -1, len(PLAN_COLUMNS)), int_cols={1})
        meta = dict(self.meta)
        meta["solve_ms"] = [float(v) for v in self.solve_ms]
        meta["solve_status"] = list(self.solve_status)
        meta["solve_validation"] = list(self.solve_validation)
        write_atomic(folder / "meta.json", json.dumps(meta, indent=1, default=_json_default))
        return folder

    @classmethod
    def load(cls, folder: str | os.PathLike) -> RunLog:
        """Read a folder written by :meth:`save`. Raises ``FileNotFoundError`` or
        ``ValueError`` naming the file when something is missing or malformed.

        Parameters
        ----------
        folder : str or os.PathLike
            A folder written by :meth:`save`.

        Returns
        -------
        RunLog
        """
        folder = Path(folder)
        cols, table = _read_csv(folder / "log.csv")
        missing = [c for c in TRACE_COLUMNS if c not in cols]
        if missing:
            raise ValueError(f"{folder / 'log.csv'}: missing columns {missing}")
        col = {c: table[:, k] for k, c in enumerate(cols)}
        n_tv = 0
        while f"tv{n_tv}_s" in col:
            n_tv += 1

        def tv(kind: str) -> np.ndarray:
            return np.column_stack([col[f"tv{i}_{kind}"] for i in range(n_tv)]) if n_tv else \
                np.zeros((len(col["t"]), 0))

        meta_path = folder / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
        record = RunRecord.from_dict(meta)
        solve_ms = np.array(meta.pop("solve_ms", []), dtype=float)
        solve_status = list(meta.pop("solve_status", []))
        solve_validation = list(meta.pop("solve_validation", []))
        override = col["override"] == 1.0 if "override" in col else np.zeros(0, dtype=bool)
        plan = dict(plan_t=np.zeros(0), plan_u=np.zeros((0, 0)), plan_x=np.zeros((0, 0, NX)),
                    plan_ey_min=np.zeros((0, 0)), plan_ey_max=np.zeros((0, 0)))
        if (folder / "plans.csv").exists():
            pcols, ptable = _read_csv(folder / "plans.csv")
            if ptable.size:
                n1 = int(ptable[:, 1].max()) + 1
                S = ptable.shape[0] // n1
                p = ptable[: S * n1].reshape(S, n1, -1)
                pc = {c: k for k, c in enumerate(pcols)}
                plan = dict(
                    plan_t=p[:, 0, pc["t"]],
                    plan_u=p[:, :-1, pc["u"]],
                    plan_x=np.stack([p[:, :, pc[n]] for n in _STATE_NAMES], axis=-1),
                    plan_ey_min=p[:, :, pc["ey_min"]],
                    plan_ey_max=p[:, :, pc["ey_max"]],
                )
        return cls(
            t=col["t"],
            x=np.column_stack([col[n] for n in _STATE_NAMES]),
            tau_c=col["tau_c"], tau_cmd=col["tau_cmd"], tau_d=col["tau_d"], delta=col["delta"],
            tv_s=tv("s"), tv_ey=tv("ey"), tv_v=tv("v"),
            solve_ms=solve_ms, solve_status=solve_status, meta=meta, override=override,
            solve_validation=solve_validation, record=record, **plan,
        )


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else repr(float(v))


def _write_csv(path: Path, cols: list[str], table: np.ndarray, int_cols: set[int] = frozenset()):
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for row in table:
                w.writerow([str(int(v)) if k in int_cols else _fmt(v)
                            for k, v in enumerate(row)])

    _files.replace_with(path, write)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with Path(path).open(newline="") as fh:
        r = csv.reader(fh)
        try:
            cols = next(r)
        except StopIteration:
            raise ValueError(f"{path}: empty file, expected a header row") from None
        rows = []
        for n, row in enumerate(r, start=2):
            if len(row) != len(cols):
                raise ValueError(f"{path}:{n}: {len(row)} fields, expected {len(cols)}")
            try:
                rows.append([float(v) if v != "" else float("nan") for v in row])
            except ValueError as e:
                raise ValueError(f"{path}:{n}: {e}") from None
    return cols, np.array(rows, dtype=float).reshape(-1, len(cols))
