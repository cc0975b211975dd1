"""The two-point visual steering model (Salvucci and Gray 2004, "A two-point visual
control model of steering", Perception 33): the driver looks at a *near point* a fixed
distance ahead on his target path and a *far point* a fixed time ahead, and steers with

    theta' = k_far theta_far' + k_near theta_near' + k_I theta_near

on the visual angles ``theta_near``, ``theta_far`` of the two points from his heading
(their rates keep his heading toward the road ahead, the integral term brings him to the
path). The angle of a point at distance D ahead on the target path ``y(t + D / v)``, on a
road of curvature kappa, from a car at ``e_y`` with heading error ``e_psi``::

    theta = atan((y - e_y + kappa D^2 / 2) / D) - e_psi

(the lane centre at distance D bends away from the tangent by kappa D^2 / 2). The
gains are in wheel radians per visual radian (Salvucci and Gray's are for their
simulator's steering; docs/drivers.md says where ours come from).
"""

from __future__ import annotations

import math

import numpy as np

from ...docfill import fill_doc
from ...params import TwoPointDriverParams
from ...road import curvature_at
from ...state import X
from ..driver import FACTORY_PARAMS, arm_impedance
from .base import LibraryDriver, held_angle, record

__all__ = ["TwoPointDriver", "build"]


class TwoPointDriver(LibraryDriver):
    """A two-point visual driver (see the module docstring); parameters as
    :class:`~steerguard.sim.drivers.base.LibraryDriver` with a
    :class:`~steerguard.params.TwoPointDriverParams` record."""

    params: TwoPointDriverParams

    def reset(self) -> None:
        """Back to the start of a run."""
        super().reset()
        self._cmd = self.theta0
        self._angles: tuple[float, float] | None = None

    def angle(self, xp: np.ndarray, t: float, distance: float) -> float:
        """Visual angle [rad] of the target path's point ``distance`` [m] ahead, seen from
        the perceived state ``xp`` at time ``t`` [s].

        Parameters
        ----------
        xp : numpy.ndarray
            Perceived state.
        t : float
            Time [s].
        distance : float
            Look-ahead distance [m].
        """
        ey, epsi = self.lateral(xp)
        v = max(float(xp[X.VX]), 0.1)
        if self.road.profile is None:
            lateral = (self.path(t + distance / v) - ey
                       + 0.5 * self.road.curvature * distance**2)
        else:  # the point ahead on the road: its lane centre, the curvature on the way
            s = float(xp[X.S])
            lateral = (self.path(t + distance / v, s + distance) - ey
                       + 0.5 * curvature_at(self.road, s + 0.5 * distance) * distance**2)
        return math.atan2(lateral, distance) - epsi

    def command(self, t: float, xp: np.ndarray, dt: float) -> float:
        """Wheel-angle command [rad]: the two-point law integrated over ``dt`` [s]."""
        p = self.params
        far = max(float(xp[X.VX]), 0.1) * p.far_time
        a_near, a_far = self.angle(xp, t, p.near_point), self.angle(xp, t, far)
        if self._angles is not None:
            n0, f0 = self._angles
            self._cmd += p.k_far * (a_far - f0) + p.k_near * (a_near - n0) \
                + p.k_integral * a_near * dt
        self._angles = (a_near, a_far)
        return self._cmd


@fill_doc(factory=FACTORY_PARAMS)
def build(scenario, x0: np.ndarray, tau_r0: float, plant) -> TwoPointDriver:
    """The two-point driver of ``scenario`` (a :data:`~steerguard.sim.driver.DriverFactory`).

    Parameters
    ----------
    {factory}
    """
    rec = record(scenario, TwoPointDriverParams)
    arm = arm_impedance(scenario.driver, scenario.steering, scenario.plant)
    return TwoPointDriver(rec, scenario.driver, scenario.road, arm,
                          held_angle(x0, tau_r0, arm))
