"""The one log type of a run: the only input of metrics and plots (STYLE habit 7).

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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..state import NX, STATE_FIELDS

__all__ = ["RunLog", "TRACE_COLUMNS", "PLAN_COLUMNS", "write_atomic"]

_STATE_NAMES = [f.name for f in STATE_FIELDS]  # vx vy r epsi ey s theta theta_dot
TRACE_COLUMNS = ["t", *_STATE_NAMES, "tau_c", "tau_cmd", "tau_d", "delta"]
"""Columns of log.csv before the optional ``override`` column (1 while the safety monitor
held the assistance out) and the per-TV columns tv{i}_s, tv{i}_ey, tv{i}_v (SI units):
``tau_c`` is the torque the EPS applied, ``tau_cmd`` the command sent, i.e. the safety
monitor's output."""
PLAN_COLUMNS = ["t", "i", "u", *_STATE_NAMES, "ey_min", "ey_max"]
"""Columns of plans.csv: one row per solve (``t``) and prediction index ``i`` = 0..N."""


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, so a crash never leaves half a
    file where a result was."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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
    """Scenario name, controller kind, parameters used, counters (JSON-serialisable)."""
    override: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """Whether the safety monitor held the assistance out (driver override latched), (K,);
    empty when not recorded. Saved as the ``override`` column of log.csv (0 / 1)."""
    solve_validation: list[str] = field(default_factory=list)
    """The measurement validator's action per solve ("ok", "hold", "fade-out", ...; ""
    without a validator), (S,)."""

    @property
    def n_tv(self) -> int:
        """Number of target vehicles."""
        return int(self.tv_s.shape[1]) if self.tv_s.ndim == 2 else 0

    def column(self, name: str) -> np.ndarray:
        """One named trace column (a state name, tau_c, tau_cmd, tau_d, delta, t)."""
        if name in _STATE_NAMES:
            return self.x[:, _STATE_NAMES.index(name)]
        return getattr(self, name)

    # ----------------------------------------------------------------- save / load
    def save(self, folder: str | os.PathLike) -> Path:
        """Write log.csv, plans.csv and meta.json into ``folder`` (created if needed)."""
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
        ``ValueError`` naming the file when something is missing or malformed."""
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
            solve_validation=solve_validation, **plan,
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
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in table:
            w.writerow([str(int(v)) if k in int_cols else _fmt(v) for k, v in enumerate(row)])
    os.replace(tmp, path)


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
