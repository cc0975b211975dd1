"""The closed-loop simulator: plant, drivers, traffic and the multi-rate loop."""

from .driver import Driver, DriverParams, arm_impedance, calibrate_amplitude
from .loop import simulate
from .plant import ArmImpedance, Plant, PlantParams
from .traffic import TargetSpec, Traffic

__all__ = [
    "ArmImpedance",
    "Driver",
    "DriverParams",
    "Plant",
    "PlantParams",
    "TargetSpec",
    "Traffic",
    "arm_impedance",
    "calibrate_amplitude",
    "simulate",
]
