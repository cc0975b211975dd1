"""Driver-intent estimation for intent-aware prediction (docs/drivers.md).

The paper's prediction model (7) has no driver in it: with no corrective torque the wheel
returns to centre, so a lane change already under way is underestimated. With the
driver's arms an impedance around an intended wheel angle ``th_d`` (docs/equations.md section 9),
the plant obeys

    J_eq th'' + b_eq th' + k_eq th = tau_c + w,    w = k_eq th_d + b_dr th_d'      (7')

and the *driver torque term* ``w`` [Nm] is what the prediction lacks.

Estimator
---------
A Kalman filter on (7') augmented with the intent as a ramp (integrated random walk,
``th_d'' = white noise``), state ``[th, th', th_d, th_d']``, input ``tau_c``, measured
``th`` and ``th'``, discretised exactly (zero-order hold on ``tau_c``; Van Loan for the
process noise) at whatever measurement period it is called with. This needs only the
equivalent parameters of (7), which the controller has (fixed, or identified online by
:mod:`steerguard.control.identification`), not the split into column and arms, and no
numerical differentiation. The direct inversion of the arm model,
``th_d = th + (tau_d - tau_r + J_dr th'' + b_dr th')/k_dr``, would need the aligning
torque ``tau_r`` (not measured) and the arm parameters separately, so the torque-sensor
signal ``tau_d`` is accepted by :meth:`IntentEstimator.update` for a uniform interface
but not used.

``b_dr`` (the part of ``b_eq`` due to the arms) only decides how ``w`` splits into
``th_d`` and ``th_d'``; ``w`` itself, what the prediction needs, is observable whatever
the split. The estimate also absorbs model error in (7) (like the disturbance model of
offset-free MPC): with a wrong ``k_eq`` a steady ``tau_c`` shows up as a small ``w``.
That is useful for the prediction, and a reason to combine it with identification.

Prediction over the horizon
---------------------------
:meth:`IntentEstimator.predicted_driver_torque` extrapolates the intent from its current
estimate: ``"hold"`` keeps ``th_d`` constant; ``"ramp"`` (default) continues its rate
with an exponential decay (time constant ``rate_decay_time``), so a lane change under
way is carried on but not indefinitely (a human's steering rate reverses within a
second or two in a lane change; Salvucci and Gray 2004).

How the controller uses it
--------------------------
Call :meth:`IntentEstimator.update` at every measurement with the torque actually
applied. At every solve, ``w = est.predicted_driver_torque(N, Ts)`` gives ``w_0 ..
w_{N-1}`` [Nm] at ``t + i Ts``; the OCP adds ``w_i`` to ``tau_c`` in (7) at prediction
step ``i``:

    th'_{i+1} = th'_i + Ts (u_i + w_i - b_eq th'_i - k_eq th_i) / J_eq

so ``w`` is an N-vector *parameter* of the OCP (zero for ``prediction = "paper"``,
which reproduces the paper). When the controller identifies J_eq, b_eq, k_eq online,
pass the current estimate with :meth:`IntentEstimator.set_steering` before the update.

References
----------
Salvucci, D. D. and Gray, R. (2004), A two-point visual control model of steering,
Perception 33. Pick, A. J. and Cole, D. J. (2007), Dynamic properties of a driver's arms
holding a steering wheel, Proc. IMechE D 221. Pannocchia, G. and Rawlings, J. B. (2003),
Disturbance models for offset-free model-predictive control, AIChE J. 49. Van Loan, C.
(1978), Computing integrals involving the matrix exponential, IEEE TAC 23.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm
from scipy.linalg.lapack import dgesv as _dgesv

from ..docfill import fill_doc
from ..params import IntentParams, SteeringParams
from ..state import eps_sample_doc
from .discretise import dt_key, restarts, zoh

__all__ = ["IntentParams", "IntentEstimator"]

_HORIZON = """N : int
    Number of prediction steps [-].
Ts : float
    Prediction step [s]."""

class IntentEstimator:
    """Kalman filter for the driver's intended wheel angle and the torque it exerts in (7').

    Parameters
    ----------
    steering : SteeringParams or any object with ``J_eq``, ``b_eq``, ``k_eq``, optional
        The controller's model (7), e.g. a
        :class:`~steerguard.control.identification.SteeringEstimate`; default the paper's.
    params : IntentParams
        Noise levels and extrapolation settings.
    """

    def __init__(self, steering=None, params: IntentParams = IntentParams()) -> None:
        self.params = params
        self.set_steering(SteeringParams() if steering is None else steering)
        self.reset()

    def set_steering(self, steering) -> None:
        """Use new equivalent parameters (e.g. the identifier's latest estimate).

        Parameters
        ----------
        steering : SteeringParams or SteeringEstimate
            Any object with ``J_eq`` [kg m^2], ``b_eq`` [Nm s/rad], ``k_eq`` [Nm/rad].
        """
        J, b, k = float(steering.J_eq), float(steering.b_eq), float(steering.k_eq)
        if not (J > 0 and b >= 0 and k >= 0):
            raise ValueError(f"steering parameters J_eq={J}, b_eq={b}, k_eq={k}: expected "
                             "J_eq > 0, b_eq >= 0, k_eq >= 0")
        if (J, b, k) == getattr(self, "_Jbk", None):
            # The same model: keep its discretisations. Each new one costs a matrix
            # exponential, and SciPy's wakes OpenBLAS's threads, which then spin on both
            # cores of a small machine for a while (measured: a paper run of rti-robust
            # took 2.1 times as long when every reset redid it).
            return
        self._Jbk = (J, b, k)
        self._J, self._b, self._k = J, b, k
        self._b_dr = self.params.b_dr_fraction * b
        # Continuous model x = [th, th', th_d, th_d'], u = tau_c (7').
        self._A = np.array([
            [0.0, 1.0, 0.0, 0.0],
            [-k / J, -b / J, k / J, self._b_dr / J],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, 0.0],
        ])
        self._B = np.array([0.0, 1.0 / J, 0.0, 0.0])
        # White noise on the column's acceleration (model torque / J) and on th_d''.
        self._Qc = np.diag([0.0, (self.params.model_torque_psd / J) ** 2, 0.0,
                            self.params.intent_accel_psd**2])
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        # Measurement noise of th and th' [rad^2, (rad/s)^2], the update's R.
        self._R = np.diag([self.params.theta_std**2, self.params.theta_dot_std**2])

    def reset(self) -> None:
        """Forget the state; the intent estimate returns to zero."""
        self._x = np.zeros(4)
        self._P = np.diag([1e-2, 1e-2, 1e-2, 1e-2])
        self._t: float | None = None
        self._u = 0.0

    def _discrete(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = dt_key(dt)
        if key not in self._cache:
            n = 4
            # Van Loan: expm([[-A, Qc], [0, A']] dt) gives Ad and Qd.
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n] = -self._A * dt
            M[:n, n:] = self._Qc * dt
            M[n:, n:] = self._A.T * dt
            E = expm(M)
            Ad = E[n:, n:].T
            Qd = Ad @ E[:n, n:]
            _, Bd = zoh(self._A, self._B, dt)  # input matrix for a zero-order hold on tau_c
            self._cache[key] = (Ad, Bd, 0.5 * (Qd + Qd.T))
        return self._cache[key]

    @eps_sample_doc
    def update(self, t: float, theta: float, theta_dot: float, tau_c: float,
               tau_d: float = float("nan")) -> None:
        """Take one measurement: a Kalman prediction to ``t`` and an update.

        Parameters
        ----------
        {eps_sample}
        """
        if not (math.isfinite(theta) and math.isfinite(theta_dot) and math.isfinite(tau_c)):
            return
        p = self.params
        if restarts(self._t, t, p.max_gap):
            # (Re)start: the wheel is where it is measured; the intent is taken as the
            # wheel angle that would hold this state without tau_c (from (7') at rest),
            # uncertain.
            self._x = np.array([theta, theta_dot,
                                theta - tau_c / self._k if self._k > 0 else theta, 0.0])
            self._P = np.diag([p.theta_std**2, p.theta_dot_std**2, 0.1**2, 0.3**2])
            self._t, self._u = t, tau_c
            return
        Ad, Bd, Qd = self._discrete(t - self._t)
        self._t = t
        # Predict with the torque applied over the interval that just ended. The caller
        # gives the torque of that interval; this is the same ZOH the plant saw.
        x = Ad @ self._x + Bd * tau_c
        P = Ad @ self._P @ Ad.T + Qd
        # Update with th, th' (H selects the first two states).
        S = P[:2, :2] + self._R
        # LAPACK's dgesv, as np.linalg.solve calls it, without its Python wrapping (7 ->
        # 1.3 us); the gain laid out as np.linalg.solve's transpose (the same products).
        _, _, Kt, info = _dgesv(S, P[:2, :])
        if info:
            raise np.linalg.LinAlgError("Singular matrix")  # as np.linalg.solve
        K = np.ascontiguousarray(Kt).T
        z = np.array([theta, theta_dot], dtype=float)
        x = x + K @ (z - x[:2])
        P = P - K @ P[:2, :]
        self._x, self._P, self._u = x, 0.5 * (P + P.T), tau_c

    # -- outputs ----------------------------------------------------------------------------

    @property
    def theta_d(self) -> float:
        """Estimated intended wheel angle th_d [rad]."""
        return float(self._x[2])

    @property
    def theta_d_rate(self) -> float:
        """Estimated rate of the intended wheel angle th_d' [rad/s]."""
        return float(self._x[3])

    @property
    def theta_d_std(self) -> float:
        """Standard deviation of :attr:`theta_d` [rad]."""
        return float(math.sqrt(max(self._P[2, 2], 0.0)))

    @property
    def driver_torque(self) -> float:
        """Current driver torque term ``w = k_eq th_d + b_dr th_d'`` of (7') [Nm]."""
        return self._k * self._x[2] + self._b_dr * self._x[3]

    @fill_doc(horizon=_HORIZON)
    def predicted_intent(self, N: int, Ts: float) -> tuple[np.ndarray, np.ndarray]:
        """Extrapolated ``th_d`` [rad] and ``th_d'`` [rad/s] at ``t + i Ts``, i = 0..N-1.

        Parameters
        ----------
        {horizon}

        Returns
        -------
        th_d, th_d_dot : numpy.ndarray, shape (N,)
            Intended wheel angle [rad] and its rate [rad/s].
        """
        if N < 0 or Ts <= 0:
            raise ValueError(f"N = {N!r}, Ts = {Ts!r}: expected N >= 0 and Ts > 0")
        ti = Ts * np.arange(N)
        th_d, rate = self._x[2], self._x[3]
        if self.params.extrapolation == "hold":
            return np.full(N, th_d), np.zeros(N)
        # Soft threshold: shrink the rate towards zero by a multiple of its std.
        margin = self.params.rate_threshold * math.sqrt(max(self._P[3, 3], 0.0))
        rate = math.copysign(max(abs(rate) - margin, 0.0), rate)
        T = self.params.rate_decay_time
        decay = np.exp(-ti / T)
        return th_d + rate * T * (1.0 - decay), rate * decay

    @fill_doc(horizon=_HORIZON)
    def predicted_driver_torque(self, N: int, Ts: float) -> np.ndarray:
        """Driver torque ``w_i`` [Nm] to add to ``tau_c`` in (7) at prediction step i.

        Parameters
        ----------
        {horizon}

        Returns
        -------
        numpy.ndarray, shape (N,)
            ``k_eq th_d(t + i Ts) + b_dr th_d'(t + i Ts)`` for i = 0..N-1 [Nm].
        """
        th_d, rate = self.predicted_intent(N, Ts)
        return self._k * th_d + self._b_dr * rate
