"""Controllers: the protocol, the no-assist baseline and the torque NMPC.

Use :func:`make_controller` to build one by name; adding a kind (e.g. "angle-mpc") is one
entry in ``_FACTORIES``.
"""

from __future__ import annotations

from collections.abc import Callable

from ..params import MPCParams
from .base import Controller, NullController
from .mpc import TorqueMPC

__all__ = ["Controller", "NullController", "TorqueMPC", "make_controller", "CONTROLLER_KINDS"]


def _null(mpc: MPCParams = MPCParams(), **_ignored) -> NullController:
    # Accepts (and ignores) the MPC's other parameters, so one call site serves every kind.
    return NullController(mpc)


_FACTORIES: dict[str, Callable[..., Controller]] = {
    "rti": lambda **kw: TorqueMPC(solver="rti", **kw),
    "exact": lambda **kw: TorqueMPC(solver="exact", **kw),
    "none": _null,
}

CONTROLLER_KINDS: tuple[str, ...] = tuple(_FACTORIES)
"""Names accepted by :func:`make_controller`."""


def make_controller(kind: str, **params) -> Controller:
    """Build a controller by name.

    Parameters
    ----------
    kind : ``"rti"`` (TorqueMPC, real-time iteration), ``"exact"`` (TorqueMPC, IPOPT to
        convergence) or ``"none"`` (NullController, no assistance).
    **params : keyword arguments of :class:`TorqueMPC` (``vehicle``, ``mpc``, ...); the
        null controller uses only ``mpc``.

    Raises
    ------
    ValueError
        If ``kind`` is not one of :data:`CONTROLLER_KINDS`.
    """
    try:
        factory = _FACTORIES[kind]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown controller kind {kind!r}: expected one of {', '.join(CONTROLLER_KINDS)}"
        ) from None
    return factory(**params)
