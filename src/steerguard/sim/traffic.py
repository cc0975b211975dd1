"""Target vehicles (TVs) driven by the IDM (docs/equations.md section 4) on a road with
lanes to both sides, numbered relative to the EV's starting lane (docs/equations.md
section 9).

Each TV drives at its lane centre (e_y = lane * lane_width, or the centre of its lane at
its s on a road profile) and follows the IDM behind its preceding vehicle in its lane. The
EV becomes a reacting TV's preceding vehicle once the EV's body enters that TV's lane
ahead of it. Positions ``s`` are arc lengths along the EV's starting-lane centre line, like
the EV's own ``s``; on a curved road a TV in lane j covers that line at v / (1 - kappa e_y)
(the factor of (1f)), with kappa and e_y at its own s on a road profile. Every TV has the
EV's size (``length``, ``width`` per TV).
"""

from __future__ import annotations

import numpy as np

from ..docfill import fill_doc
from ..models.idm import idm_accel, preceding
from ..params import IDMParams, RoadParams, TargetSpec, VehicleParams
from ..road import body_lanes, curvature_at, lane_centre

__all__ = ["TargetSpec", "Traffic", "TRAFFIC_PARAMS"]

TRAFFIC_PARAMS = """targets : tuple of TargetSpec
    The TVs at t = 0 (gap to the EV [m], speed [m/s], lane, IDM desired speed [m/s]).
road : RoadParams
    Lanes (width [m], counts) and curvature [1/m].
vehicle : VehicleParams
    Car size (every car's; length [m] for the IDM gaps).
idm : IDMParams
    IDM parameters of the TVs.
ev_s0 : float, optional
    The EV's arc length at t = 0 [m]."""
"""The constructor parameters every traffic model shares (numpydoc entries)."""


@fill_doc(traffic=TRAFFIC_PARAMS)
class Traffic:
    """All TVs, stepped at the fine step by semi-implicit Euler.

    Parameters
    ----------
    {traffic}
    """

    def __init__(self, targets: tuple[TargetSpec, ...], road: RoadParams,
                 vehicle: VehicleParams, idm: IDMParams, ev_s0: float = 0.0) -> None:
        self.specs = tuple(targets)
        self.road, self.vehicle, self.idm = road, vehicle, idm
        n = len(self.specs)
        self.lane = np.array([t.lane for t in self.specs], dtype=int)
        """Lane of each TV's CoG, relative to the EV's starting lane [-]."""
        self.length = np.full(n, vehicle.length)
        """Length of each TV [m]."""
        self.width = np.full(n, vehicle.width)
        """Width of each TV [m]."""
        self.ey = self.lane * road.lane_width
        """Lateral offset of each TV's CoG from the reference line [m]."""
        self.v_des = np.array([t.v_des for t in self.specs], dtype=float)
        self.reacts = np.array([t.reacts for t in self.specs], dtype=bool)
        # ds/dt of the reference line per unit speed, (1f) at e_psi = 0.
        self._sfac = 1.0 / (1.0 - road.curvature * self.ey) if n else np.zeros(0)
        self._lanes = [(int(ln), np.flatnonzero(self.lane == ln)) for ln in np.unique(self.lane)]
        self._s0 = np.array([ev_s0 + t.gap for t in self.specs], dtype=float)
        self._v0 = np.array([t.speed for t in self.specs], dtype=float)
        self.reset()

    @property
    def n(self) -> int:
        """Number of TVs."""
        return len(self.specs)

    def reset(self) -> None:
        """Back to the initial positions and speeds."""
        self.s = self._s0.copy()
        self.v = self._v0.copy()
        if self.road.profile is not None:
            self._follow_profile()

    def _follow_profile(self) -> None:
        """Each TV at its lane's centre at its s; the (1f) factor there."""
        road = self.road
        self.ey = np.array([lane_centre(road, int(j), float(s))
                            for j, s in zip(self.lane, self.s, strict=True)])
        self._sfac = 1.0 / (1.0 - curvature_at(road, self.s) * self.ey)

    def accelerations(self, ev_s: float, ev_ey: float, ev_v: float) -> np.ndarray:
        """IDM acceleration of every TV [m/s^2] given the EV's arc length [m], lateral
        offset [m] and speed along the road [m/s].

        Parameters
        ----------
        ev_s : float
            EV arc length along the starting-lane centre line [m].
        ev_ey : float
            EV lateral offset from that line [m], positive to the left; decides which
            lanes its body occupies.
        ev_v : float
            EV speed along the road [m/s], the leader speed of a TV that reacts to it.

        Returns
        -------
        ndarray
            Acceleration of each TV [m/s^2], shape ``(n,)``.
        """
        n = self.n
        gap = np.full(n, np.inf)
        v_lead = self.v.copy()
        ev_lanes = body_lanes(self.road, self.vehicle, ev_ey, ev_s)
        for lane, idx in self._lanes:
            s, v = self.s[idx], self.v[idx]
            if len(idx) == 1 and lane not in ev_lanes:
                continue  # alone in its lane: free road
            lead, g = preceding(s, self.vehicle.length)
            for k, j in enumerate(idx):
                if lead[k] >= 0:
                    gap[j], v_lead[j] = g[k], v[lead[k]]
            if lane in ev_lanes:
                # The EV's body is in this lane: it leads a reacting TV behind it, if it is
                # closer than that TV's current leader.
                g_ev = ev_s - s - self.vehicle.length
                closer = self.reacts[idx] & (ev_s > s) & (g_ev < gap[idx])
                j = idx[closer]
                gap[j] = g_ev[closer]
                v_lead[j] = ev_v
        return idm_accel(self.v, self.v_des, gap, v_lead, self.idm)  # (8a), capped at b_max

    def step(self, dt: float, ev_s: float, ev_ey: float, ev_v: float) -> None:
        """Advance all TVs by ``dt`` [s] (see :meth:`accelerations` for the EV's data).

        Parameters
        ----------
        dt : float
            Time step [s].
        ev_s : float
            EV arc length [m].
        ev_ey : float
            EV lateral offset [m], positive to the left.
        ev_v : float
            EV speed along the road [m/s].
        """
        if self.n == 0:
            return
        a = self.accelerations(ev_s, ev_ey, ev_v)
        self.v = np.maximum(self.v + dt * a, 0.0)
        self.s = self.s + dt * self.v * self._sfac
        if self.road.profile is not None:
            self._follow_profile()
