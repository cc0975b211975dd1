"""steerguard: torque-based steering assistance for collision avoidance during lane changes.

Implements Ercan et al., AVEC'16 (see SPEC.md for the equations) with a real-time NMPC,
a closed-loop simulator, scenario sweeps and integrations.
"""

from .control import NullController, TorqueMPC, make_controller
from .params import (
    IDMParams,
    MPCParams,
    RoadParams,
    SafetyParams,
    SteeringParams,
    VehicleParams,
)
from .record import RunLog
from .scenario import Scenario, ScenarioError, load_scenario, run_scenario
from .scenario.run import register_traffic_model
from .sim import simulate
from .state import NX, STATE_FIELDS, Command, Observation, StepInfo, TargetObservation, X

__version__ = "0.1.0"


def _sumo_traffic():
    # The package root wires the optional integrations into the scenario layer, which sits
    # below the adapters (layering contract in pyproject.toml); imported only when used.
    from .adapters.traffic_sim import sumo_traffic_factory

    return sumo_traffic_factory()


register_traffic_model("sumo", _sumo_traffic)

__all__ = [
    "IDMParams",
    "MPCParams",
    "RoadParams",
    "SafetyParams",
    "SteeringParams",
    "VehicleParams",
    "NX",
    "STATE_FIELDS",
    "Command",
    "Observation",
    "StepInfo",
    "TargetObservation",
    "X",
    "NullController",
    "TorqueMPC",
    "make_controller",
    "RunLog",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "run_scenario",
    "simulate",
]
