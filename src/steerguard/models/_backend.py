"""Pick NumPy or CasADi math from the argument type, so one source serves both."""

from __future__ import annotations

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*args) -> bool:
    """Whether any argument is a CasADi expression."""
    return any(isinstance(a, _CASADI_TYPES) for a in args)


class _Np:
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)

    @staticmethod
    def stack(items):
        return np.array(items, dtype=float)

    @staticmethod
    def fmax(a, b):
        return np.maximum(a, b)

    @staticmethod
    def fmin(a, b):
        return np.minimum(a, b)


class _Ca:
    sin = staticmethod(ca.sin)
    cos = staticmethod(ca.cos)
    sqrt = staticmethod(ca.sqrt)
    fmax = staticmethod(ca.fmax)
    fmin = staticmethod(ca.fmin)

    @staticmethod
    def stack(items):
        return ca.vertcat(*items)


def backend(*args):
    """Math namespace (sin, cos, sqrt, stack, fmax, fmin) fitting the arguments."""
    return _Ca if is_symbolic(*args) else _Np
