"""Recorded traffic replayed along the road: the vehicles of a scene (``[replay]``, e.g. a
CommonRoad recording imported by :mod:`steerguard.adapters.commonroad`) at their recorded
arc length s, lateral position e_y, speed along the road and heading, each with its own
length and width.

Between two samples a vehicle's state is interpolated linearly in time. Before its first
sample and after its last one (a recording shorter than the run, or a vehicle that enters
or leaves the scene) it keeps its first or last lateral position and speed, its s moving
at that speed: the recording's own vehicles go on as they were going. A static obstacle
stands at its one sample.

Reactive mode (``[replay] reactive = true``): when the EV's body enters a lane (a lane its
body did not touch at the previous step; at the first step, the lanes it starts in), every
replayed vehicle of that lane behind the EV leaves the recording and is driven from its
state there by the IDM (8): it keeps its lateral position, its desired speed is its speed
then, and its leader is the nearest vehicle ahead in its lane or the EV, bumper to bumper.
It advances along the reference line at v / (1 - kappa e_y), the factor of (1f) at
e_psi = 0.
"""

from __future__ import annotations

import numpy as np

from ..models.idm import idm_accel
from ..params import IDMParams, ReplayParams, RoadParams, VehicleParams
from ..road import body_lanes, curvature_at, lane_of

__all__ = ["ReplayTraffic"]


class ReplayTraffic:
    """The recorded vehicles of a scene, replayed (the interface of
    :class:`~steerguard.sim.traffic.Traffic`).

    Parameters
    ----------
    replay : ReplayParams
        The recorded vehicles (times [s], s [m], e_y [m], speeds [m/s], sizes [m]) and
        whether the replay is reactive.
    road : RoadParams
        The road: lanes along s (lane membership) and curvature [1/m].
    vehicle : VehicleParams
        The EV's size (its body's lanes, its length in an IDM gap) [m].
    idm : IDMParams
        IDM parameters of the vehicles in reactive mode.
    ev_s0 : float, optional
        The EV's arc length at t = 0 [m]; the recorded s are from the EV's start, so this
        shifts them.
    """

    def __init__(self, replay: ReplayParams, road: RoadParams, vehicle: VehicleParams,
                 idm: IDMParams, ev_s0: float = 0.0) -> None:
        self.replay, self.road, self.vehicle, self.idm = replay, road, vehicle, idm
        vs = replay.vehicles
        self.ids = np.array([v.id for v in vs], dtype=int)
        """The vehicles' ids in their source [-]."""
        self.length = np.array([v.length for v in vs], dtype=float)
        """Body lengths [m]."""
        self.width = np.array([v.width for v in vs], dtype=float)
        """Body widths [m]."""
        self.static = np.array([v.static for v in vs], dtype=bool)
        """Which are static obstacles [-]."""
        # One time axis for all: the union of the sample times; every vehicle's s, e_y, v
        # and heading filled in at each (extrapolated outside its own samples).
        T = np.unique(np.concatenate([np.asarray(v.t, dtype=float) for v in vs])) if vs \
            else np.zeros(1)
        self._T = T
        n = len(vs)
        S, EY, V, H = (np.zeros((len(T), n)) for _ in range(4))
        for i, v in enumerate(vs):
            t = np.asarray(v.t, dtype=float)
            s, ey, sp = (np.asarray(a, dtype=float) for a in (v.s, v.ey, v.v))
            h = np.asarray(v.heading, dtype=float) if v.heading else np.zeros(len(t))
            S[:, i] = np.interp(T, t, s)
            before, after = T < t[0], T > t[-1]
            S[before, i] = s[0] + sp[0] * (T[before] - t[0])
            S[after, i] = s[-1] + sp[-1] * (T[after] - t[-1])
            EY[:, i] = np.interp(T, t, ey)
            V[:, i] = np.interp(T, t, sp)
            H[:, i] = np.interp(T, t, h)
        # One array (time, quantity, vehicle): a step interpolates all four at once.
        self._X = np.stack([S + ev_s0, EY, V, H], axis=1)
        self._moves = np.where(self.static, 0.0, 1.0)
        self.reset()

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return len(self.ids)

    def reset(self) -> None:
        """Back to t = 0: every vehicle on its recording."""
        self._k = 0
        self._t = 0.0
        self.idm_driven = np.zeros(self.n, dtype=bool)
        """Which vehicles have left the recording for the IDM (reactive mode) [-]."""
        self._v_des = np.zeros(self.n)
        self._ev_lanes: set[int] = set()  # the EV enters its starting lanes at t = 0
        self._set_recorded()

    def _set_recorded(self) -> None:
        """s, e_y, v, heading of the vehicles still on their recording, at ``self._t``."""
        T, t = self._T, self._t
        if len(T) == 1:
            j, w, dt_out = 0, 0.0, t - T[0]
        elif t >= T[-1]:
            j, w, dt_out = len(T) - 2, 1.0, t - T[-1]
        elif t <= T[0]:
            j, w, dt_out = 0, 0.0, t - T[0]
        else:
            j = int(np.searchsorted(T, t, side="right")) - 1
            w, dt_out = (t - T[j]) / (T[j + 1] - T[j]), 0.0
        k = min(j + 1, len(T) - 1)
        x = self._X[j].copy() if w == 0.0 else (1.0 - w) * self._X[j] + w * self._X[k]
        s, ey, v, h = x[0], x[1], x[2], x[3]
        if dt_out:
            s = s + self._moves * v * dt_out  # beyond the time axis: at its speed
        if self.idm_driven.any():
            keep = self.idm_driven
            s, ey, v, h = s.copy(), ey.copy(), v.copy(), h.copy()
            s[keep], ey[keep], v[keep], h[keep] = (self.s[keep], self.ey[keep], self.v[keep],
                                                   0.0)
        self.s, self.ey, self.v, self.heading = s, ey, v, h
        self._lane: np.ndarray | None = None

    @property
    def lane(self) -> np.ndarray:
        """Lane of each vehicle's centre now [-] (``road.lane_of`` at its s)."""
        if self._lane is None:
            self._lane = np.array([lane_of(self.road, float(e), float(s))
                                   for e, s in zip(self.ey, self.s, strict=True)], dtype=int)
        return self._lane

    def seek(self, k: int, dt: float) -> None:
        """Every vehicle where :meth:`step` puts it after ``k`` steps of ``dt`` [s] from
        :meth:`reset`, in the non-reactive replay (a function of time alone).

        Parameters
        ----------
        k : int
            Steps from t = 0 [-].
        dt : float
            Time step [s].
        """
        if self.replay.reactive:
            raise ValueError("ReplayTraffic.seek: a reactive replay depends on the EV")
        self._k = int(k)
        self._t = self._k * dt
        self._set_recorded()

    def trajectory(self, K: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s [m], e_y [m] and speed [m/s] of every vehicle at steps 0..K of ``dt`` [s]
        (rows, one column per vehicle): what :meth:`step` gives in the non-reactive replay,
        the same operations on every step at once.

        Parameters
        ----------
        K : int
            Steps [-].
        dt : float
            Time step [s].
        """
        if self.replay.reactive:
            raise ValueError("ReplayTraffic.trajectory: a reactive replay depends on the EV")
        T, X = self._T, self._X
        t = np.arange(K + 1) * dt
        if self.n == 0:
            empty = np.zeros((K + 1, 0))
            return empty, empty.copy(), empty.copy()
        if len(T) == 1:
            j = np.zeros(K + 1, dtype=int)
            w, dt_out = np.zeros(K + 1), t - T[0]
        else:
            last, first = t >= T[-1], t <= T[0]
            inside = ~(last | first)
            j = np.searchsorted(T, t, side="right") - 1
            j[last], j[first] = len(T) - 2, 0
            w, dt_out = np.zeros(K + 1), np.zeros(K + 1)
            w[last], dt_out[last] = 1.0, t[last] - T[-1]
            dt_out[first] = t[first] - T[0]
            ji = j[inside]
            w[inside] = (t[inside] - T[ji]) / (T[ji + 1] - T[ji])
        kk = np.minimum(j + 1, len(T) - 1)
        wc = w[:, None, None]
        x = np.where(wc == 0.0, X[j], (1.0 - wc) * X[j] + wc * X[kk])
        s, ey, v = x[:, 0], x[:, 1], x[:, 2]
        out = dt_out != 0.0
        s = np.where(out[:, None], s + self._moves * v * dt_out[:, None], s)
        return s, ey, v

    def step(self, dt: float, ev_s: float, ev_ey: float, ev_v: float) -> None:
        """Advance every vehicle by ``dt`` [s]: the recorded ones along their recording, in
        reactive mode those behind the EV in a lane its body enters by the IDM.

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
        if self.replay.reactive:
            self._react(ev_s, ev_ey)
        s_idm, v_idm = self.s, self.v
        driven = self.idm_driven
        if driven.any():
            s_idm, v_idm = self._idm_step(dt, ev_s, ev_ey, ev_v)
        self._k += 1
        self._t = self._k * dt
        self._set_recorded()
        if driven.any():
            self.s = np.where(driven, s_idm, self.s)
            self.v = np.where(driven, v_idm, self.v)

    def _react(self, ev_s: float, ev_ey: float) -> None:
        """Hand the vehicles behind the EV in a lane its body enters now to the IDM."""
        lanes = body_lanes(self.road, self.vehicle, ev_ey, ev_s)
        entered = lanes - self._ev_lanes
        self._ev_lanes = lanes
        if not entered:
            return
        take = (~self.idm_driven & ~self.static & (self.s < ev_s)
                & np.isin(self.lane, sorted(entered)))
        if take.any():
            self.idm_driven |= take
            self._v_des[take] = np.maximum(self.v[take], 0.1)

    def _idm_step(self, dt: float, ev_s: float, ev_ey: float, ev_v: float):
        """(s, v) after ``dt`` [s] of the IDM-driven vehicles (semi-implicit Euler)."""
        lane, s, v, L = self.lane, self.s, self.v, self.length
        ev_lanes = body_lanes(self.road, self.vehicle, ev_ey, ev_s)
        idx = np.flatnonzero(self.idm_driven)
        gap = np.full(idx.size, np.inf)
        v_lead = v[idx].copy()
        for m, i in enumerate(idx):
            ahead = (lane == lane[i]) & (s > s[i])
            if ahead.any():
                g = s[ahead] - s[i] - 0.5 * (L[ahead] + L[i])
                j = int(np.argmin(g))
                gap[m], v_lead[m] = g[j], v[ahead][j]
            if lane[i] in ev_lanes and ev_s > s[i]:
                g_ev = ev_s - s[i] - 0.5 * (self.vehicle.length + L[i])
                if g_ev < gap[m]:
                    gap[m], v_lead[m] = g_ev, ev_v
        a = idm_accel(v[idx], self._v_des[idx], gap, v_lead, self.idm)  # (8a)
        s_new, v_new = s.copy(), v.copy()
        v_new[idx] = np.maximum(v[idx] + dt * a, 0.0)
        kappa = np.array([curvature_at(self.road, float(x)) for x in s[idx]])
        s_new[idx] = s[idx] + dt * v_new[idx] / (1.0 - kappa * self.ey[idx])  # (1f)
        return s_new, v_new
