"""The compiled closed loop: the fine steps of one hold interval in one C call.

Today's loop (:mod:`steerguard.sim.loop` with :class:`~steerguard.sim.world.World`) crosses
from Python into the plant, the driver, the EPS's safety monitor and the traffic at every
fine step (100 times per simulated second). Here the EPS (the safety monitor of
``control/csrc/sg_controller.c``, the C twin of
:class:`~steerguard.control.guard.SafetyMonitor`, then the motor gain), the paper's
driver (:class:`~steerguard.sim.driver.Driver`), the plant's RK4 step (the CasADi
``Function`` of :class:`~steerguard.sim.plant.Plant`, code-generated) and the IDM traffic
(:class:`~steerguard.sim.traffic.Traffic`) run in C over every interval between two
solves; Python is left with what must be Python: the controller's ``observe`` (batched
after each interval, in the same order as today's), its ``step``, the sensors' sample at
each solve and the log.

The road's curvature is an input of every fine step of the compiled function (the road's
constant curvature at every step), not a constant of the code. On a road profile
(``[road.profile]``) the C reads the profile along the EV's s as :mod:`steerguard.road` does
(curvature, lane centres, lanes). Recorded traffic (``[replay]``, not reactive) is a known
function of time, independent of the EV: its rows of the log are filled here in one pass
(:meth:`~steerguard.sim.replay.ReplayTraffic.trajectory`), the sensors read it at each
solve, and the C never sees it (nothing the EV does depends on it).

The compiled library is built on first use (the system C compiler: ``$CC``, ``cc``,
``gcc`` or ``clang``) into the cache folder :func:`cache_dir`, under the SHA-256 of its
sources (the generated plant code, the fixed C and the monitor's limits), so a changed
model gets a new build; two processes building at once each write a temporary file and
rename it. :func:`unsupported` decides which scenarios the compiled loop runs; for the
rest, and without a compiler, :func:`~steerguard.sim.loop.simulate` runs today's loop and
says why, once per reason (a ``RuntimeWarning``).
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
from dataclasses import asdict, fields
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from ..control.base import Controller
from ..control.guard import MonitorCounters, MonitorParams
from ..params import C_MONITOR_UNSUPPORTED, IDMParams, c_monitor_defines
from ..record.log import RunLog
from ..road import curvature_at, lanes_of
from ..scenario.schema import Scenario
from ..state import NX, STATE_FIELDS, X
from ..toolchain import find_compiler
from .replay import ReplayTraffic

__all__ = ["unsupported", "cache_dir", "compiled_library", "simulate_compiled",
           "lane_change_rollout",
           "FastLoopError", "note_fallback"]

_P_NAMES = ("DT", "T0", "GAIN", "LANE_WIDTH", "WIDTH", "LENGTH",
            "THETA_FF", "AMPLITUDE", "G", "W2", "ZW2", "SIGN", "START", "DURATION",
            "THRESHOLD", "REACTION_TIME", "BLEND_TIME", "LAG_A", "THR_EY", "THR_RATE",
            "LANE_CHANGE", "YIELDS",
            "ARM_K", "ARM_B", "ARM_J", "ARM_COMP",
            "IDM_A", "IDM_B", "IDM_D0", "IDM_T", "IDM_DELTA", "IDM_BMAX",
            "FF_SLOPE", "KAPPA0")
"""The compiled loop's parameters, in the order of its parameter vector (``SGF_P_*``)."""
_P = {n: i for i, n in enumerate(_P_NAMES)}


_CFLAGS = ("-O2", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-ffp-contract=off", "-fPIC",
           "-shared")
"""No floating-point contraction: the C evaluates every operation as Python and CasADi's
virtual machine do, so both paths agree to the last bit where the libraries do."""

_REPORT = NX + 11


class FastLoopError(RuntimeError):
    """The compiled loop could not be built or loaded (the compiler's message)."""


_OFF = "STEERGUARD_FAST_LOOP=0"
"""The reason when the compiled loop is switched off (said by nobody: it was asked for)."""
_NOTED: set[str] = set()
_NOTE_LOCK = threading.Lock()


def note_fallback(reason: str) -> None:
    """Say once per process and reason why a run takes today's loop (a RuntimeWarning;
    nothing when ``STEERGUARD_FAST_LOOP=0`` asked for it).

    Parameters
    ----------
    reason : str
        Why the compiled loop does not run it (one line).
    """
    if reason == _OFF:  # asked for: nothing to say
        return
    with _NOTE_LOCK:
        if reason in _NOTED:
            return
        _NOTED.add(reason)
    warnings.warn(f"steerguard: the compiled closed loop does not run this: {reason}; "
                  "running the reference loop", RuntimeWarning, stacklevel=3)


def unsupported(scenario: Scenario, traffic=None) -> str | None:
    """Why the compiled loop cannot run ``scenario`` (one line), or None if it can.

    It runs the paper's driver without perception delay, co-contraction or resistance, our
    IDM traffic or recorded traffic replayed (not reactive), a constant road or a road
    profile, a monitor profile without the production options (frames, quantisation,
    latched reference, driver or motor limits, ``fade_inactive`` off) and no fault of the
    measurement path (``eps_gain`` and solver failures are fine).

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    traffic : callable, optional
        The traffic factory given to :func:`~steerguard.sim.loop.simulate` (None: ours).
    """
    sc = scenario
    dp, f = sc.driver, sc.faults
    if traffic is not None:
        return "external traffic (only the built-in IDM traffic is compiled)"
    if sc.robot is not None:
        return "the steering robot drives"
    if sc.replay is not None and sc.replay.reactive:
        return "[replay] reactive = true (the IDM takes over recorded vehicles as the EV enters"\
               " their lane: not compiled)"
    if dp.model != "paper":
        return f"driver.model = {dp.model!r} (only the paper's driver is compiled)"
    if dp.lk_delay > 0.0:
        return "driver.lk_delay > 0 (no perception delay in the compiled driver)"
    if dp.cocontraction > 0.0:
        return "driver.cocontraction > 0 (no co-contraction in the compiled driver)"
    if dp.resist_torque > 0.0:
        return "driver.resist_torque > 0 (no resisting driver in the compiled driver)"
    if f.sensor_faults or f.theta_noise or f.nan_rate:
        return "sensor faults ([faults])"
    paper = MonitorParams()
    extra = [o for o in C_MONITOR_UNSUPPORTED if getattr(sc.monitor, o) != getattr(paper, o)]
    if extra:
        return f"monitor profile {sc.monitor.profile!r} sets {', '.join(extra)}"
    if os.environ.get("STEERGUARD_FAST_LOOP", "1") == "0":
        return _OFF
    if find_compiler() is None:
        return "no C compiler (set CC, or install cc, gcc or clang)"
    return None


def cache_dir() -> Path:
    """The folder of compiled artefacts: ``$STEERGUARD_CACHE``, else
    ``$XDG_CACHE_HOME/steerguard``, else ``~/.cache/steerguard``."""
    env = os.environ.get("STEERGUARD_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "steerguard"


def _c(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else ("INFINITY" if x > 0 else "-INFINITY")


def _sources(plant, monitor: MonitorParams) -> dict[str, str]:
    """The C sources of the compiled loop for ``plant`` and ``monitor``'s limits."""
    xin = ca.SX.sym("in", NX + 8)
    fn = ca.Function("sgf_plant", [xin], [plant._step_fn(xin)])
    cg = ca.CodeGenerator("sgf_plant.c", {"casadi_int": "long long int"})
    cg.add(fn)
    mon = {k: v for k, (v, _) in c_monitor_defines(monitor).items()}
    lines = ["/* Written by steerguard.sim.fast: the parameters of this build. */",
             "#ifndef SGF_CONFIG_H", "#define SGF_CONFIG_H"]
    lines += [f"#define {k} {_c(v)}" for k, v in mon.items()]
    lines += [f"#define SGF_P_{n} {i}" for i, n in enumerate(_P_NAMES)]
    lines += [f"#define SGF_NP {len(_P_NAMES)}",
              f"#define SGF_SZ_IW {max(1, fn.sz_iw())}", f"#define SGF_SZ_W {max(1, fn.sz_w())}",
              "#endif", ""]
    own = resources.files("steerguard.sim") / "csrc"
    ctl = resources.files("steerguard.control") / "csrc"
    return {"sgf_plant.c": cg.dump(), "sg_config.h": "\n".join(lines),
            "sgf_loop.c": (own / "sgf_loop.c").read_text(),
            "sg_controller.c": (ctl / "sg_controller.c").read_text(),
            "sg_controller.h": (ctl / "sg_controller.h").read_text()}


_LIBS: dict[str, ctypes.CDLL] = {}
_BY_PLANT: dict[tuple, ctypes.CDLL] = {}  # (plant, monitor, compiler): the plant kept alive
_LIBS_LOCK = threading.Lock()


def compiled_library(plant, monitor: MonitorParams, cc: str | None = None) -> ctypes.CDLL:
    """The compiled loop for ``plant`` and ``monitor``, built into :func:`cache_dir` on
    first use (keyed by the SHA-256 of its sources and compiler) and loaded once per
    process.

    Parameters
    ----------
    plant : Plant
        The simulated car (its RK4 step is code-generated).
    monitor : MonitorParams
        The monitor's limits (compiled in).
    cc : str, optional
        C compiler; default :func:`find_compiler`.

    Raises
    ------
    FastLoopError
        When no compiler is found or it fails.
    """
    cc = cc or find_compiler()
    if cc is None:
        raise FastLoopError("no C compiler (set CC, or install cc, gcc or clang)")
    known = _BY_PLANT.get((plant, monitor, cc))
    if known is not None:  # this process has it: no code generation, no hashing
        return known
    src = _sources(plant, monitor)
    h = hashlib.sha256()
    for name in sorted(src):
        h.update(name.encode() + b"\0" + src[name].encode() + b"\0")
    h.update(" ".join((cc, *_CFLAGS)).encode())
    key = h.hexdigest()[:20]
    with _LIBS_LOCK:
        if key in _LIBS:
            _BY_PLANT[plant, monitor, cc] = _LIBS[key]
            return _LIBS[key]
        folder = cache_dir() / "fastloop"
        lib_path = folder / f"sgf-{key}.so"
        try:
            if not lib_path.is_file():
                _build(folder, lib_path, src, cc)
            lib = ctypes.CDLL(str(lib_path))
        except OSError as e:  # a cache folder that cannot be written, a library not loaded
            raise FastLoopError(f"the compiled loop in {folder}: {e}") from None
        _declare(lib)
        _LIBS[key] = _BY_PLANT[plant, monitor, cc] = lib
        return lib


def _build(folder: Path, lib_path: Path, src: dict[str, str], cc: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="build-", dir=folder))
    try:
        for name, text in src.items():
            (work / name).write_text(text)
        tmp = work / "out.so"
        proc = subprocess.run([cc, *_CFLAGS, "-I.", "-o", tmp.name, "sgf_loop.c",
                               "sgf_plant.c", "-lm"], cwd=work, capture_output=True,
                              text=True)
        if proc.returncode != 0:
            raise FastLoopError(f"{cc} failed building the compiled loop: "
                                f"{proc.stderr.strip()[-2000:]}")
        os.replace(tmp, lib_path)  # atomic: a concurrent build wrote the same bytes
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _declare(lib: ctypes.CDLL) -> None:
    vp, dp = ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)
    lib.sgf_new.restype = vp
    lib.sgf_new.argtypes = [dp, ctypes.c_int, ctypes.POINTER(ctypes.c_int),
                            ctypes.POINTER(ctypes.c_ubyte), dp, dp, dp, dp]
    lib.sgf_free.argtypes = [vp]
    lib.sgf_reset.argtypes = [vp]
    lib.sgf_run.restype = ctypes.c_int
    lib.sgf_run.argtypes = [vp, ctypes.c_int, ctypes.c_int, dp, dp, dp, dp, dp, dp, dp, dp,
                            dp, ctypes.POINTER(ctypes.c_ubyte)]
    lib.sgf_set_road.restype = ctypes.c_int
    lib.sgf_set_road.argtypes = [vp, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                 dp, dp, dp]
    lib.sgf_report.argtypes = [vp, dp]


def _ptr(a: np.ndarray, ctype=ctypes.c_double):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


def _parameters(world) -> np.ndarray:
    """The parameter vector of the compiled loop for ``world`` (its driver, arms, road,
    traffic and EPS)."""
    sc = world.scenario
    return _vector(sc.driver, sc.road, sc.vehicle, sc.idm, world.driver,
                   world.driver.relaxed_arm, world.dt, world.eps.gain, 0.0)


def _vector(dp, road, vehicle, idm, drv, arm, dt: float, gain: float,
            t0: float) -> np.ndarray:
    lag = 1.0 if dp.lk_lag <= 0.0 else 1.0 - math.exp(-dt / dp.lk_lag)
    vals = {
        "DT": dt, "T0": t0, "GAIN": gain, "LANE_WIDTH": road.lane_width,
        "WIDTH": vehicle.width, "LENGTH": vehicle.length,
        "THETA_FF": drv._ff0, "AMPLITUDE": drv.amplitude, "G": drv._g, "W2": drv._w2,
        "ZW2": drv._2zw, "SIGN": dp.sign, "START": dp.start, "DURATION": dp.duration,
        "THRESHOLD": dp.threshold, "REACTION_TIME": dp.reaction_time,
        "BLEND_TIME": dp.blend_time, "LAG_A": lag, "THR_EY": dp.lk_threshold_ey,
        "THR_RATE": dp.lk_threshold_rate,
        "LANE_CHANGE": float(dp.maneuver == "lane-change"),
        "YIELDS": float(dp.behaviour == "compliant" and dp.resist_torque == 0.0),
        "ARM_K": arm.k, "ARM_B": arm.b, "ARM_J": arm.J, "ARM_COMP": arm.comp,
        "IDM_A": idm.a, "IDM_B": idm.b, "IDM_D0": idm.d0, "IDM_T": idm.T,
        "IDM_DELTA": idm.delta, "IDM_BMAX": idm.b_max,
        "FF_SLOPE": drv._ff_slope, "KAPPA0": drv._kappa0,
    }
    return np.array([float(vals[n]) for n in _P_NAMES])


def lane_change_rollout(plant, driver, arm, road, x0: np.ndarray, steps: int):
    """The compiled open-loop lane change of :func:`~steerguard.sim.driver.calibrate_amplitude`:
    ``ey_end(amplitude)``, the e_y [m] after ``steps`` fine steps from ``x0`` at the start of
    the manoeuvre with no corrective torque; None without a compiler (or with
    ``STEERGUARD_FAST_LOOP=0``).

    Parameters
    ----------
    plant : Plant
        The simulated car.
    driver : Driver
        A driver with the manoeuvre's parameters (his amplitude is replaced).
    arm : ArmImpedance
        His arms (k [Nm/rad], b [Nm s/rad], J [kg m^2], comp [-]).
    road : RoadParams
        Lane width [m] and curvature [1/m].
    x0 : ndarray
        The state at the start of the manoeuvre.
    steps : int
        Fine steps [-].
    """
    if os.environ.get("STEERGUARD_FAST_LOOP", "1") == "0" or find_compiler() is None:
        return None
    try:
        lib = compiled_library(plant, MonitorParams())
    except FastLoopError as e:
        note_fallback(str(e))
        return None
    P = _vector(driver.params, road, plant.vehicle, IDMParams(), driver, arm, plant.params.dt,
                1.0, driver.params.start)
    none = np.zeros(0)
    x0 = np.ascontiguousarray(x0, dtype=float)
    trace = np.empty((steps + 1, NX))
    tvs = np.empty(steps + 1)
    flat = np.zeros(steps)
    ubyte = np.zeros(steps, dtype=np.ubyte)
    kappa = np.full(steps, road.curvature)
    lane, reacts = np.zeros(1, dtype=np.intc), np.zeros(1, dtype=np.ubyte)

    def ey_end(amplitude: float) -> float:
        P[_P["AMPLITUDE"]] = amplitude
        ptr = lib.sgf_new(_ptr(P), 0, _ptr(lane, ctypes.c_int), _ptr(reacts, ctypes.c_ubyte),
                          _ptr(none), _ptr(none), _ptr(none), _ptr(x0))
        if not ptr:
            raise MemoryError("the compiled loop could not allocate its state")
        try:
            bad = lib.sgf_run(ptr, 0, steps, _ptr(flat), _ptr(kappa), _ptr(trace), _ptr(tvs),
                              _ptr(tvs), _ptr(tvs), _ptr(tvs), _ptr(tvs), _ptr(tvs),
                              _ptr(ubyte, ctypes.c_ubyte))
        finally:
            lib.sgf_free(ptr)
        # A diverged lane change has no end: NaN, which the calibration refuses.
        return math.nan if bad >= 0 else float(trace[steps, X.EY])

    return ey_end


class _Compiled:
    """One world's state in the compiled loop (an opaque C record)."""

    def __init__(self, lib: ctypes.CDLL, world) -> None:
        tr = world.traffic
        self._lib = lib
        if isinstance(tr, ReplayTraffic):  # replayed outside the C (simulate_compiled)
            n, lane, reacts, v_des, s0, v0 = 0, [], [], [], [], []
        else:
            n, lane, reacts, v_des, s0, v0 = tr.n, tr.lane, tr.reacts, tr.v_des, tr._s0, tr._v0
        self._keep = (_parameters(world), np.ascontiguousarray(lane, dtype=np.intc),
                      np.ascontiguousarray(reacts, dtype=np.ubyte),
                      np.ascontiguousarray(v_des, dtype=float),
                      np.ascontiguousarray(s0, dtype=float),
                      np.ascontiguousarray(v0, dtype=float),
                      np.ascontiguousarray(world.x, dtype=float))
        P, lane, reacts, v_des, s0, v0, x0 = self._keep
        self.ptr = lib.sgf_new(_ptr(P), n, _ptr(lane, ctypes.c_int),
                               _ptr(reacts, ctypes.c_ubyte), _ptr(v_des), _ptr(s0), _ptr(v0),
                               _ptr(x0))
        if not self.ptr:
            raise MemoryError("the compiled loop could not allocate its state")
        road = world.scenario.road
        if road.profile is not None:
            ss, kk, bb = (np.ascontiguousarray(a, dtype=float) for a in road.profile.arrays())
            if lib.sgf_set_road(self.ptr, ss.size, bb.shape[0], road.lanes_right,
                                road.lanes_left, _ptr(ss), _ptr(kk), _ptr(bb)) != 0:
                self.close()
                raise MemoryError("the compiled loop could not allocate its road profile")

    def report(self) -> np.ndarray:
        out = np.empty(_REPORT)
        self._lib.sgf_report(self.ptr, _ptr(out))
        return out

    def close(self) -> None:
        if self.ptr:
            self._lib.sgf_free(self.ptr)
            self.ptr = None


def simulate_compiled(scenario: Scenario, ctrl: Controller, world, trace, K: int,
                      per_solve: int) -> RunLog:
    """The closed loop of :func:`~steerguard.sim.loop.simulate` with the fine steps in C.

    Parameters
    ----------
    scenario : Scenario
        The scenario (:func:`unsupported` gave None for it).
    ctrl : Controller
        The controller, already reset.
    world : World
        The scenario's world, reset (its parts give the parameters and the sensors).
    trace : steerguard.sim.loop._Trace
        The run's arrays, filled here.
    K : int
        Fine steps of the run [-].
    per_solve : int
        Fine steps between solves [-].

    Returns
    -------
    RunLog
        The log :func:`~steerguard.sim.loop.simulate` returns, equal to today's loop's.

    Raises
    ------
    FastLoopError
        If the library cannot be built.
    SimulationError
        If the state becomes non-finite or diverges.
    """
    from .loop import SimulationError, _gc_paused, run_log

    sc, dt = scenario, world.dt
    lib = compiled_library(world.plant, sc.monitor)
    run = _Compiled(lib, world)
    fn, ptr = lib.sgf_run, run.ptr
    x_tr, tvs, tvv, tvey = trace.x, trace.tv_s, trace.tv_v, trace.tv_ey
    tauc, taucmd, taud = trace.tau_c, trace.tau_cmd, trace.tau_d
    ovr = trace.override.view(np.ubyte)
    tr = world.traffic
    replay = isinstance(tr, ReplayTraffic)
    if replay:  # a function of time alone: every row at once; the C steps no TV
        tvs[:], tvey[:], tvv[:] = tr.trajectory(K, dt)
        tv_lanes = lanes_of(sc.road, tvey, tvs)  # ReplayTraffic.lane at every step
        none = np.zeros(0)
        tv_ptrs = (_ptr(none),) * 3
    else:
        tv_ptrs = (_ptr(tvs), _ptr(tvv), _ptr(tvey))
    ptrs = (_ptr(x_tr), *tv_ptrs, _ptr(tauc), _ptr(taucmd), _ptr(taud),
            _ptr(ovr, ctypes.c_ubyte))
    road = sc.road
    profiled = road.profile is not None
    kappa = np.full(per_solve, world.kappa)  # the curvature at each fine step [1/m]
    kappa_p = _ptr(kappa)
    seg = np.zeros(per_solve)
    seg_p = _ptr(seg)
    observe, sensors, lanes = ctrl.observe, world.sensors, tr.lane
    tv_len, tv_wid = tr.length, tr.width
    x_tr[0] = world.x
    if not replay:
        tvs[0], tvv[0], tvey[0] = tr.s, tr.v, tr.ey
    tau_last = tau_d_meas = 0.0
    t_all = trace.t
    wall0 = time.perf_counter()
    try:
        with _gc_paused():
            k = 0
            while k < K:
                t = float(t_all[k])
                xk = x_tr[k]
                observe(t, float(xk[X.THETA]), float(xk[X.THETA_DOT]), tau_last, tau_d_meas,
                        float(xk[X.VX]))
                # The world's curvature is that of the step before (World.advance sets it).
                kap = curvature_at(road, float(x_tr[max(k - 1, 0), X.S])) if profiled \
                    else world.kappa
                if replay:
                    lanes = tv_lanes[k]
                sensors.record(t, xk, kap, tau_d_meas, tvs[k], tvv[k], lanes, tvey[k],
                               tv_len, tv_wid)
                cmd = ctrl.step(sensors.observe(t, tau_last))
                moves = np.asarray(cmd.moves, dtype=float).ravel()
                if moves.size == 0:
                    moves = np.zeros(1)
                per_move = max(1, int(round(cmd.dt / dt)))
                trace.plan(t, cmd.info)
                n = min(per_solve, K - k)
                seg[:n] = moves[np.minimum(np.arange(n) // per_move, moves.size - 1)]
                bad = fn(ptr, k, n, seg_p, kappa_p, *ptrs)
                if bad >= 0:
                    x = run.report()[:NX]
                    i = int(np.argmax(~np.isfinite(x) | (np.abs(np.nan_to_num(
                        x, nan=np.inf)) > 1.0e6)))
                    raise SimulationError(
                        f"{sc.source or sc.name}: the simulation diverged at t = "
                        f"{float(t_all[k + bad]) + dt:.4g} s ({STATE_FIELDS[i].name} = "
                        f"{x[i]:.3g}): the plant step or the parameters are outside what "
                        "the model holds")
                # The controller's EPS measurements of the interval's other steps, in order.
                rows = x_tr[k + 1:k + n, (X.THETA, X.THETA_DOT, X.VX)].tolist()
                cmds = taucmd[k:k + n - 1].tolist()
                drvs = taud[k:k + n - 1].tolist()
                tt = t_all[k + 1:k + n].tolist()
                for j in range(n - 1):
                    th, thd, vx = rows[j]
                    observe(tt[j], th, thd, cmds[j], drvs[j], vx)
                tau_last, tau_d_meas = float(taucmd[k + n - 1]), float(taud[k + n - 1])
                k += n
        wall = time.perf_counter() - wall0
        rep = run.report()
    finally:
        run.close()
    for a in (trace.tau_c, trace.tau_cmd, trace.tau_d, trace.override):
        a[K] = a[K - 1] if K else 0
    drv = world.driver
    felt, yld = rep[NX], rep[NX + 1]
    drv.t_felt = None if math.isnan(felt) else float(felt)
    drv.t_yield = None if math.isnan(yld) else float(yld)
    drv.target_lane = int(rep[NX + 2])
    names = [f.name for f in fields(MonitorCounters)]
    counters = {nm: (float(v) if nm == "override_s" else int(v))
                for nm, v in zip(names, rep[NX + 3:NX + 11], strict=True)}
    world.x = x_tr[K].copy()
    if profiled:
        world.kappa = curvature_at(road, float(x_tr[K - 1, X.S])) if K else world.kappa
    if replay:  # where the recording is at the end (the record's lanes)
        tr.seek(K, dt)
    return run_log(sc, ctrl, world, trace, asdict(MonitorCounters(**counters)), wall)
