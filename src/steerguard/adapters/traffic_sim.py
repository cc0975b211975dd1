"""Target vehicles driven by Eclipse SUMO (extra ``sumo``: libsumo and eclipse-sumo).

:class:`SumoTraffic` has the interface of :class:`steerguard.sim.traffic.Traffic`
(``n``, ``lane``, ``ey``, ``s``, ``v``, ``reset()``, ``step(dt, ev_s, ev_ey, ev_v)``), so the
simulator runs with it unchanged: ``simulate(scenario, controller, traffic=sumo_traffic)``.
SUMO drives the TVs with its own IDM; the EV is a SUMO vehicle moved to the simulator's EV
at every step, so the TVs see it as a leader.

How the scenario maps onto SUMO (what was measured with libsumo 1.28 is in the README):

- **Network**: one edge with ``lanes_right + 1 + lanes_left`` lanes of ``lane_width``
  (SUMO lane index 0 is the rightmost, so our lane j is SUMO index ``j + lanes_right``),
  along an arc of the road's curvature, built by ``netconvert``. SUMO measures a position
  along an edge in one coordinate for all its lanes (every lane gets the edge's length);
  the edge's length is set to the arc length of our reference line (the EV's starting-lane
  centre), so a SUMO lane position is our ``s`` plus a constant offset in every lane.
- **Speeds on a curve**: a SUMO speed is then ds/dt, which in lane j is c_j = 1 / (1 -
  kappa e_y,j) times the speed along the lane, (1f). Each lane gets its own vType with the
  IDM scaled so that SUMO's IDM in ds/dt is ours in the speed along the lane: v_des and a
  times c, T divided by c, b times c^3 (d* keeps its value), the braking cap times c. On a
  straight road c = 1 and the vType is the IDM of docs/equations.md section 4 as it stands.
- **TVs**: IDM vType (``accel`` a, ``decel`` b, ``emergencyDecel`` b_max, ``tau`` T,
  ``minGap`` d0, ``delta`` mu, ``maxSpeed`` v_des, no speed deviation, no imperfection),
  lane changes off. SUMO positions are front bumpers; our s is the CoG of a centred car.
- **The EV**: the sublane model (``--lateral-resolution``) lets its body straddle two
  lanes, and a SUMO follower takes a leader whose body overlaps its own laterally. Our
  traffic makes the EV a TV's leader once the EV's body enters the TV's lane at all, so a
  TV is given the lane's full width in SUMO (its length and its gaps, all SUMO uses it for,
  are unchanged; collisions are judged on our side with the real width). The EV is moved
  laterally with ``changeSublane`` and longitudinally by its speed (``setSpeed`` with all
  speed checks off), each aimed at where our EV is at the next step, so that when SUMO
  plans the TVs' moves the EV is where ours is (to a few mm, see the README).
- A vehicle SUMO did not insert, or one that left the network, raises ``RuntimeError``.

libsumo holds one simulation per process: a :class:`SumoTraffic` starts it in
``reset()`` and stops it in ``close()``; starting a second one closes the first.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..docfill import fill_doc
from ..params import IDMParams, RoadParams, TargetSpec, VehicleParams, _check, _check_finite
from ..sim.traffic import TRAFFIC_PARAMS

__all__ = ["SumoOptions", "SumoTraffic", "sumo_traffic", "sumo_available", "netconvert_path",
           "sumo_traffic_factory", "register"]

_EDGE = "road"
_EV = "ev"
_active: SumoTraffic | None = None  # the one simulation libsumo holds in this process


@dataclass(frozen=True)
class SumoOptions:
    """Settings of the SUMO coupling."""

    lateral_resolution: float = 0.05
    """Sublane width of SUMO's sublane model [m]; the EV's body is seen in a lane once it
    covers part of a sublane there, so this bounds the lateral mismatch to ours."""
    margin: float = 100.0
    """Road kept before the rearmost and after the foremost vehicle's reach [m]."""
    tv_full_width: bool = True
    """Give each TV the lane's full width in SUMO so it reacts to the EV as soon as the EV's
    body enters its lane (our traffic's rule); False: the car's width (SUMO's rule: only
    once the bodies overlap laterally)."""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check(self, "lateral_resolution", 0.0 < self.lateral_resolution <= 1.0,
               "a sublane width in (0, 1] m")
        _check(self, "margin", self.margin >= 10.0, "at least 10 m")


def netconvert_path() -> str:
    """Path of ``netconvert`` from the ``eclipse-sumo`` package (or ``SUMO_HOME``, or the
    PATH). Raises ``RuntimeError`` naming the install line when it is missing."""
    cands = []
    try:
        import sumo  # the eclipse-sumo wheel

        cands.append(Path(sumo.SUMO_HOME) / "bin" / "netconvert")
    except ImportError:
        pass
    if os.environ.get("SUMO_HOME"):
        cands.append(Path(os.environ["SUMO_HOME"]) / "bin" / "netconvert")
    for c in cands:
        if c.is_file():
            return str(c)
    found = shutil.which("netconvert")
    if found:
        return found
    raise RuntimeError("SUMO's netconvert was not found: pip install 'steerguard[sumo]' "
                       "(eclipse-sumo), or set SUMO_HOME")


def sumo_available() -> str | None:
    """``None`` if libsumo and netconvert are there, else why not (one line)."""
    try:
        import libsumo  # noqa: F401
    except ImportError as e:
        return f"libsumo is not installed ({e}); pip install 'steerguard[sumo]'"
    try:
        netconvert_path()
    except RuntimeError as e:
        return str(e)
    return None


def _libsumo():
    try:
        import libsumo
    except ImportError as e:
        raise RuntimeError(f"SUMO traffic needs libsumo: pip install 'steerguard[sumo]' "
                           f"({e})") from None
    return libsumo


@fill_doc(traffic=TRAFFIC_PARAMS)
class SumoTraffic:
    """TVs driven by SUMO's IDM, with the EV mirrored into SUMO at every step.

    Parameters
    ----------
    {traffic}
    dt : float
        The simulator's fine step, SUMO's step length [s].
    duration : float
        How long it will run [s] (sizes the road).
    ev_speed : float
        The EV's speed [m/s] (sizes the road; the EV's actual speed is set each step).
    options : SumoOptions, optional
        Sublane width [m], road margin [m], TV widths.
    workdir : str or Path, optional
        Folder for the network and route files; ``None``: a temporary one, removed by
        :meth:`close`.

    Raises
    ------
    ValueError
        For a road profile (the SUMO network is built of constant lanes). For a TV that does
        not react to the EV (``reacts = false``): every SUMO vehicle
        brakes for a leader in its way, so that cannot be expressed.
    RuntimeError
        When libsumo or netconvert is missing, or netconvert fails.
    """

    def __init__(self, targets: tuple[TargetSpec, ...], road: RoadParams,
                 vehicle: VehicleParams, idm: IDMParams, ev_s0: float = 0.0, *,
                 dt: float, duration: float, ev_speed: float,
                 options: SumoOptions = SumoOptions(), workdir: str | Path | None = None
                 ) -> None:
        if road.profile is not None:
            raise ValueError("road.profile: SUMO traffic runs on a road of constant curvature "
                             "and lane width (use our own traffic)")
        for i, t in enumerate(targets):
            if not t.reacts:
                raise ValueError(f"targets.{i}.reacts = false: SUMO traffic cannot express a "
                                 "TV that ignores the EV (use our own traffic)")
        self._traci = _libsumo()
        self.specs = tuple(targets)
        self.road, self.vehicle, self.idm, self.options = road, vehicle, idm, options
        self.dt = float(dt)
        self.lane = np.array([t.lane for t in self.specs], dtype=int)
        self.ey = self.lane * road.lane_width
        # ds/dt per unit speed along lane j, (1f) at e_psi = 0.
        self._c = 1.0 / (1.0 - road.curvature * self.ey)
        self._s0 = np.array([ev_s0 + t.gap for t in self.specs], dtype=float)
        self._v0 = np.array([t.speed for t in self.specs], dtype=float)
        self._ev_s0, self._ev_v0 = float(ev_s0), float(ev_speed)
        vmax = max([ev_speed, *self._v0, *(t.v_des for t in self.specs)])
        lo = min([ev_s0, *self._s0]) - vehicle.length - options.margin
        hi = max([ev_s0, *self._s0]) + vmax * 1.05 * duration / (
            1.0 - abs(road.curvature) * (road.lanes_left + road.lanes_right + 1)
            * road.lane_width) + options.margin
        self._offset = -lo  # SUMO edge position of s = 0 (for the CoG)
        self._length = hi - lo
        self._own_dir = workdir is None
        self._dir = Path(tempfile.mkdtemp(prefix="steerguard-sumo-") if workdir is None
                         else workdir)
        self._dir.mkdir(parents=True, exist_ok=True)
        self._net = self._dir / "road.net.xml"
        self._routes = self._dir / "vehicles.rou.xml"
        self._write_network()
        self._write_routes()
        self._running = False
        self._ids = [f"tv{i}" for i in range(self.n)]
        self.reset()

    # --- the Traffic interface -------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of TVs."""
        return len(self.specs)

    def reset(self) -> None:
        """(Re)start SUMO with every vehicle at its initial position and speed."""
        global _active
        if _active is not None:
            _active.close(keep_files=True)
        tr = self._traci
        tr.start(["sumo", "-n", str(self._net), "-r", str(self._routes),
                  "--step-length", repr(self.dt),
                  "--lateral-resolution", repr(self.options.lateral_resolution),
                  "--collision.action", "none", "--collision.check-junctions", "false",
                  "--time-to-teleport", "-1", "--no-step-log", "true",
                  "--no-warnings", "true", "--begin", "0", "--seed", "0"])
        self._running = True
        _active = self
        # Every vehicle departs at t = 0 without insertion checks; SUMO inserts them at the
        # end of its first step, before moving them.
        tr.simulationStep()
        present = set(tr.vehicle.getIDList())
        missing = [v for v in [_EV, *self._ids] if v not in present]
        if missing:
            self.close()
            raise RuntimeError(f"SUMO did not insert {', '.join(missing)} at t = 0")
        tr.vehicle.setSpeedMode(_EV, 0)  # SUMO must not brake or limit our EV
        tr.vehicle.setLaneChangeMode(_EV, 0)  # lateral moves only on our request
        for v in self._ids:
            tr.vehicle.setLaneChangeMode(v, 0)
        self._ev_p = self._ev_edge_pos()
        self._ev_lat = self._ev_lateral()
        self._last_ey: float | None = None
        self._read()

    def step(self, dt: float, ev_s: float, ev_ey: float, ev_v: float) -> None:
        """Advance SUMO by one step of ``dt`` [s] (its step length) with the EV at arc
        length ``ev_s`` [m], lateral offset ``ev_ey`` [m] and speed along the road
        ``ev_v`` [m/s].

        Parameters
        ----------
        dt : float
            Time step [s]; must equal SUMO's step length ``self.dt``.
        ev_s : float
            EV arc length along the starting-lane centre line [m].
        ev_ey : float
            EV lateral offset from that line [m], positive to the left.
        ev_v : float
            EV speed along the road [m/s].
        """
        if abs(dt - self.dt) > 1e-12:
            raise ValueError(f"dt = {dt} s: SUMO runs at its step length {self.dt} s")
        if not self._running:
            raise RuntimeError("the SUMO simulation is closed; call reset()")
        tr = self._traci
        sdot = ev_v / (1.0 - self.road.curvature * ev_ey)  # (1f) at e_psi = 0
        # SUMO moves the EV after it has planned the TVs' moves from where the EV is now;
        # aim the EV at where ours will be at the next step (constant ds/dt and lateral rate
        # over one step), from where SUMO has it, so the mismatch does not accumulate.
        p_next = ev_s + self._offset + 0.5 * self.vehicle.length + dt * sdot
        tr.vehicle.setSpeed(_EV, max(0.0, (p_next - self._ev_p) / dt))
        ey_next = ev_ey if self._last_ey is None else 2.0 * ev_ey - self._last_ey
        self._last_ey = ev_ey
        tr.vehicle.changeSublane(_EV, ey_next - self._ev_lateral())
        tr.simulationStep()
        present = set(tr.vehicle.getIDList())
        gone = [v for v in [_EV, *self._ids] if v not in present]
        if gone:
            raise RuntimeError(f"{', '.join(gone)} left the SUMO network at t = "
                               f"{tr.simulation.getTime():.2f} s (road too short?)")
        self._ev_p = self._ev_edge_pos()
        self._read()

    def close(self, keep_files: bool = False) -> None:
        """Stop the SUMO simulation (``s`` and ``v`` stay readable) and, unless
        ``keep_files``, remove a temporary work folder.

        Parameters
        ----------
        keep_files : bool, optional
            Keep the temporary network and route files (used when a restart follows).
        """
        global _active
        if self._running:
            try:
                self._traci.close()
            finally:
                self._running = False
                if _active is self:
                    _active = None
        if self._own_dir and not keep_files and self._dir.exists():
            shutil.rmtree(self._dir, ignore_errors=True)

    def __del__(self) -> None:  # a simulation left running would block the next one
        try:
            self.close()
        except Exception:
            pass

    # --- what the EV is in SUMO ------------------------------------------------------

    @property
    def ev_state(self) -> tuple[float, float]:
        """The EV's arc length [m] and lateral offset [m] in SUMO now."""
        return (self._ev_p - self._offset - 0.5 * self.vehicle.length, self._ev_lateral())

    def _ev_edge_pos(self) -> float:
        return float(self._traci.vehicle.getLanePosition(_EV))

    def _ev_lateral(self) -> float:
        tr = self._traci
        j = tr.vehicle.getLaneIndex(_EV) - self.road.lanes_right
        return j * self.road.lane_width + float(tr.vehicle.getLateralLanePosition(_EV))

    def _read(self) -> None:
        tr = self._traci
        p = np.array([tr.vehicle.getLanePosition(v) for v in self._ids], dtype=float)
        vs = np.array([tr.vehicle.getSpeed(v) for v in self._ids], dtype=float)
        self.s = p - 0.5 * self.vehicle.length - self._offset
        self.v = vs / self._c

    # --- files -------------------------------------------------------------------------

    def _write_network(self) -> None:
        rd = self.road
        nl = rd.lanes_right + 1 + rd.lanes_left
        e_left = (rd.lanes_left + 0.5) * rd.lane_width  # the edge's geometry: its left border
        k = rd.curvature
        lo = -self._offset
        n_pts = 2 if k == 0.0 else max(2, int(self._length / 10.0) + 1)
        pts = []
        for i in range(n_pts):
            s = lo + self._length * i / (n_pts - 1)
            if k == 0.0:
                x, y = s, e_left
            else:  # offset e from the reference arc about the centre (0, 1/k)
                r = 1.0 / k - e_left
                x, y = r * math.sin(k * s), 1.0 / k - r * math.cos(k * s)
            pts.append((x, y))
        (self._dir / "road.nod.xml").write_text(
            "<nodes>\n"
            f'  <node id="start" x="{pts[0][0]:.4f}" y="{pts[0][1]:.4f}"/>\n'
            f'  <node id="end" x="{pts[-1][0]:.4f}" y="{pts[-1][1]:.4f}"/>\n'
            "</nodes>\n")
        shape = " ".join(f"{x:.4f},{y:.4f}" for x, y in pts)
        (self._dir / "road.edg.xml").write_text(
            "<edges>\n"
            f'  <edge id="{_EDGE}" from="start" to="end" numLanes="{nl}" speed="100" '
            f'width="{rd.lane_width!r}" length="{self._length:.4f}" '
            f'shape="{shape}"/>\n'
            "</edges>\n")
        cmd = [netconvert_path(), "-n", str(self._dir / "road.nod.xml"),
               "-e", str(self._dir / "road.edg.xml"), "-o", str(self._net),
               "--no-turnarounds", "true", "--no-warnings", "true"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0 or not self._net.exists():
            raise RuntimeError(f"netconvert failed ({r.returncode}): "
                               f"{(r.stderr or r.stdout).strip()[:500]}")

    def _write_routes(self) -> None:
        rd, vp, p = self.road, self.vehicle, self.idm
        tv_w = rd.lane_width if self.options.tv_full_width else vp.width
        L = vp.length
        lines = ["<routes>"]
        for i, t in enumerate(self.specs):
            c = float(self._c[i])
            # SUMO's IDM on ds/dt = c v equals ours on v with these (module docstring);
            # maxSpeed is SUMO's v_des; stepping = dt: one IDM evaluation per step, as ours.
            lines.append(
                f'  <vType id="tv{i}" carFollowModel="IDM" accel="{c * p.a!r}" '
                f'decel="{c ** 3 * p.b!r}" emergencyDecel="{c * p.b_max!r}" '
                f'apparentDecel="{c * p.b_max!r}" tau="{p.T / c!r}" minGap="{p.d0!r}" '
                f'delta="{p.delta!r}" stepping="{self.dt!r}" maxSpeed="{c * t.v_des!r}" '
                f'length="{L!r}" width="{tv_w!r}" speedFactor="1" speedDev="0" sigma="0" '
                'latAlignment="center" laneChangeModel="SL2015" lcStrategic="-1" '
                'lcCooperative="0" lcSpeedGain="0" lcKeepRight="0"/>')
        lines.append(
            f'  <vType id="ev" length="{L!r}" width="{vp.width!r}" maxSpeed="1000" '
            'speedFactor="1" speedDev="0" sigma="0" minGap="0" latAlignment="center" '
            'laneChangeModel="SL2015" maxSpeedLat="20" lcAccelLat="1000" '
            'lcStrategic="-1" lcCooperative="0" lcSpeedGain="0" lcKeepRight="0" '
            'lcSublane="0"/>')
        lines.append(f'  <route id="r" edges="{_EDGE}"/>')
        # Positions are front bumpers: CoG + L/2 for our centred cars.
        vehicles = [(_EV, "ev", rd.lanes_right, self._ev_s0, self._ev_v0)]
        vehicles += [(f"tv{i}", f"tv{i}", t.lane + rd.lanes_right, float(self._s0[i]),
                      float(self._c[i] * t.speed)) for i, t in enumerate(self.specs)]
        for vid, vtype, lane_index, s, speed in vehicles:
            lines.append(
                f'  <vehicle id="{vid}" type="{vtype}" route="r" depart="0" '
                f'departLane="{lane_index}" departPos="{s + self._offset + 0.5 * L:.6f}" '
                f'departSpeed="{speed!r}" departPosLat="0" insertionChecks="none"/>')
        lines.append("</routes>")
        self._routes.write_text("\n".join(lines) + "\n")


def register() -> None:
    """Make "sumo" a traffic model of :mod:`steerguard.experiment` (``run_scenario(...,
    traffic="sumo")``, ``--traffic sumo``). Explicit: importing this module registers
    nothing, and libsumo is imported only when a run uses it."""
    from ..experiment import register_traffic_model

    register_traffic_model("sumo", sumo_traffic_factory)


def sumo_traffic_factory():
    """:func:`sumo_traffic`, once SUMO is known to be there; ``RuntimeError`` naming what
    is missing otherwise (the loader of the traffic model "sumo")."""
    why = sumo_available()
    if why is not None:
        raise RuntimeError(f"SUMO traffic is not available: {why}")
    return sumo_traffic


def sumo_traffic(scenario, ev_s0: float, options: SumoOptions = SumoOptions()) -> SumoTraffic:
    """Traffic factory for :func:`steerguard.sim.loop.simulate`: the scenario's TVs in
    SUMO.

    Parameters
    ----------
    scenario : Scenario
        Its targets, road, vehicle, IDM, fine step ``plant.dt`` [s], ``duration`` [s] and
        ``ego_speed`` [m/s] are used.
    ev_s0 : float
        The EV's arc length at t = 0 [m].
    options : SumoOptions, optional
        Settings of the SUMO coupling.

    Returns
    -------
    SumoTraffic
    """
    return SumoTraffic(scenario.targets, scenario.road, scenario.vehicle, scenario.idm,
                       ev_s0, dt=scenario.plant.dt, duration=scenario.duration,
                       ev_speed=scenario.ego_speed, options=options)
