"""Sweep files: a base scenario, the keys to vary and the controllers to compare.

Schema (TOML; unknown keys are errors)::

    name = "paper-neighbourhood"   # str; default: the file's stem
    description = "..."            # str
    base = "paper"                 # required (or scenes): a scenario file (relative to the
                                   # sweep file) or a library name
    scenes = ["a.toml", "b.toml"]  # instead of base: a list of scene files (or library
                                   # names), each a base of its own (see "Scene lists")
    controllers = ["rti", "none"]  # required: controller kinds or variants, no duplicates
    # a variant: a kind with scenario keys set for it alone, e.g.
    #   { name = "rti-intent", kind = "rti",
    #     set = { "controller.prediction" = "intent", "safety.margin" = 0.35 } }
    # or the name of a preset (PRESETS: "rti-intent")
    samples = 500                  # random draws per grid point; required with [random]
    seed = 1                       # int >= 0 (default 0)
    [grid]                         # every combination of these lists
    "driver.behaviour" = ["compliant", "stiff"]
    [random]                       # uniform draws [low, high] (numbers, low <= high)
    "ego.speed" = [8.0, 30.0]
    "targets.0.gap" = [-90.0, -15.0]
    [report]                       # optional
    x = "ego.speed"                # the two varied keys of the outcome maps
    y = "targets.0.gap"            # (default: the first two varied keys)
    margin_m = 5.0                 # "safe with margin" thresholds of the classification
    margin_s = 1.0                 # (m, s, m), see steerguard.params.ClassifyParams
    min_distance_m = 0.5
    baseline = "rti"               # compare every controller with this one, case by case
    lane_bound_m = 0.77            # (a table and paired figures; lane exceedance: e_y above)

A key is a dotted path into the scenario's TOML shape (:func:`scenario_to_dict` of the
base), with a list index for targets: ``"ego.speed"``, ``"driver.behaviour"``,
``"targets.0.gap"``, ``"mpc.Q"``, ``"faults.ey_noise"``. Each case is the base with its
values set and is re-validated by :func:`scenario_from_dict`, so a bad combination fails
with the case and the key named.

Cases: the grid's combinations (in the order of the file, the last key varying fastest)
times ``samples`` draws; case ``i = g * samples + j`` is grid point ``g`` with draw ``j``.
Draw ``j`` comes from ``numpy.random.default_rng([seed, j])`` alone, so every case is
fixed by the file (not by the order or the worker that runs it) and the grid points share
their draws: compliant and stiff drivers meet the same traffic (a paired comparison).
Without ``[random]`` each grid point is one case; without ``[grid]`` there is one point.
Random draws are floats; vary integer keys (lanes, counts) on the grid.

Driver models: a case that sets ``driver.model`` to another model than the base's keeps
only the base's shared ``[driver]`` keys (the manoeuvre and the arms,
:data:`~steerguard.params.DRIVER_SHARED_KEYS`); the new model's own keys start from its
defaults (a name that recurs, such as ``threshold``, is not carried over: the paper's
default is not the library's) and the case's values set them, so ``[grid]
"driver.model" = ["two-point", "preview"]`` works on any base.

A target's speed and its IDM desired speed: a case that sets ``targets.N.speed`` (grid or
random) sets that target's ``desired_speed`` to the same value, unless the sweep varies
``targets.N.desired_speed`` itself or the base gives the target a desired speed other than
its speed (then that desired speed is the base's choice and is kept). A base target with
``desired_speed`` equal to ``speed`` (the paper's TV: 20 and 20 m/s) means "holds its
speed", and the drawn TV must too: else it would speed up or slow down toward the base's
desired speed from the first step (:func:`follow_desired_speeds`).

Scene lists: with ``scenes`` instead of ``base`` the sweep runs its grid and draws on each
scene in turn, and ``"scene"`` (the file's stem or the library name) is the first varied
key, in results.csv and the report. A grid point a scene cannot take is left out for that
scene alone: a ``driver.direction`` toward a side where the scene's road has no lane (so
"both directions where a lane exists"). Cases are numbered scene by scene, then as above.
Every other key must exist in every scene (a key one scene lacks fails on its first case).

Controller variants: an entry of ``controllers`` is a kind (``"rti"``), a preset's name
(:data:`PRESETS`) or a table ``{ name, kind, set }``. ``set`` maps dotted scenario keys
(as above) to values applied on top of every case for that controller only, so
``results.csv``'s ``controller`` column, the classes and the report carry the variant's
name and compare it with the plain kinds on the same cases. A variant may not set a key
the sweep varies (the twins would differ in more than the controller), nor
``controller.kind`` (that is ``kind``), and its kind may not be ``"none"``: every assisted
run is classed against the one plain unassisted twin ``"none"``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..docfill import fill_doc
from ..params import DRIVER_SHARED_KEYS
from ..registry import PRESETS, ControllerVariant, controller_kinds
from ..road import has_lane
from .library import load_scenario
from .schema import (
    Scenario,
    ScenarioError,
    check_top,
    read_toml,
    scenario_from_dict,
    scenario_to_dict,
    short_repr,
)

__all__ = ["Sweep", "SweepCase", "SweepError", "read_sweep", "sweep_from_dict", "set_key",
           "get_key", "apply_keys", "MAX_CASES", "follow_desired_speeds"]

_D_KEY = """d : dict
    A TOML-shaped scenario dict (:func:`scenario_to_dict`'s shape).
key : str
    Dotted path, list entries by index (``"targets.0.gap"``)."""

MAX_CASES = 100_000
"""Most cases (grid points times samples) a sweep file may have [-]: with each controller
and its unassisted twin, about two days of runs on two cores at the paper case's 1-2 s per
run, and a results.csv of a few hundred MB. Cases are validated as they are run, so a
large sweep starts at once; split a larger study into several sweep files."""

_TOP = {"name", "description", "base", "scenes", "controllers", "samples", "seed", "grid",
        "random", "report"}
SCENE_KEY = "scene"
"""The varied key of a scene list: the scene's name (its file's stem or library name)."""
_REPORT = {"x", "y", "margin_m", "margin_s", "min_distance_m", "baseline", "lane_bound_m"}
_VARIANT = {"name", "kind", "set"}
_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


class SweepError(ScenarioError):
    """A sweep file that does not follow the schema, or a case that makes an invalid
    scenario; the message names the file, the case (where there is one), the key and what
    was expected."""


def _split(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for p in key.split("."):
        parts.append(int(p) if p.isdigit() else p)
    return parts


@fill_doc(d_key=_D_KEY)
def get_key(d: dict, key: str) -> Any:
    """The value at dotted path ``key`` of a TOML-shaped scenario dict.

    Parameters
    ----------
    {d_key}

    Returns
    -------
    Any
        The value (a table, a list or a scalar, in the schema's SI units).

    Raises
    ------
    KeyError
        With a message that says which part of the path is missing.
    """
    node: Any = d
    done: list[str] = []
    for p in _split(key):
        if isinstance(p, int):
            if not isinstance(node, list) or not 0 <= p < len(node):
                n = len(node) if isinstance(node, list) else 0
                raise KeyError(f"{'.'.join(done) or key}: no entry {p} (there are {n})")
            node = node[p]
        else:
            if not isinstance(node, dict) or p not in node:
                raise KeyError(f"{'.'.join([*done, p])}: no such key")
            node = node[p]
        done.append(str(p))
    return node


@fill_doc(d_key=_D_KEY)
def set_key(d: dict, key: str, value: Any) -> dict:
    """Set dotted path ``key`` (``"targets.0.gap"``) of a TOML-shaped dict in place.

    Tables missing on the way are created (so ``"faults.ey_noise"`` works on a base
    without ``[faults]``; the schema then says whether the key exists); list entries must
    exist. Returns ``d``.

    Parameters
    ----------
    {d_key}
    value : Any
        Value to set (in the schema's SI units).

    Returns
    -------
    dict
        ``d``.

    Raises
    ------
    KeyError
        If a list index is out of range or a path runs through a non-table value.
    """
    parts = _split(key)
    node: Any = d
    for n, p in enumerate(parts[:-1]):
        nxt = parts[n + 1]
        where = ".".join(str(q) for q in parts[: n + 1])
        if isinstance(p, int):
            if not isinstance(node, list) or not 0 <= p < len(node):
                size = len(node) if isinstance(node, list) else 0
                raise KeyError(f"{where}: no such entry (the base has {size})")
            node = node[p]
        else:
            if not isinstance(node, dict):
                raise KeyError(f"{where}: the path runs through a value, not a table")
            if p not in node:
                if isinstance(nxt, int):
                    raise KeyError(f"{where}: no such list in the base")
                node[p] = {}
            node = node[p]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or not 0 <= last < len(node):
            raise KeyError(f"{key}: no such entry in the base")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise KeyError(f"{key}: the path runs through a value, not a table")
    return d


def apply_keys(d: dict, keys: dict) -> dict:
    """Set every dotted ``key: value`` of ``keys`` in the TOML-shaped dict ``d`` (in place,
    in order); returns ``d``. For scenarios: ``scenario_from_dict(apply_keys(
    scenario_to_dict(sc), {"safety.margin": 0.35}))``. Raises ``KeyError`` as
    :func:`set_key`.

    Parameters
    ----------
    d : dict
        A TOML-shaped scenario dict, changed in place.
    keys : dict
        Dotted path -> value (in the schema's SI units).

    Returns
    -------
    dict
        ``d``.
    """
    for k, v in keys.items():
        set_key(d, k, v)
    return d


@dataclass(frozen=True)
class SweepCase:
    """One case of a sweep: its id, the values it sets and the scenario they give."""

    case: int
    """Case id, 0 .. n_cases - 1."""
    values: dict
    """Varied key (dotted path) -> value of this case."""
    scenario: dict = field(repr=False)
    """The TOML-shaped dict of the case's scenario (picklable; validated)."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file (see the module docstring for the schema)."""

    name: str
    base: Scenario
    """The base scenario (loaded and validated)."""
    controllers: tuple[str, ...]
    """Controller names: kinds and variant names, in the file's order."""
    grid: tuple[tuple[str, tuple], ...] = ()
    """(key, values) in the file's order."""
    random: tuple[tuple[str, tuple[float, float]], ...] = ()
    """(key, (low, high)) in the file's order."""
    samples: int = 1
    """Draws per grid point (1 without [random])."""
    seed: int = 0
    report: dict = field(default_factory=dict)
    """The [report] table (x, y, margin_m, margin_s, min_distance_m, baseline,
    lane_bound_m), as given."""
    description: str = ""
    source: str = "<dict>"
    """Where the sweep was read from."""
    variants: tuple[ControllerVariant, ...] = ()
    """The entries of ``controllers`` that are variants (tables or presets)."""
    scenes: tuple[tuple[str, Scenario], ...] = ()
    """A scene list's (name, scenario) in the file's order; () with a single ``base``."""
    points: tuple[tuple[int, tuple], ...] = ()
    """A scene list's grid points: (scene index, grid values) of every point a scene can
    take (:meth:`values`); () with a single ``base``."""

    def _base_of(self, i: int) -> Scenario:
        """The base scenario of case ``i``: its scene's, or :attr:`base`."""
        if not self.scenes:
            return self.base
        return self.scenes[self.points[i // self.samples][0]][1]

    def kind(self, name: str) -> str:
        """The controller kind run under controller name ``name``: the variant's kind, or
        ``name`` itself for a plain kind.

        Parameters
        ----------
        name : str
            One of :attr:`controllers`.
        """
        for v in self.variants:
            if v.name == name:
                return v.kind
        return name

    def variant(self, name: str) -> ControllerVariant | None:
        """The :class:`~steerguard.registry.ControllerVariant` named ``name``, or None for a
        plain kind.

        Parameters
        ----------
        name : str
            A controller name of :attr:`controllers`: a kind or a variant's name.
        """
        return next((v for v in self.variants if v.name == name), None)

    def run_scenario(self, case: SweepCase, name: str) -> dict:
        """The TOML-shaped scenario controller ``name`` runs for ``case``: the case's own,
        with a variant's keys set on top (re-validated).

        Parameters
        ----------
        case : SweepCase
            A case of this sweep.
        name : str
            A controller name of :attr:`controllers` (or ``"none"``).

        Returns
        -------
        dict
            The TOML-shaped scenario.

        Raises
        ------
        SweepError
            Naming the sweep file, the case, the variant and the scenario's complaint.
        """
        var = self.variant(name)
        if var is None or not var.set:
            return case.scenario
        d = apply_keys(copy.deepcopy(case.scenario), dict(var.set))
        try:
            sc = scenario_from_dict(d, f"{self.source} case {case.case} controller "
                                       f"{name!r}")
        except ScenarioError as e:
            raise SweepError(str(e)) from None
        return scenario_to_dict(sc)

    @property
    def keys(self) -> tuple[str, ...]:
        """Varied keys: ``"scene"`` for a scene list, then grid, then random, each in the
        file's order."""
        return ((SCENE_KEY,) if self.scenes else ()) + tuple(k for k, _ in self.grid) + \
            tuple(k for k, _ in self.random)

    @property
    def n_grid(self) -> int:
        """Number of grid points (1 without a grid); for a scene list, the points every
        scene can take, summed over the scenes."""
        if self.scenes:
            return len(self.points)
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    @property
    def n_cases(self) -> int:
        """Number of cases: grid points x samples."""
        return self.n_grid * self.samples

    @property
    def run_controllers(self) -> tuple[str, ...]:
        """The controllers run for each case: the sweep's, plus "none" (the unassisted
        twin every assisted case is classed against) when it is not among them."""
        return self.controllers if "none" in self.controllers else (*self.controllers,
                                                                      "none")

    def values(self, i: int) -> dict:
        """The values case ``i`` sets, a dict of varied key (dotted path) -> value, from the
        seed and ``i`` alone.

        Parameters
        ----------
        i : int
            The case, 0 .. ``n_cases - 1`` (an IndexError otherwise).
        """
        if not 0 <= i < self.n_cases:
            raise IndexError(f"case {i}: expected 0 .. {self.n_cases - 1}")
        g, j = divmod(i, self.samples)
        out: dict = {}
        if self.scenes:
            si, combo = self.points[g]
            out[SCENE_KEY] = self.scenes[si][0]
            out.update(zip((k for k, _ in self.grid), combo, strict=True))
        elif self.grid:
            combo = next(itertools.islice(itertools.product(*(v for _, v in self.grid)), g,
                                          None))
            out.update(zip((k for k, _ in self.grid), combo, strict=True))
        if self.random:
            rng = np.random.default_rng([self.seed, j])
            for k, (lo, hi) in self.random:
                out[k] = float(rng.uniform(lo, hi))
        return out

    def case(self, i: int) -> SweepCase:
        """Case ``i``: the base with its values set, re-validated.

        Parameters
        ----------
        i : int
            Case id, 0 .. ``n_cases - 1``.

        Returns
        -------
        SweepCase

        Raises
        ------
        SweepError
            Naming the sweep file, the case, its values and the scenario's complaint.
        """
        vals = self.values(i)
        base = self._base_of(i)
        d = scenario_to_dict(base)
        model = vals.get("driver.model", base.driver.model)
        if model != base.driver.model and isinstance(model, str):
            # Another driver model: only the shared keys (manoeuvre, arms) stay; the
            # base's model keys are its own model's, even where a name recurs.
            d["driver"] = {k: v for k, v in d["driver"].items() if k in DRIVER_SHARED_KEYS}
        for k, v in vals.items():
            if k == SCENE_KEY:
                continue
            try:
                set_key(d, k, v)
            except KeyError as e:
                raise SweepError(f"{self.source}: case {i}: {e.args[0]}") from None
        follow_desired_speeds(d, base, vals)
        shown = ", ".join(f"{k} = {_short(v)}" for k, v in vals.items())
        try:
            sc = scenario_from_dict(d, f"{self.source} case {i} ({shown})")
        except ScenarioError as e:
            raise SweepError(str(e)) from None
        return SweepCase(i, vals, scenario_to_dict(sc))

    def cases(self) -> list[SweepCase]:
        """Every case, in order (validating each; :meth:`iter_cases` validates lazily)."""
        return list(self.iter_cases())

    def iter_cases(self, skip: Callable[[int], bool] | None = None) -> Iterator[SweepCase]:
        """The cases in order, each made and validated only when it is reached.

        Parameters
        ----------
        skip : callable, optional
            ``skip(i)`` true: case ``i`` is passed over without being made (done already).
        """
        for i in range(self.n_cases):
            if skip is None or not skip(i):
                yield self.case(i)

    def content_hash(self) -> str:
        """SHA-256 of what determines the results: the base scenario (written out), the
        controllers, grid, ranges, samples and seed (not the name, description or report)."""
        # A plain kind is its name (so the hash of a sweep without variants is what it
        # was before variants existed, and its results resume); a variant is its table.
        ctl = [n if (v := self.variant(n)) is None else
               {"name": v.name, "kind": v.kind, "set": [[k, x] for k, x in v.set]}
               for n in self.controllers]
        doc = {"base": scenario_to_dict(self.base), "controllers": ctl,
               **({"scenes": [[n, scenario_to_dict(s)] for n, s in self.scenes]}
                  if self.scenes else {}),
               "grid": [[k, list(v)] for k, v in self.grid],
               "random": [[k, list(r)] for k, r in self.random],
               "samples": self.samples, "seed": self.seed}
        if any(self.base.targets[i].desired_speed is not None
               for i in _followed_targets(self.base, self.keys)):
            # These cases' desired speeds now follow their drawn speeds (a base's explicit
            # desired speed used to stay): results written before must not be resumed.
            doc["desired_speed_follows"] = True
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


_TARGET_SPEED = re.compile(r"targets\.(\d+)\.speed")


def _followed_targets(base: Scenario, keys: Any) -> list[int]:
    """The targets whose desired speed follows a speed the keys set (see
    :func:`follow_desired_speeds`)."""
    keys = set(keys)
    out = []
    for k in keys:
        m = _TARGET_SPEED.fullmatch(k)
        if m is None:
            continue
        i = int(m.group(1))
        if f"targets.{i}.desired_speed" in keys or i >= len(base.targets):
            continue
        t = base.targets[i]
        if t.desired_speed is None or t.desired_speed == t.speed:
            out.append(i)
    return sorted(out)


def follow_desired_speeds(d: dict, base: Scenario, values: dict) -> dict:
    """Set each target's IDM desired speed to the speed ``values`` give it, in place.

    A target whose ``speed`` the values set gets ``desired_speed`` of the same value
    [m/s], unless the values set its ``desired_speed`` too or ``base`` gives it a desired
    speed other than its speed (a deliberate one, kept).

    Parameters
    ----------
    d : dict
        The case's TOML-shaped scenario, its values already set.
    base : Scenario
        The sweep's base scenario.
    values : dict
        The dotted keys and values the case sets.

    Returns
    -------
    dict
        ``d``.
    """
    for i in _followed_targets(base, values):
        d["targets"][i]["desired_speed"] = values[f"targets.{i}.speed"]
    return d


def _short(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_key(src: str, table: str, key: Any, base: dict) -> str:
    if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
        raise SweepError(f"{src}: {table}.{key!r}: expected a dotted scenario key such as "
                         "\"ego.speed\" or \"targets.0.gap\"")
    try:
        set_key(copy.deepcopy(base), key, 0)
    except KeyError as e:
        raise SweepError(f"{src}: {table}.\"{key}\": {e.args[0]}") from None
    return key


def sweep_from_dict(d: dict, source: str = "<dict>", root: Path | None = None) -> Sweep:
    """Build and validate a :class:`Sweep` from a dict shaped like the TOML schema.

    Parameters
    ----------
    d : dict
        The parsed TOML.
    source : str, optional
        The file name used in error messages.
    root : Path, optional
        Folder that a relative ``base`` path is resolved against (the sweep file's).

    Returns
    -------
    Sweep

    Raises
    ------
    SweepError
        Naming ``source``, the key and what was expected (a base that fails to load is
        reported with the base's own message).
    """
    CONTROLLER_KINDS = controller_kinds()  # read late: other kinds may be registered

    src = str(source)
    check_top(d, src, _TOP, ("controllers",), SweepError)
    for k in ("name", "description"):
        if k in d and not isinstance(d[k], str):
            raise SweepError(f"{src}: {k} = {d[k]!r}: expected a string")
    if ("base" in d) == ("scenes" in d):
        raise SweepError(f"{src}: base: {'missing key' if 'base' not in d else 'and scenes'}"
                         ": expected a base scenario or a list of scenes (one of the two)")
    scenes: list[tuple[str, Scenario]] = []
    if "scenes" in d:
        refs = d["scenes"]
        if not isinstance(refs, list) or not refs:
            raise SweepError(f"{src}: scenes = {short_repr(refs)}: expected a non-empty list "
                             "of scene files or library names")
        for n, r in enumerate(refs):
            sc = _load_base(src, f"scenes.{n}", r, root)
            name = Path(r).stem if r.endswith(".toml") else r
            if any(name == m for m, _ in scenes):
                raise SweepError(f"{src}: scenes.{n} = {r!r}: scene {name!r} listed twice")
            scenes.append((name, sc))
        base = scenes[0][1]
    else:
        base = _load_base(src, "base", d["base"], root)

    ctl = d["controllers"]
    if not isinstance(ctl, list) or not ctl:
        raise SweepError(f"{src}: controllers = {ctl!r}: expected a non-empty list of "
                         f"controller kinds ({', '.join(CONTROLLER_KINDS)}), presets "
                         f"({', '.join(PRESETS)}) or {{ name, kind, set }} tables")

    seed = d.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SweepError(f"{src}: seed = {seed!r}: expected an integer >= 0")

    base_dict = scenario_to_dict(base)
    grid = d.get("grid", {})
    if isinstance(grid, dict) and SCENE_KEY in grid and scenes:
        raise SweepError(f"{src}: grid.\"{SCENE_KEY}\": the scene list's own key; expected "
                         "the scenes in scenes = [...]")
    if not isinstance(grid, dict):
        raise SweepError(f"{src}: grid = {grid!r}: expected a table of key = [values]")
    grid_items = []
    for k, vals in grid.items():
        _check_key(src, "grid", k, base_dict)
        if not isinstance(vals, list) or not vals:
            raise SweepError(f"{src}: grid.\"{k}\" = {vals!r}: expected a non-empty list of "
                             "values")
        for n, v in enumerate(vals):
            if isinstance(v, (dict, list)):
                raise SweepError(f"{src}: grid.\"{k}\".{n} = {v!r}: expected a number, "
                                 "string or boolean")
        grid_items.append((k, tuple(vals)))

    rnd = d.get("random", {})
    if not isinstance(rnd, dict):
        raise SweepError(f"{src}: random = {rnd!r}: expected a table of key = [low, high]")
    rnd_items = []
    for k, r in rnd.items():
        _check_key(src, "random", k, base_dict)
        if k in grid:
            raise SweepError(f"{src}: random.\"{k}\": also in [grid]; expected each key in "
                             "one table")
        if not (isinstance(r, list) and len(r) == 2 and all(_is_num(v) for v in r)
                and all(math.isfinite(v) for v in r) and r[0] <= r[1]):
            raise SweepError(f"{src}: random.\"{k}\" = {r!r}: expected [low, high], two "
                             "numbers with low <= high")
        rnd_items.append((k, (float(r[0]), float(r[1]))))

    if rnd_items:
        if "samples" not in d:
            raise SweepError(f"{src}: samples: missing key (required with [random]: the "
                             "number of draws)")
        samples = d["samples"]
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise SweepError(f"{src}: samples = {samples!r}: expected an integer >= 1")
    else:
        samples = d.get("samples", 1)
        if samples != 1:
            raise SweepError(f"{src}: samples = {samples!r}: expected 1 or none without a "
                             "[random] table (nothing to draw)")

    points: list[tuple[int, tuple]] = []
    if scenes:
        for si, (_, sc) in enumerate(scenes):
            points.extend((si, combo) for combo in itertools.product(
                *(v for _, v in grid_items)) if _scene_takes(sc, grid_items, combo))
        n_grid = len(points)
    else:
        n_grid = math.prod(len(v) for _, v in grid_items)
    if n_grid * samples > MAX_CASES:
        raise SweepError(f"{src}: samples = {samples!r} with {n_grid} grid points: "
                         f"{n_grid * samples} cases, expected at most {MAX_CASES} "
                         "(MAX_CASES; split the study into several sweep files)")

    report = d.get("report", {})
    if not isinstance(report, dict):
        raise SweepError(f"{src}: report = {report!r}: expected a table")
    bad = sorted(set(report) - _REPORT)
    if bad:
        raise SweepError(f"{src}: report.{bad[0]}: unknown key; expected one of "
                         f"{', '.join(sorted(_REPORT))}")
    varied = [k for k, _ in grid_items] + [k for k, _ in rnd_items]
    names, variants = _controllers(src, ctl, base_dict, varied, CONTROLLER_KINDS)
    if scenes:
        varied = [SCENE_KEY, *varied]
    for ax in ("x", "y"):
        if ax in report and report[ax] not in varied:
            raise SweepError(f"{src}: report.{ax} = {report[ax]!r}: expected one of the "
                             f"varied keys ({', '.join(varied) or 'none'})")
    if "baseline" in report and report["baseline"] not in [*names, "none"]:
        raise SweepError(f"{src}: report.baseline = {report['baseline']!r}: expected one of "
                         f"the controllers ({', '.join(names)})")
    for k in ("margin_m", "margin_s", "min_distance_m", "lane_bound_m"):
        if k in report and not (_is_num(report[k]) and report[k] >= 0):
            raise SweepError(f"{src}: report.{k} = {report[k]!r}: expected a number >= 0")

    name = d.get("name") or (Path(src).stem if src != "<dict>" else "sweep")
    sw = Sweep(name=name, base=base, controllers=names, grid=tuple(grid_items),
               random=tuple(rnd_items), samples=samples, seed=seed, report=dict(report),
               description=d.get("description", ""), source=src, variants=variants,
               scenes=tuple(scenes), points=tuple(points))
    # Type errors in grid values show up on the first case that uses them: check one
    # case per grid value now (with every variant), so a bad file fails before anything
    # runs.
    for g in range(sw.n_grid):
        c = sw.case(g * sw.samples)
        for v in variants:
            sw.run_scenario(c, v.name)
    return sw


def _load_base(src: str, key: str, ref_text: Any, root: Path | None) -> Scenario:
    """The scenario a sweep's ``base`` (or a ``scenes`` entry) names: a file relative to
    the sweep file, or a library name."""
    if not isinstance(ref_text, str) or not ref_text:
        raise SweepError(f"{src}: {key} = {ref_text!r}: expected a scenario file or a "
                         "library name")
    ref = Path(ref_text)
    is_file = ref.suffix == ".toml" or len(ref.parts) > 1
    if root is not None and is_file and not ref.is_absolute():
        ref = root / ref
    try:
        return load_scenario(ref if is_file else ref_text)
    except ScenarioError as e:
        raise SweepError(f"{src}: {key} = {ref_text!r}: {e}") from None


def _scene_takes(sc: Scenario, grid: list[tuple[str, tuple]], combo: tuple) -> bool:
    """Whether scene ``sc`` can take the grid point ``combo``: no lane change toward a side
    where its road has no lane."""
    vals = dict(zip((k for k, _ in grid), combo, strict=True))
    side = vals.get("driver.direction")
    if side not in ("left", "right"):
        return True
    return has_lane(sc.road, 1 if side == "left" else -1)


def _controllers(src: str, ctl: list, base: dict, varied: list[str],
                 kinds: tuple[str, ...]) -> tuple[tuple[str, ...],
                                                  tuple[ControllerVariant, ...]]:
    """Validate the ``controllers`` list: names in order and the variants among them."""
    names: list[str] = []
    variants: list[ControllerVariant] = []
    for n, entry in enumerate(ctl):
        where = f"{src}: controllers.{n}"
        if isinstance(entry, str):
            if entry in PRESETS:
                variants.append(PRESETS[entry])
            elif entry not in kinds:
                raise SweepError(f"{where} = {entry!r}: expected one of "
                                 f"{', '.join(kinds)}, a preset ({', '.join(PRESETS)}) or "
                                 "a { name, kind, set } table")
            name = entry
        elif isinstance(entry, dict):
            variants.append(_variant(src, n, entry, base, varied, kinds))
            name = variants[-1].name
            where = f"{where} ({name})"
        else:
            raise SweepError(f"{where} = {entry!r}: expected a controller kind, a preset or "
                             "a { name, kind, set } table")
        if name in names:
            raise SweepError(f"{where} = {name!r}: listed twice (names must be unique)")
        names.append(name)
    return tuple(names), tuple(variants)


def _variant(src: str, n: int, e: dict, base: dict, varied: list[str],
             kinds: tuple[str, ...]) -> ControllerVariant:
    where = f"{src}: controllers.{n}"
    unknown = sorted(set(e) - _VARIANT)
    if unknown:
        raise SweepError(f"{where}.{unknown[0]}: unknown key; expected name, kind, set")
    for r in ("name", "kind"):
        if r not in e:
            raise SweepError(f"{where}.{r}: missing key (a variant needs name, kind and "
                             "set)")
    name, kind = e["name"], e["kind"]
    if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS:
        raise SweepError(f"{where}.name = {name!r}: expected a non-empty name of letters, "
                         "digits, '-', '_' and '.' (it names result rows and files)")
    if name in kinds or name in PRESETS:
        raise SweepError(f"{where}.name = {name!r}: the name of a controller kind or preset;"
                         " expected a name of its own")
    table = f"controllers.{n} ({name})"
    where = f"{src}: {table}"
    if kind not in kinds:
        raise SweepError(f"{where}.kind = {kind!r}: expected one of {', '.join(kinds)}")
    if kind == "none":
        raise SweepError(f"{where}.kind = 'none': expected an assisting kind (every "
                         "assisted run is classed against the plain unassisted twin "
                         "\"none\")")
    sets = e.get("set", {})
    if not isinstance(sets, dict):
        raise SweepError(f"{where}.set = {sets!r}: expected a table of \"dotted.key\" = "
                         "value")
    for k, v in sets.items():
        _check_key(src, f"{table}.set", k, base)
        if k == "controller.kind":
            raise SweepError(f"{where}.set.\"{k}\": the kind is the variant's kind key")
        if k in varied:
            raise SweepError(f"{where}.set.\"{k}\": also varied by the sweep; expected "
                             "keys the sweep does not vary (the twins would differ in more "
                             "than the controller)")
        if isinstance(v, dict):
            raise SweepError(f"{where}.set.\"{k}\" = {v!r}: expected a value (number, "
                             "string, boolean or list), not a table")
    var = ControllerVariant(name, kind, tuple(sets.items()))
    # Validate the keys on the base now, so the error names the variant and the key.
    d = apply_keys(copy.deepcopy(base), dict(var.set))
    try:
        scenario_from_dict(d, f"{where}: set on the base")
    except ScenarioError as e:
        raise SweepError(str(e)) from None
    return var


def read_sweep(path: str | Path) -> Sweep:
    """Load and validate a sweep file; a relative ``base`` is taken from its folder.

    Parameters
    ----------
    path : str or Path
        Sweep TOML file.

    Returns
    -------
    Sweep
        The validated sweep; a SweepError names the file, the key and what was expected.
    """
    path = Path(path)
    return sweep_from_dict(read_toml(path, SweepError), str(path), root=path.parent)
