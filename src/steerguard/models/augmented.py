"""The augmented 8-state model zeta = [xi, theta, theta_dot] and its Euler discretisation
(SPEC section 3). The controller's prediction model; NumPy or CasADi."""

from __future__ import annotations

from ..params import SteeringParams, VehicleParams
from ..state import X
from ._backend import backend
from .bicycle import bicycle_rhs
from .steering import road_wheel_angle, steering_rhs

__all__ = ["augmented_rhs", "euler_step"]


def augmented_rhs(zeta, u, kappa, vp: VehicleParams, sp: SteeringParams):
    """Time derivative of ``zeta`` under corrective torque ``u`` [Nm] and curvature ``kappa``
    [1/m]: (1)-(4) driven by delta = theta / i_s, and (7)."""
    m = backend(zeta, u, kappa)
    theta, theta_dot = zeta[X.THETA], zeta[X.THETA_DOT]
    xi_dot = bicycle_rhs(zeta[0:6], road_wheel_angle(theta, sp), kappa, vp)
    st_dot = steering_rhs(theta, theta_dot, u, sp)
    return m.stack([xi_dot[i] for i in range(6)] + [st_dot[0], st_dot[1]])


def euler_step(zeta, u, kappa, Ts: float, vp: VehicleParams, sp: SteeringParams):
    """Forward Euler: zeta_{k+1} = zeta_k + Ts f(zeta_k, u_k, kappa_k) (13b)."""
    return zeta + Ts * augmented_rhs(zeta, u, kappa, vp, sp)
