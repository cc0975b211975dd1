"""Driver-in-the-loop steering model (7): corrective torque to steering-wheel angle."""

from __future__ import annotations

from ..params import SteeringParams
from ._backend import backend

__all__ = ["steering_rhs", "road_wheel_angle", "steady_angle"]


def steering_rhs(theta, theta_dot, tau_c, p: SteeringParams):
    """Time derivative of ``[theta, theta_dot]`` (7).

    Parameters
    ----------
    theta : steering-wheel angle [rad]
    theta_dot : steering-wheel rate [rad/s]
    tau_c : corrective torque [Nm]
    p : SteeringParams
    """
    m = backend(theta, theta_dot, tau_c)
    return m.stack([theta_dot, (tau_c - p.b_eq * theta_dot - p.k_eq * theta) / p.J_eq])  # (7)


def road_wheel_angle(theta, p: SteeringParams):
    """Road-wheel angle delta = theta / i_s [rad] (SPEC section 3, our coupling)."""
    return theta / p.ratio


def steady_angle(tau_c: float, p: SteeringParams) -> float:
    """Steady wheel angle of (7) under a constant torque ``tau_c`` [Nm], in rad."""
    return tau_c / p.k_eq
