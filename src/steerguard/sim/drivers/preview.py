"""The optimal preview steering model (MacAdam 1980, "An optimal preview control for
linear systems", J. Dyn. Sys. Meas. Control 102; MacAdam 1981, "Application of an optimal
preview control for simulation of closed-loop automobile driving", IEEE Trans. SMC-11):
the driver holds an internal model of his car and, at every instant, chooses the
road-wheel angle ``delta`` that, held constant over the preview window ``[0, T]``,
minimises the squared error between his target path and the lateral position his model
predicts:

    min over delta of  sum_i (y(t + eta_i) - e_y,pred(eta_i))^2,   eta_i = i T / N

His internal model is the linear bicycle model (1a)-(1e) at his speed, linearised about
straight driving (``z = [vy, r, e_psi, e_y]``, inputs ``delta`` and the road's curvature
kappa, which he sees), so ``e_y,pred(eta) = c Phi(eta) z + g(eta) delta + h(eta) kappa``
and the optimum is the least-squares ``delta = sum g (y - c Phi z - h kappa) / sum g^2``.
He steers the wheel to ``gain * i_s * delta`` (through his muscle lag), on the state he
perceived ``perception_delay`` ago (MacAdam's transport delay).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ...docfill import fill_doc
from ...models.bicycle import bicycle_rhs
from ...params import PreviewDriverParams, VehicleParams
from ...road import curvature_at
from ...state import X
from ..driver import FACTORY_PARAMS, arm_impedance
from .base import LibraryDriver, held_angle, record

__all__ = ["PreviewDriver", "build", "build_preview", "preview_model"]

_Z = (X.VY, X.R, X.EPSI, X.EY)


def preview_model(vehicle: VehicleParams, speed: float, horizon: float,
                  points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The driver's internal model over his preview window: ``e_y`` at ``eta_i`` is
    ``F[i] @ z + g[i] delta + h[i] kappa`` for a road-wheel angle ``delta`` [rad] held
    from now and ``z = [vy, r, e_psi, e_y]`` now.

    Parameters
    ----------
    vehicle : VehicleParams
        The car he knows.
    speed : float
        His speed [m/s].
    horizon : float
        Preview window T [s].
    points : int
        Samples of the window, at ``T / points`` to ``T``.

    Returns
    -------
    (F, g, h) : tuple of numpy.ndarray
        Shapes (points, 4), (points,), (points,).
    """
    xi0 = np.array([speed, 0.0, 0.0, 0.0, 0.0, 0.0])

    def f(xi, delta, kappa):
        return np.asarray(bicycle_rhs(xi, delta, kappa, vehicle), dtype=float)  # (1a)-(1f)

    eps = 1e-6
    A = np.zeros((4, 4))
    for j, idx in enumerate(_Z):
        d = np.zeros(6)
        d[idx] = eps
        A[:, j] = (f(xi0 + d, 0.0, 0.0) - f(xi0 - d, 0.0, 0.0))[list(_Z)] / (2 * eps)
    B = (f(xi0, eps, 0.0) - f(xi0, -eps, 0.0))[list(_Z)] / (2 * eps)
    E = (f(xi0, 0.0, eps) - f(xi0, 0.0, -eps))[list(_Z)] / (2 * eps)
    M = np.zeros((6, 6))
    M[:4, :4], M[:4, 4], M[:4, 5] = A, B, E
    F, g, h = np.zeros((points, 4)), np.zeros(points), np.zeros(points)
    for i in range(points):
        P = expm(M * horizon * (i + 1) / points)
        F[i], g[i], h[i] = P[3, :4], P[3, 4], P[3, 5]  # the e_y row
    return F, g, h


class PreviewDriver(LibraryDriver):
    """A MacAdam optimal-preview driver (see the module docstring).

    Parameters
    ----------
    params : PreviewDriverParams
        His record.
    manoeuvre, road, arm, theta0
        As :class:`~steerguard.sim.drivers.base.LibraryDriver`.
    vehicle : VehicleParams
        The car he knows (his internal model).
    ratio : float
        Steering ratio i_s [-].
    speed : float
        His speed [m/s].
    """

    params: PreviewDriverParams

    def __init__(self, params: PreviewDriverParams, manoeuvre, road, arm, theta0: float,
                 vehicle: VehicleParams, ratio: float, speed: float) -> None:
        self._F, self._g, self._h = preview_model(vehicle, speed, params.preview_time,
                                                  params.preview_points)
        self._eta = params.preview_time * np.arange(1, params.preview_points + 1) \
            / params.preview_points
        self._gg = float(self._g @ self._g)
        self.ratio = ratio
        super().__init__(params, manoeuvre, road, arm, theta0)

    def optimal_delta(self, t: float, xp: np.ndarray) -> float:
        """The road-wheel angle [rad] that best holds his model on his path over the
        window, from the perceived state ``xp`` at ``t`` [s].

        Parameters
        ----------
        t : float
            Time [s].
        xp : numpy.ndarray
            Perceived state.
        """
        z = xp[list(_Z)]
        if self.road.profile is None:
            y = np.array([self.path(t + e) for e in self._eta])
            free = self._F @ z + self._h * self.road.curvature
        else:  # his path along the road ahead, the curvature on the way to each point
            s, v = float(xp[X.S]), max(float(xp[X.VX]), 0.1)
            y = np.array([self.path(t + e, s + v * e) for e in self._eta])
            free = self._F @ z + self._h * curvature_at(self.road, s + 0.5 * v * self._eta)
        return float(self._g @ (y - free)) / self._gg

    def command(self, t: float, xp: np.ndarray, dt: float) -> float:
        """Wheel-angle command [rad]: ``gain * i_s`` times the optimal road-wheel angle."""
        return self.params.gain * self.ratio * self.optimal_delta(t, xp)


def build_preview(cls: type, rec: type, scenario, x0: np.ndarray,
                  tau_r0: float) -> PreviewDriver:
    """A driver of class ``cls`` (a :class:`PreviewDriver`) for ``scenario``, with its
    record of class ``rec``.

    Parameters
    ----------
    cls : type
        :class:`PreviewDriver` or a subclass.
    rec : type
        The record class of its keys.
    scenario : Scenario
        The scenario.
    x0 : numpy.ndarray
        The EV's initial state.
    tau_r0 : float
        Aligning torque at t = 0 [Nm].
    """
    sc = scenario
    arm = arm_impedance(sc.driver, sc.steering, sc.plant)
    return cls(record(sc, rec), sc.driver, sc.road, arm, held_angle(x0, tau_r0, arm),
               sc.vehicle, sc.steering.ratio, sc.ego_speed)


@fill_doc(factory=FACTORY_PARAMS)
def build(scenario, x0: np.ndarray, tau_r0: float, plant) -> PreviewDriver:
    """The preview driver of ``scenario`` (a :data:`~steerguard.sim.driver.DriverFactory`).

    Parameters
    ----------
    {factory}
    """
    return build_preview(PreviewDriver, PreviewDriverParams, scenario, x0, tau_r0)
