"""The one registry of controller kinds and presets: the CLI, the scenario schema, the sweep
files and :func:`steerguard.control.make_controller` all read it.

A kind maps to a factory ``factory(**params) -> Controller``. The built-in kinds name their
factory as ``"module:function"`` (imported when first built, so loading a scenario needs no
CasADi); :func:`register_controller` adds a kind with any callable. A preset is a kind run
with scenario keys of its own (:class:`ControllerVariant`).

This module is a leaf: it imports nothing of steerguard.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["ControllerVariant", "PRESETS", "RECOMMENDED", "controller_kinds",
           "controller_names", "controller_factory", "register_controller",
           "driver_model_names", "driver_record", "driver_records", "register_driver_name",
           "register_driver_record"]


@dataclass(frozen=True)
class ControllerVariant:
    """A controller kind run with scenario keys of its own (a sweep's table entry in
    ``controllers``, or a preset)."""

    name: str
    """The name results.csv, the classes and the report use (letters, digits, ``-_.``)."""
    kind: str
    """The controller kind it builds (one of :func:`controller_kinds` but "none")."""
    set: tuple[tuple[str, Any], ...] = ()
    """(dotted scenario key, value) applied on top of each case, in order."""
    description: str = ""


_KINDS: dict[str, str | Callable[..., Any]] = {
    "rti": "steerguard.control.factories:rti",
    "exact": "steerguard.control.factories:exact",
    "none": "steerguard.control.factories:none",
    "angle-mpc": "steerguard.control.factories:angle_mpc",
    "rti-hpipm": "steerguard.control.factories:rti_hpipm",
    "gn-hpipm": "steerguard.control.factories:gn_hpipm",
    "fatrop": "steerguard.control.factories:fatrop",
    "rti-branch": "steerguard.control.robust:rti_branch",
}

PRESETS: dict[str, ControllerVariant] = {
    "rti-intent": ControllerVariant(
        "rti-intent", "rti",
        (("controller.prediction", "intent"), ("safety.margin", 0.35)),
        "The paper's RTI controller with the intent-aware prediction (the driver's "
        "measured torque carried over the horizon) and a 0.35 m lateral margin "
        "instead of 0.1 m. A compliant driver keeps steering about 0.8 s after he feels "
        "the torque (reaction and blend), so the EV overshoots the bound by 0.2-0.3 m; "
        "the margin absorbs it. Measured on sweeps/paper-neighbourhood.toml: see "
        "docs/results/paper-neighbourhood.md."),
    "rti-robust": ControllerVariant(
        "rti-robust", "rti-branch",
        (("controller.prediction", "intent"), ("safety.margin", 0.35),
         ("monitor.override_rule", "torque-time"), ("monitor.override_torque", 3.5),
         ("monitor.override_impulse", 0.6), ("monitor.rate_down", 2.5)),
        "The recommended controller: the RTI torque MPC that chooses between abort and "
        "finish (steerguard.control.robust: the finish branch, the target lane ahead of "
        "the TV's box, whenever it is clear; once the abort branch acts it is held, the "
        "conflict side's bound at the home lane's centre, until the conflict is over or "
        "the driver steers back himself), its prediction the driver's largest recent "
        "estimated torque held over the horizon whatever his reaction, a 0.35 m lateral "
        "margin, and the monitor's torque-time override rule (a one-sided CUSUM of the "
        "opposing torque over 3.5 Nm latching at 0.6 Nm s, or at once at 9.25 Nm) that "
        "lets a reflex of the arms pass and a held effort override, its torque falling "
        "at most 2.5 Nm/s (a driver held back is not let go at once). Measured on "
        "sweeps/driver-models.toml: see docs/results/driver-models.md."),
}
"""Named controller variants beyond the paper, usable wherever a kind is (``run
--controller``, a sweep's ``controllers``). The paper's own settings (prediction "paper",
margin 0.1 m) stay the scenarios' defaults."""

RECOMMENDED = "rti-robust"
"""The controller recommended for use (a kind or a preset); the default of ``steerguard
run``."""


def controller_kinds() -> tuple[str, ...]:
    """The registered controller kinds, built-in first."""
    return tuple(_KINDS)


def controller_names() -> tuple[str, ...]:
    """Every name a user may give: the kinds, then the presets."""
    return (*_KINDS, *PRESETS)


def register_controller(name: str, factory: Callable[..., Any]) -> None:
    """Make ``name`` a controller kind built by ``factory``.

    Parameters
    ----------
    name : str
        The kind's name (as ``[controller] kind`` and ``--controller`` give it); must not
        be a preset's or a built-in kind's.
    factory : callable
        ``factory(**params) -> Controller``, called with the keyword arguments
        :func:`steerguard.control.make_controller` receives (``vehicle``, ``steering``,
        ``mpc``, ``safety``, ``road``, ``idm``, and for assisted kinds ``identify``,
        ``prediction``, ``probe``, ``fail_hook``); it may ignore those it does not use.
    """
    if not isinstance(name, str) or not name or name in PRESETS or (
            name in _KINDS and isinstance(_KINDS[name], str)):
        raise ValueError(f"register_controller: name = {name!r}: expected a new kind name")
    if not callable(factory):
        raise TypeError(f"register_controller: factory for {name!r} is not callable")
    _KINDS[name] = factory


def controller_factory(kind: str) -> Callable[..., Any]:
    """The factory of ``kind``.

    Parameters
    ----------
    kind : str
        A registered kind.

    Raises
    ------
    ValueError
        If ``kind`` is not registered.
    """
    try:
        f = _KINDS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"unknown controller kind {kind!r}: expected one of "
                         f"{', '.join(_KINDS)}") from None
    return load_entry(f)


def load_entry(entry: str | Callable[..., Any]) -> Callable[..., Any]:
    """A registry entry's callable: ``"module:function"`` imported (when first used), a
    callable as it is.

    Parameters
    ----------
    entry : str or callable
        The entry.
    """
    if isinstance(entry, str):
        mod, _, attr = entry.partition(":")
        return getattr(importlib.import_module(mod), attr)
    return entry


# ---------------------------------------------------------------- driver models' parameter records

_DRIVER_RECORDS: dict[str, str | type] = {
    "two-point": "steerguard.params:TwoPointDriverParams",
    "preview": "steerguard.params:PreviewDriverParams",
    "neuromuscular": "steerguard.params:NeuromuscularDriverParams",
}
"""Driver model -> the frozen record of its own ``[driver]`` keys (the schema reads it; the
paper's driver's keys are ``DriverParams`` itself, and a model registered without a record
takes only the shared keys)."""


def register_driver_record(name: str, record: type) -> None:
    """Give driver model ``name`` its own ``[driver]`` keys: the fields of ``record``.

    Parameters
    ----------
    name : str
        The model's name (as ``[driver] model`` gives it); must not have a record yet.
    record : type
        A frozen dataclass with defaults for every field, validated on construction.
    """
    if not isinstance(name, str) or not name or name == "paper" or name in _DRIVER_RECORDS:
        raise ValueError(f"register_driver_record: name = {name!r}: expected a model "
                         "without a record")
    if not isinstance(record, type):
        raise TypeError(f"register_driver_record: record for {name!r} is not a class")
    _DRIVER_RECORDS[name] = record


def driver_record(model: str) -> type | None:
    """The record of driver model ``model``'s own keys; None if it has none (the paper's
    driver, whose keys are ``DriverParams``, or a model registered without one).

    Parameters
    ----------
    model : str
        A driver model's name.
    """
    r = _DRIVER_RECORDS.get(model)
    if isinstance(r, str):
        mod, _, attr = r.partition(":")
        r = _DRIVER_RECORDS[model] = getattr(importlib.import_module(mod), attr)
    return r


def driver_records() -> tuple[str, ...]:
    """The driver models that have a record of their own."""
    return tuple(_DRIVER_RECORDS)


_DRIVER_NAMES: list[str] = ["paper", *_DRIVER_RECORDS]
"""Every driver model's name (the simulator's registry adds the ones registered later), so
the schema can refuse an unknown ``[driver] model`` on load."""


def register_driver_name(name: str) -> None:
    """Make ``name`` a driver model's name the schema accepts (called by
    :func:`steerguard.sim.driver.register_driver_model`).

    Parameters
    ----------
    name : str
        The model's name.
    """
    if name not in _DRIVER_NAMES:
        _DRIVER_NAMES.append(name)


def driver_model_names() -> tuple[str, ...]:
    """The names a scenario's ``[driver] model`` may give."""
    return tuple(_DRIVER_NAMES)
