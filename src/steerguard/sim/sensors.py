"""The measurement layer between the simulated world and the controller, with fault injection.

:class:`Sensors` builds the controller's :class:`~steerguard.state.Observation` from the
plant's true state, the EPS torque sensor and the traffic, and corrupts it as a scenario's
``[faults]`` table (:class:`FaultParams`) says. The faults act on the controller's
measurement path only. The safety monitor on the EPS side reads the EPS's own torque sensor
and the vehicle speed directly, as the panda reads the car's own bus, so a fault of the
controller's sensors cannot blind the override detection (the validator then fades the
controller out instead, see :mod:`steerguard.control.validation`).

Defined faults, in the order they are applied to one controller sample at time ``t``:

``tv_late`` (occlusion)
    A TV is absent from the object list while the sample's measurement time
    ``t - delay`` is below ``tv_late``: every TV is invisible to the sensors for the first
    ``tv_late`` seconds of the run, then tracked normally (age 0).
``delay`` (latency)
    The sample shows the world as it was ``delay`` seconds earlier (rounded to the plant
    step; before t = delay, as at t = 0). It is stamped with the controller's time ``t``,
    because the controller does not know the latency: an uncompensated delay.
``dropout``
    With this probability a sample's update is lost: the controller gets the previous
    delivered measurement again (same ego state, driver torque and objects), stamped ``t``,
    with each object's ``age`` grown by the time since it was measured (the validator
    drops objects older than its ``tv_max_age``). The first sample is never lost.
``ey_noise``, ``epsi_noise``, ``theta_noise``, ``tv_range_noise``
    Zero-mean Gaussian noise of these standard deviations on e_y [m], e_psi [rad], the
    wheel angle theta [rad] and each object's ``s`` [m], drawn anew for every delivered
    sample (white).
``nan_rate``
    Each measured value (every state component, the curvature, the driver torque, each
    object's ``s`` and ``v``) is independently NaN with this probability.

Two faults act outside the sensors and are only carried here: ``solver_fail_rate`` (each
solve of the MPC is made to fail with this probability, see :meth:`FaultParams.solver_hook`)
and ``eps_gain`` (the EPS applies this fraction of the command, see
:class:`steerguard.sim.eps.EPS`).

Every random fault draws from its own stream of ``numpy.random.Generator`` seeded by
``(seed, stream)``, so a run is deterministic for a seed, and switching one fault on does
not change the random numbers of another (common random numbers across a sweep). With
the defaults (no faults) :meth:`Sensors.observe` and :meth:`Sensors.column` return exactly
the true measurement and draw no random numbers, so a clean run is unchanged bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..params import FaultParams
from ..state import Observation, TargetObservation, X

__all__ = ["FaultParams", "Sensors", "SolverFaults", "solver_hook"]

# Stream ids of the random generators, one per fault type.
_NOISE, _DROPOUT, _NAN, _SOLVER, _COLUMN = 1, 2, 3, 4, 5


def solver_hook(faults: FaultParams) -> SolverFaults | None:
    """A ``fail_hook`` for :class:`~steerguard.control.mpc.TorqueMPC` that fails solves at
    ``faults.solver_fail_rate``; None when the rate is 0.

    Parameters
    ----------
    faults : FaultParams
        The run's faults (``solver_fail_rate`` and ``seed`` are used).
    """
    return SolverFaults(faults.solver_fail_rate, faults.seed) if faults.solver_fail_rate else None


class SolverFaults:
    """Callable fail hook: True (fail this solve) with probability ``rate``.

    Deterministic for ``seed``; :meth:`reset` restarts the sequence (a new run).

    Parameters
    ----------
    rate : float
        Probability that a solve fails [-].
    seed : int
        Seed of the generator [-].
    """

    def __init__(self, rate: float, seed: int = 0) -> None:
        self.rate, self.seed = float(rate), int(seed)
        self.reset()

    def reset(self) -> None:
        """Restart the random sequence."""
        self._rng = np.random.default_rng([self.seed, _SOLVER])

    def __call__(self) -> bool:
        return bool(self._rng.random() < self.rate)


@dataclass(frozen=True)
class _Sample:
    """The true measurements at one plant step."""

    t: float
    state: np.ndarray
    kappa: float
    tau_d: float
    targets: tuple[TargetObservation, ...]


class Sensors:
    """Build each observation from the world, with the faults of ``params``.

    Call :meth:`record` at every plant step with the true values, and :meth:`observe` at
    every controller sample.

    Parameters
    ----------
    params : FaultParams
        Faults to inject.
    dt : float
        Plant step [s] (the resolution of ``delay``).
    """

    def __init__(self, params: FaultParams = FaultParams(), dt: float = 0.01) -> None:
        self.params, self.dt = params, float(dt)
        self._lag = int(round(params.delay / self.dt))
        self.reset()

    def reset(self) -> None:
        """Forget the history and restart the random streams (a new run)."""
        p = self.params
        self._hist: deque[_Sample] = deque(maxlen=self._lag + 1)
        self._last: Observation | None = None  # last delivered observation
        self._last_t = 0.0  # measurement time of its contents [s]
        self._rng_noise = np.random.default_rng([p.seed, _NOISE])
        self._rng_drop = np.random.default_rng([p.seed, _DROPOUT])
        self._rng_nan = np.random.default_rng([p.seed, _NAN])
        self._rng_column = np.random.default_rng([p.seed, _COLUMN])
        self.dropped = 0
        """Samples lost so far [-]."""

    def record(self, t: float, state: np.ndarray, kappa: float, tau_d: float,
               tv_s: np.ndarray, tv_v: np.ndarray, tv_lane: np.ndarray,
               tv_ey: np.ndarray | None = None, tv_length: np.ndarray | None = None,
               tv_width: np.ndarray | None = None) -> None:
        """Store the true measurements of the plant step at ``t`` [s].

        Parameters
        ----------
        t : float
            Time [s].
        state : numpy.ndarray
            The EV's true augmented state, laid out as :class:`~steerguard.state.X`.
        kappa : float
            Road curvature at the EV [1/m].
        tau_d : float
            The EPS torque sensor's driver torque [Nm].
        tv_s, tv_v, tv_lane : numpy.ndarray
            Each TV's arc length [m], speed [m/s] and lane [-].
        tv_ey, tv_length, tv_width : numpy.ndarray, optional
            Each TV's lateral offset [m], length [m] and width [m] (None: the lane centre
            and the EV's size, see :class:`~steerguard.state.TargetObservation`).
        """

        def at(a, i):
            return None if a is None else float(a[i])

        targets = tuple(TargetObservation(i, float(tv_s[i]), float(tv_v[i]), int(tv_lane[i]),
                                          ey=at(tv_ey, i), length=at(tv_length, i),
                                          width=at(tv_width, i))
                        for i in range(len(tv_s)))
        self._hist.append(_Sample(float(t), np.array(state, dtype=float), float(kappa),
                                  float(tau_d), targets))

    def column(self, state: np.ndarray) -> tuple[float, float]:
        """The EPS's own wheel angle [rad] and rate [rad/s] at this plant step, for an
        online estimator's measurement hook: ``theta_noise`` on the angle and
        ``nan_rate`` on both, drawn from their own stream; not delayed or dropped (the
        EPS measures them itself, at every step). Without those faults, the true values
        and no random numbers drawn.

        Parameters
        ----------
        state : numpy.ndarray
            The EV's true augmented state, laid out as :class:`~steerguard.state.X`.

        Returns
        -------
        theta, theta_dot : float
            Measured wheel angle [rad] and rate [rad/s] (NaN when a ``nan_rate`` fault
            strikes).
        """
        theta, rate = float(state[X.THETA]), float(state[X.THETA_DOT])
        p = self.params
        if not (p.theta_noise or p.nan_rate):
            return theta, rate
        # Both draws at every step, whichever fault is on (common random numbers).
        noise, hit = self._rng_column.standard_normal(), self._rng_column.random()
        theta += p.theta_noise * noise
        if hit < p.nan_rate:
            theta = rate = math.nan
        return theta, rate

    def observe(self, t: float, tau_applied: float) -> Observation:
        """The observation the controller gets at ``t`` [s] (after at least one
        :meth:`record`); ``tau_applied`` [Nm] is the torque command in force, reported
        by the EPS (not a sensor value: no faults).

        Parameters
        ----------
        t : float
            Time of the observation [s].
        tau_applied : float
            Torque command in force [Nm], passed through unfaulted.

        Returns
        -------
        Observation
            The last recorded sample, delayed, noisy or held as the sensor faults say.
        """
        p = self.params
        if not p.sensor_faults:
            s = self._hist[-1]
            return Observation(t=t, state=s.state.copy(), kappa=s.kappa, tau_d=s.tau_d,
                               targets=s.targets, active=True, tau_applied=tau_applied)
        # Draw every stream at every sample, so one fault's numbers do not depend on
        # whether another fault struck (common random numbers).
        lost = self._rng_drop.random() < p.dropout
        noise = self._rng_noise.standard_normal(3 + len(self._hist[-1].targets))
        if lost and self._last is not None:
            self.dropped += 1
            age = t - self._last_t
            old = self._last
            return replace(old, t=t, tau_applied=tau_applied,
                           targets=tuple(replace(o, age=o.age + age) for o in old.targets))

        # The deque holds the last lag + 1 samples: its first is `delay` old once full,
        # the t = 0 sample before.
        s = self._hist[0]
        state = s.state.copy()
        state[X.EY] += p.ey_noise * noise[0]
        state[X.EPSI] += p.epsi_noise * noise[1]
        state[X.THETA] += p.theta_noise * noise[2]
        visible = s.t >= p.tv_late - 1e-9  # float slack on t = k dt
        targets = tuple(replace(o, s=o.s + p.tv_range_noise * noise[3 + o.id])
                        for o in s.targets) if visible else ()
        kappa, tau_d = s.kappa, s.tau_d
        if p.nan_rate:
            hit = self._rng_nan.random(state.size + 2 + 2 * len(s.targets)) < p.nan_rate
            state[hit[:state.size]] = math.nan
            kappa = math.nan if hit[state.size] else kappa
            tau_d = math.nan if hit[state.size + 1] else tau_d
            base = state.size + 2
            targets = tuple(replace(o, s=math.nan if hit[base + 2 * o.id] else o.s,
                                    v=math.nan if hit[base + 2 * o.id + 1] else o.v)
                            for o in targets)
        obs = Observation(t=t, state=state, kappa=kappa, tau_d=tau_d, targets=targets,
                          active=True, tau_applied=tau_applied)
        self._last, self._last_t = obs, s.t
        return obs
