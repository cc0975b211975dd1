"""The simulated ego vehicle: nonlinear bicycle, tyres, and the steering column with the
driver's arms on it (docs/equations.md sections 2, 3 and 9), integrated by RK4 at a fine step.

This is the *plant*, a code path of its own, not the controller's Euler prediction model:

* vehicle (1a)-(1f); with linear tyres (default) the right-hand side is
  :func:`steerguard.models.bicycle_rhs` itself (one source), with the opt-in Pacejka tyre
  the same equations with the magic-formula forces and road friction ``mu``;
* the speed is held by the driver: ``a_x = -r vy`` so that d(vx)/dt = 0 in (1a);
* the column ``J_s th'' + b_s th' = tau_d + tau_c - tau_r`` (6) with the aligning torque
  ``tau_r = 2 F_c,f t_p / i_s`` (front tyre force times a trail, through the ratio), and
  the driver's arms as an impedance around an intended wheel angle ``th_d``
  (docs/equations.md section 9)::

      tau_d = k_dr (th_d - th) + b_dr (th_d' - th') - J_dr th'' + c tau_r

  where ``c`` is the share of the aligning torque the driver compensates. The implicit
  ``th''`` is solved algebraically; with ``J_s + J_dr = J_eq``, ``b_s + b_dr = b_eq``,
  ``k_dr = k_eq``, ``c = 1`` and ``th_d = 0`` the column is exactly (7).

The whole RK4 step is one CasADi ``Function`` so that the hot loop crosses into CasADi once
per fine step.
"""

from __future__ import annotations

import functools
import math
import threading

import casadi as ca
import numpy as np

from ..models.bicycle import bicycle_rhs, lateral_forces, slip_angles
from ..params import (
    ArmImpedance,
    PlantParams,
    SteeringParams,
    VehicleParams,
)
from ..state import NX, X

__all__ = ["PlantParams", "ArmImpedance", "Plant", "GRAVITY", "shared_plant"]

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2]."""

def _pacejka_forces(vx, vy, r, delta, vp: VehicleParams, pp: PlantParams):
    """Magic-formula lateral forces of one tyre per axle in the body frame [N]."""
    alpha_f, alpha_r = slip_angles(vx, vy, r, delta, vp)  # (3)
    L = vp.lf + vp.lr
    out = []
    for alpha, C_alpha, Fz in ((alpha_f, vp.Cf, vp.m * GRAVITY * vp.lr / (2 * L)),
                               (alpha_r, vp.Cr, vp.m * GRAVITY * vp.lf / (2 * L))):
        D = pp.mu * Fz
        B = C_alpha / (pp.pacejka_C * D)  # B C D = cornering stiffness: same slope as (2)
        Ba = B * alpha
        out.append(-D * ca.sin(pp.pacejka_C * ca.atan(Ba - pp.pacejka_E * (Ba - ca.atan(Ba)))))
    return out[0] * ca.cos(delta), out[1], out[0]  # (4); last: F_c,f for tau_r


class Plant:
    """The ego vehicle with its steering column, stepped by RK4.

    Parameters
    ----------
    vehicle : VehicleParams
    steering : SteeringParams
        Only ``ratio`` is used by the plant (delta = theta / i_s).
    params : PlantParams

    Notes
    -----
    :meth:`step` takes the corrective torque ``tau_c`` [Nm], the driver's intent ``th_d``
    [rad] and its rate [rad/s] (held over the step), the arms and the curvature, and returns
    the next state with the driver torque ``tau_d`` and aligning torque ``tau_r`` [Nm]
    at the start of the step (the EPS torque sensor reading).
    """

    def __init__(self, vehicle: VehicleParams, steering: SteeringParams,
                 params: PlantParams = PlantParams()) -> None:
        self.vehicle, self.steering, self.params = vehicle, steering, params
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", 3)  # tau_c, th_d, th_d_dot
        p = ca.SX.sym("p", 5)  # k_dr, b_dr, J_dr, comp, kappa
        h = params.dt

        def f(z):
            xdot, tau_d, tau_r, _ = self._rhs(z, u, p)
            return xdot, tau_d, tau_r

        k1, tau_d0, tau_r0 = f(x)
        k2 = f(x + 0.5 * h * k1)[0]
        k3 = f(x + 0.5 * h * k2)[0]
        k4 = f(x + h * k3)[0]
        x_next = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self._rhs_fn = ca.Function("plant_rhs", [x, u, p], list(self._rhs(x, u, p)))
        # Hot path: one packed input [x, u, p] and one packed output [x_next, tau_d, tau_r],
        # evaluated through CasADi's buffer interface on preallocated arrays (about 1 us per
        # call, against about 20 us for an ordinary call with conversions).
        self._step_fn = ca.Function("plant_step", [ca.vertcat(x, u, p)],
                                    [ca.vertcat(x_next, tau_d0, tau_r0)])
        self._in = np.zeros(NX + 8)
        self._out = np.zeros(NX + 2)
        self._buf, self._eval = self._step_fn.buffer()
        self._buf.set_arg(0, memoryview(self._in))
        self._buf.set_res(0, memoryview(self._out))

    def _rhs(self, z, u, p):
        vp, sp, pp = self.vehicle, self.steering, self.params
        tau_c, th_d, th_d_dot = u[0], u[1], u[2]
        k_dr, b_dr, J_dr, comp, kappa = p[0], p[1], p[2], p[3], p[4]
        vx, vy, r = z[X.VX], z[X.VY], z[X.R]
        th, th_dot = z[X.THETA], z[X.THETA_DOT]
        delta = th / sp.ratio  # docs/equations.md section 9: delta = theta / i_s
        xi = z[0:6]
        a_x = -r * vy  # the driver holds the speed: d(vx)/dt = 0 in (1a)
        if pp.tyre == "linear":
            xi_dot = bicycle_rhs(xi, delta, kappa, vp, a_x=a_x)  # (1a)-(1f), (2)-(4)
            F_cf = lateral_forces(vx, vy, r, delta, vp)[0] / ca.cos(delta)
        else:
            F_yf, F_yr, F_cf = _pacejka_forces(vx, vy, r, delta, vp, pp)
            epsi, ey = z[X.EPSI], z[X.EY]
            s_dot = (vx * ca.cos(epsi) - vy * ca.sin(epsi)) / (1.0 - kappa * ey)  # (1f)
            xi_dot = ca.vertcat(
                r * vy + a_x,  # (1a)
                -r * vx + (2.0 / vp.m) * (F_yf + F_yr),  # (1b)
                (2.0 / vp.I) * (vp.lf * F_yf - vp.lr * F_yr),  # (1c)
                r - kappa * s_dot,  # (1d)
                vx * ca.sin(epsi) + vy * ca.cos(epsi),  # (1e)
                s_dot,  # (1f)
            )
        # Aligning torque at the wheel: both front tyres' force times the trail, through the
        # ratio. A leftward force (delta > 0) gives tau_r > 0, which turns the wheel back.
        tau_r = 2.0 * F_cf * pp.trail / sp.ratio
        # Column (6) with the arms: solve J_s th'' + b_s th' = tau_d + tau_c - tau_r for th''
        # with tau_d = k (th_d - th) + b (th_d' - th') - J th'' + comp tau_r.
        th_ddot = (tau_c + k_dr * (th_d - th) + b_dr * (th_d_dot - th_dot)
                   + (comp - 1.0) * tau_r - pp.b_s * th_dot) / (pp.J_s + J_dr)
        tau_d = k_dr * (th_d - th) + b_dr * (th_d_dot - th_dot) - J_dr * th_ddot + comp * tau_r
        xdot = ca.vertcat(xi_dot, th_dot, th_ddot)
        return xdot, tau_d, tau_r, th_ddot

    @staticmethod
    def arm_vector(arm: ArmImpedance, kappa: float) -> np.ndarray:
        """Pack arm impedance and curvature [1/m] into the parameter vector of :meth:`step`.

        Parameters
        ----------
        arm : ArmImpedance
            The driver's arms (k_dr [Nm/rad], b_dr [Nm s/rad], J_dr [kg m^2], comp [-]).
        kappa : float
            Road curvature [1/m].

        Returns
        -------
        ndarray
            ``[k_dr, b_dr, J_dr, comp, kappa]``.
        """
        return np.array([arm.k, arm.b, arm.J, arm.comp, kappa], dtype=float)

    def step(self, x: np.ndarray, tau_c: float, th_d: float, th_d_dot: float,
             p: np.ndarray) -> tuple[np.ndarray, float, float]:
        """One RK4 step of ``params.dt`` [s].

        Parameters
        ----------
        x : ndarray
            The state zeta (layout :class:`~steerguard.state.X`, SI units) at the start of the step.
        tau_c : float
            Corrective torque [Nm], held over the step.
        th_d, th_d_dot : float
            The driver's intended wheel angle [rad] and its rate [rad/s], held over the
            step.
        p : ndarray
            Arms and curvature, from :meth:`arm_vector`.

        Returns
        -------
        x_next : ndarray
            The next state.
        tau_d : float
            Driver torque [Nm] at the start of the step.
        tau_r : float
            Aligning torque [Nm] at the start of the step.
        """
        inp = self._in
        inp[:NX] = x
        inp[NX] = tau_c
        inp[NX + 1] = th_d
        inp[NX + 2] = th_d_dot
        inp[NX + 3:] = p
        self._eval()
        out = self._out
        return out[:NX].copy(), float(out[NX]), float(out[NX + 1])

    def rhs(self, x: np.ndarray, tau_c: float, th_d: float, th_d_dot: float,
            p: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """Time derivative of the state and tau_d, tau_r [Nm], th'' [rad/s^2] at ``x``.

        Parameters
        ----------
        x : ndarray
            The state zeta (layout :class:`~steerguard.state.X`, SI units).
        tau_c : float
            Corrective torque [Nm].
        th_d : float
            The driver's intended wheel angle [rad].
        th_d_dot : float
            Its rate [rad/s].
        p : ndarray
            Arms and curvature, from :meth:`arm_vector`.

        Returns
        -------
        xdot : ndarray
            d zeta / dt, in the units of ``x`` per second.
        tau_d : float
            Driver torque [Nm].
        tau_r : float
            Aligning torque [Nm].
        th_ddot : float
            Steering-wheel acceleration [rad/s^2].
        """
        xdot, tau_d, tau_r, th_ddot = self._rhs_fn(x, (tau_c, th_d, th_d_dot), p)
        return np.asarray(xdot).ravel(), float(tau_d), float(tau_r), float(th_ddot)

    def steady_state(self, speed: float, kappa: float) -> tuple[np.ndarray, float]:
        """Steady cornering on the lane centre at ``speed`` [m/s] on curvature ``kappa``
        [1/m] with no corrective torque.

        Parameters
        ----------
        speed : float
            Longitudinal speed v_x [m/s].
        kappa : float
            Road curvature [1/m].

        Returns
        -------
        x : ndarray
            The state (theta_dot = 0, e_y = s = 0, e_psi the sideslip's opposite).
        tau_r : float
            The aligning torque [Nm].

        Raises
        ------
        ValueError
            When the Newton solve finds no steady state.
        """
        x = np.zeros(NX)
        x[X.VX] = speed
        if kappa == 0.0:
            return x, 0.0
        free = ca.SX.sym("free", 4)  # vy, r, theta, e_psi (the sideslip needs e_psi != 0)
        z = ca.vertcat(speed, free[0], free[1], free[3], 0, 0, free[2], 0)
        xdot, _, tau_r, _ = self._rhs(z, ca.DM.zeros(3), ca.DM([1.0, 0, 0, 1.0, kappa]))
        # vy' = 0, r' = 0, e_psi' = 0, e_y' = 0: the car follows the lane centre.
        g = ca.vertcat(xdot[X.VY], xdot[X.R], xdot[X.EPSI], xdot[X.EY])
        solve = ca.rootfinder("ss", "newton", ca.Function("g", [free], [g]))
        sol = np.asarray(solve(ca.DM([0.0, speed * kappa, 0.0, 0.0]))).ravel()
        if not all(math.isfinite(v) for v in sol):
            raise ValueError(f"no steady state at {speed} m/s on curvature {kappa} 1/m")
        x[X.VY], x[X.R], x[X.THETA], x[X.EPSI] = sol
        tr = float(ca.Function("tr", [free], [tau_r])(sol))
        return x, tr


@functools.lru_cache(maxsize=16)
def _shared(vp: VehicleParams, sp: SteeringParams, pp: PlantParams, thread: int) -> Plant:
    return Plant(vp, sp, pp)


def shared_plant(vehicle: VehicleParams, steering: SteeringParams,
                 params: PlantParams = PlantParams()) -> Plant:
    """A :class:`Plant` for these parameters, built once per thread and reused (building the
    RK4 Function takes a few ms; a Plant's evaluation buffers must not be shared between
    threads).

    Parameters
    ----------
    vehicle : VehicleParams
    steering : SteeringParams
    params : PlantParams
    """
    return _shared(vehicle, steering, params, threading.get_ident())
