"""Scenarios: schema and TOML loading, the shipped library, and running one."""

from .library import library_names, library_path, load_scenario
from .run import build_controller, run_scenario
from .schema import (
    CONTROLLER_KINDS,
    Scenario,
    ScenarioError,
    read_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

__all__ = [
    "CONTROLLER_KINDS",
    "Scenario",
    "ScenarioError",
    "build_controller",
    "library_names",
    "library_path",
    "load_scenario",
    "read_scenario",
    "run_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
]
