"""Factories of the built-in controller kinds, named by :mod:`steerguard.registry`."""

from __future__ import annotations

from ..params import IdentificationParams, IntentParams, MPCParams, SteeringParams
from .adaptation import Adaptation, make_adaptation
from .angle_mpc import AngleMPC
from .base import NullController
from .mpc import TorqueMPC

__all__ = ["torque_mpc", "rti", "exact", "none", "angle_mpc", "rti_hpipm", "gn_hpipm",
           "fatrop"]


def torque_mpc(solver: str, steering: SteeringParams = SteeringParams(),
               identify: bool = False, prediction: str = "paper",
               identification: IdentificationParams | None = None,
               intent: IntentParams = IntentParams(), probe: float = 0.0,
               adaptation: Adaptation | None = None, **params) -> TorqueMPC:
    """:class:`TorqueMPC` with its adaptation built from the options (or given ready).

    Parameters
    ----------
    solver : str
        One of :data:`steerguard.control.mpc.SOLVERS`.
    steering : SteeringParams
        The model (7) of the prediction, and the identification's prior.
    identify, prediction, identification, intent, probe
        The options of :func:`~steerguard.control.adaptation.make_adaptation`.
    adaptation : Adaptation, optional
        A ready adaptation, instead of those options.
    **params
        The other keyword arguments of :class:`TorqueMPC`.

    Raises
    ------
    ValueError
        If both ``adaptation`` and options are given.
    """
    options = (identify, prediction, identification, intent, probe)
    if adaptation is None:
        adaptation = make_adaptation(steering, *options)
    elif options != (False, "paper", None, IntentParams(), 0.0):
        raise ValueError("make_controller: pass either adaptation= or the options it is "
                         "built from (identify, prediction, identification, intent, probe)")
    return TorqueMPC(steering=steering, solver=solver, adaptation=adaptation, **params)


def rti(**params) -> TorqueMPC:
    """The paper's controller: :class:`TorqueMPC` with the real-time iteration.

    Parameters
    ----------
    **params
        Keyword arguments of :func:`torque_mpc`.
    """
    return torque_mpc("rti", **params)


def exact(**params) -> TorqueMPC:
    """:class:`TorqueMPC` solved to convergence with IPOPT.

    Parameters
    ----------
    **params
        Keyword arguments of :func:`torque_mpc`.
    """
    return torque_mpc("exact", **params)


def rti_hpipm(**params) -> TorqueMPC:
    """:class:`TorqueMPC` with the real-time iteration on the stage-structured QP (HPIPM).

    Parameters
    ----------
    **params
        Keyword arguments of :func:`torque_mpc`.
    """
    return torque_mpc("rti-hpipm", **params)


def gn_hpipm(**params) -> TorqueMPC:
    """:class:`TorqueMPC` solved to convergence by Gauss-Newton SQP on the stage-structured
    QP (HPIPM).

    Parameters
    ----------
    **params
        Keyword arguments of :func:`torque_mpc`.
    """
    return torque_mpc("gn-hpipm", **params)


def fatrop(**params) -> TorqueMPC:
    """:class:`TorqueMPC` solved to convergence by fatrop on the stage-structured NLP.

    Parameters
    ----------
    **params
        Keyword arguments of :func:`torque_mpc`.
    """
    return torque_mpc("fatrop", **params)


def none(mpc: MPCParams = MPCParams(), **_ignored) -> NullController:
    """No assistance.

    Parameters
    ----------
    mpc : MPCParams
        Gives Ts and the moves per solve.
    **_ignored
        The MPC's other parameters (accepted, so one call site serves every kind).
    """
    return NullController(mpc)


def angle_mpc(identify: bool = False, prediction: str = "paper", probe: float = 0.0,
              **params) -> AngleMPC:
    """The steering-angle MPC baseline.

    Parameters
    ----------
    identify, prediction, probe
        Ignored: the angle MPC has no column model (7) in its OCP, so the torque MPC's
        adaptations do not apply; accepted so that one scenario can be run with every kind.
    **params
        Keyword arguments of :class:`AngleMPC`.
    """
    del identify, prediction, probe
    return AngleMPC(**params)
