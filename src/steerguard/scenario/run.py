"""From a scenario to a run: build the scenario's controller and simulate.

The scenario layer sits above both the simulator and the controllers: the simulator knows
only the controller protocol, and this is where a kind ("rti", "exact", "none") becomes a
controller object.
"""

from __future__ import annotations

from ..record.log import RunLog
from ..sim.loop import simulate
from .schema import CONTROLLER_KINDS, Scenario

__all__ = ["build_controller", "run_scenario", "traffic_model", "TRAFFIC_MODELS"]

TRAFFIC_MODELS = ("ours", "sumo")
"""Who drives the TVs: the simulator's own IDM, or Eclipse SUMO (adapters.traffic_sim)."""


def build_controller(scenario: Scenario, kind: str | None = None):
    """The controller for ``scenario``: ``kind`` (default the scenario's own), built with
    the scenario's parameters; an MPC comes behind a measurement validator with the
    scenario's ``[validation]`` ranges (a :class:`~steerguard.control.guarded.
    GuardedController` without a monitor of its own) and fails solves at
    ``faults.solver_fail_rate``. Raises ``ValueError`` for an unknown kind."""
    kind = scenario.controller if kind is None else kind
    if kind not in CONTROLLER_KINDS:
        raise ValueError(f"unknown controller kind {kind!r}: expected one of "
                         f"{', '.join(CONTROLLER_KINDS)}")
    from ..control import make_controller  # lazily: loading a scenario needs no CasADi OCP

    adapt = {} if kind == "none" else {"identify": scenario.identify,
                                       "prediction": scenario.prediction,
                                       "probe": scenario.probe}
    if kind != "none":  # fault injection: solves made to fail at faults.solver_fail_rate
        adapt["fail_hook"] = scenario.faults.solver_hook()
    ctrl = make_controller(kind, vehicle=scenario.vehicle, steering=scenario.steering,
                           mpc=scenario.mpc, safety=scenario.safety, road=scenario.road,
                           idm=scenario.idm, **adapt)
    if kind != "none":
        # Measurement validation in front of the MPC (issue 5). The safety monitor is not
        # here: it sits on the EPS side of the simulator's loop, where every command passes
        # through it whatever produced it (one monitor, not two in series).
        from ..control.guarded import GuardedController
        from ..control.validation import MeasurementValidator

        ctrl = GuardedController(ctrl, MeasurementValidator(scenario.validation),
                                 monitor=None)
    if not hasattr(ctrl, "kind"):
        try:
            ctrl.kind = kind
        except AttributeError:
            pass
    return ctrl


def traffic_model(name: str = "ours"):
    """The traffic factory for :func:`~steerguard.sim.loop.simulate` named ``name``:
    "ours" (``None``, the simulator's own IDM traffic) or "sumo" (Eclipse SUMO, extra
    ``sumo``). Raises ``ValueError`` for an unknown name and ``RuntimeError`` when SUMO is
    not installed."""
    if name not in TRAFFIC_MODELS:
        raise ValueError(f"unknown traffic model {name!r}: expected one of "
                         f"{', '.join(TRAFFIC_MODELS)}")
    if name == "ours":
        return None
    from ..adapters.traffic_sim import sumo_available, sumo_traffic  # optional extra

    why = sumo_available()
    if why is not None:
        raise RuntimeError(f"SUMO traffic is not available: {why}")
    return sumo_traffic


def run_scenario(scenario: Scenario, kind: str | None = None, controller=None,
                 traffic: str = "ours") -> RunLog:
    """Simulate ``scenario`` with ``controller``, or else one built for ``kind`` (default:
    the scenario's controller kind), with the TVs driven by ``traffic`` (see
    :func:`traffic_model`). The log's meta records the kind and the traffic model."""
    kind = scenario.controller if kind is None else kind
    factory = traffic_model(traffic)
    ctrl = build_controller(scenario, kind) if controller is None else controller
    log = simulate(scenario, ctrl, traffic=factory)
    if controller is None:
        log.meta["controller"] = kind
    log.meta["traffic"] = traffic
    return log
