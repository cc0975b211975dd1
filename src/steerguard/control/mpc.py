"""The torque-based steering-assistance NMPC (SPEC sections 6 and 9).

Two solvers are built once from the one description of (13) in :mod:`.ocp`:

- ``"rti"``: real-time iteration. One (or ``sqp_steps``) Gauss-Newton SQP step(s) on the
  condensed problem with qpOASES; the shift of the previous plan, the rollout, the
  linearisation of e_y(U) and the QP are one CasADi ``Function``, so Python is crossed once
  per solve. The Hessian is constant because the cost (13a) is quadratic.
- ``"exact"``: IPOPT to convergence on the condensed NLP, warm-started in primal and dual.

:class:`TorqueMPC` owns the warm start, the shift, the fallbacks and a final guard that
clips every move to the torque and rate limits, whatever the solver returned.

Adapting to the driver (issue 6): with ``identify=True`` the model (7) of every solve uses
the current online estimate of J_eq, b_eq, k_eq (:class:`SteeringIdentifier`); with
``prediction="intent"`` the prediction carries the driver's estimated torque ``w_i``
(:class:`IntentEstimator`) over the horizon. Both are OCP *parameters*, so neither
rebuilds anything. The estimators need every measurement (about 100 Hz), not one per
solve: a loop that has them calls :meth:`TorqueMPC.observe` at each; without it the
controller feeds them its observations (every T_mpc) itself.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import (
    IDMParams,
    MPCParams,
    RoadParams,
    SafetyParams,
    SteeringParams,
    VehicleParams,
)
from ..state import NX, Command, Observation, StepInfo, X
from .constraints import lateral_bounds
from .identification import IdentificationParams, SteeringEstimate, SteeringIdentifier
from .intent import IntentEstimator, IntentParams
from .ocp import CondensedOCP, build_ocp

__all__ = ["TorqueMPC", "SOLVERS", "PREDICTIONS"]

SOLVERS = ("rti", "exact")
"""Names of the solvers :class:`TorqueMPC` can be built with."""

PREDICTIONS = ("paper", "intent")
"""Prediction models: the paper's (7) with no driver torque, or (7) with the driver's
estimated torque ``w_i`` (intent-aware)."""

PROBE_PAUSE_NM = 0.05
"""The identification probe pauses while the plan holds a corrective torque above this
[Nm] (the intervention is not disturbed, and its data are not used anyway)."""

W_MAX = 9.0
"""Largest driver torque the prediction credits [Nm]: UN R171 lets a driver override with
50 N at the rim, about 9 Nm at a 185 mm radius (NOTES); an estimate beyond it is a fault."""


@dataclass
class _Result:
    w: np.ndarray
    cost: float
    iterations: int
    ok: bool
    message: str
    plan_x: np.ndarray | None = None


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout: qpOASES prints its copyright banner whenever a problem
    object is created, whatever ``printLevel`` says (CasADi creates one at construction
    and one on the first call of an enclosing Function)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                libc.fflush(None)
                os.dup2(saved, fd)
    finally:
        os.close(saved)


def _shift(w: np.ndarray, n: int, N: int) -> np.ndarray:
    """Drop the first ``n`` torques of the plan ``w = [U, eps]``, repeat the last one."""
    U = w[:N]
    return np.concatenate([U[n:], np.repeat(U[-1], n), w[N:]])


class _RTISolver:
    """Gauss-Newton RTI on the condensed problem, qpOASES, one CasADi call per solve."""

    def __init__(self, ocp: CondensedOCP, sqp_steps: int = 1) -> None:
        if sqp_steps < 1:
            raise ValueError(f"sqp_steps = {sqp_steps!r}: expected an integer >= 1")
        self.ocp = ocp
        self.sqp_steps = int(sqp_steps)
        mpc, N, Ts = ocp.mpc, ocp.N, ocp.Ts
        m = mpc.moves_per_solve
        nw = N + 1

        # Linearisation of the lateral offsets, in SX (fast to evaluate).
        Us = ca.SX.sym("U", N)
        z0s = ca.SX.sym("zeta0", NX)
        ks = ca.SX.sym("kappa", N)
        ms = ca.SX.sym("model", N + 3)  # J_eq, b_eq, k_eq, w_0..w_{N-1}
        ey = ocp.ey_of_u(Us, z0s, ks, ms)
        lin = ca.Function("ey_lin", [Us, z0s, ks, ms], [ey, ca.jacobian(ey, Us)])
        ey_sp, J_sp = lin.sparsity_out(0), lin.sparsity_out(1)
        del ey_sp
        cost_fn = ca.Function("cost", [ocp.w, ocp.p], [ocp.cost])

        # Constant Hessian of (13a): 2 (Q I + R D^T D) on the torques, 1e-6 on the slack
        # (without it the slack has no curvature; NOTES: some QP solvers then go wrong).
        D = np.eye(N) - np.eye(N, k=-1)
        H = np.zeros((nw, nw))
        H[:N, :N] = 2.0 * (mpc.Q * np.eye(N) + mpc.R * D.T @ D)
        H[N, N] = 1e-6
        H = ca.DM(H)

        # Constraint matrix: rate rows (exact, linear) and the two soft-bound blocks.
        Jsym = ca.MX.sym("J", J_sp)
        one = ca.MX.ones(N, 1)
        A_expr = ca.vertcat(
            ca.horzcat(ca.MX(ca.DM(D)), ca.MX(N, 1)),  # (13d)
            ca.horzcat(Jsym, one),  # (13e) lower, linearised
            ca.horzcat(-Jsym, one),  # (13e) upper, linearised
        )
        A_fn = ca.Function("A", [Jsym], [A_expr])
        with _quiet_stdout():
            qp = ca.conic(
                "rti_qp", "qpoases",
                {"h": H.sparsity(), "a": A_expr.sparsity()},
                {"printLevel": "none", "error_on_fail": True, "sparse": False},
            )

        w_prev = ca.MX.sym("w_prev", nw)
        p = ca.MX.sym("p", ocp.n_p)
        zeta0 = p[:NX]
        u_prev = p[NX]
        kappa = p[NX + 1:NX + 1 + N]
        lb = p[NX + 1 + N:NX + 1 + 2 * N]
        ub = p[NX + 1 + 2 * N:NX + 1 + 3 * N]
        model = p[ocp.model_slice]

        # Shift the previous plan by the moves applied since (SPEC section 9).
        U = ca.vertcat(w_prev[m:N], ca.repmat(w_prev[N - 1], m, 1))
        w = ca.vertcat(U, 0.0)
        e0 = ca.DM.zeros(N)
        e0[0] = 1.0
        gvec = ca.vertcat(-2.0 * mpc.R * u_prev * e0, mpc.M)  # linear part of (13a)
        lba_rate = mpc.dtau_min * Ts + u_prev * e0  # (13d), u_0 - u_{-1} >= dtau_min Ts
        uba_rate = mpc.dtau_max * Ts + u_prev * e0
        inf = ca.DM.inf(N)
        for _ in range(self.sqp_steps):
            ey_bar, J = lin(w[:N], zeta0, kappa, model)
            c = ey_bar - ca.mtimes(J, w[:N])  # ey(U) ~ c + J U
            sol = qp(
                h=H, g=gvec, a=A_fn(J),
                lba=ca.vertcat(lba_rate, lb - c, c - ub),  # (13e) linearised
                uba=ca.vertcat(uba_rate, inf, inf),
                lbx=ocp.lbw, ubx=ocp.ubw, x0=w,
            )
            w = sol["x"]
        Xs = ocp.rollout(zeta0, w[:N], kappa, model)
        # One output vector [w, cost, vec(X)]: each output costs microseconds of conversion.
        self._fn = ca.Function(
            "rti_step", [w_prev, p], [ca.vertcat(w, cost_fn(w, p), ca.vec(Xs))],
            ["w_prev", "p"], ["out"],
        )
        self._nw = nw
        # Warm-up call: allocates the QP memory (and its banner) now, not in the first solve.
        z = np.zeros(NX)
        z[X.VX] = 10.0
        with _quiet_stdout():
            self._fn(np.zeros(nw), ocp.pack(z, 0.0, 0.0, np.full(N, -1.0), np.full(N, 1.0)))

    def reset(self) -> None:
        """Nothing to forget here (qpOASES hot starts from its own memory)."""

    def solve(self, p: np.ndarray, w_prev: np.ndarray) -> _Result:
        """One RTI step from the previous (unshifted) plan ``w_prev``."""
        out = np.asarray(self._fn(w_prev, p)).ravel()
        nw = self._nw
        return _Result(out[:nw], float(out[nw]), self.sqp_steps, True, "",
                       out[nw + 1:].reshape(self.ocp.N + 1, NX))


class _ExactSolver:
    """IPOPT to convergence on the condensed NLP, warm-started in primal and dual."""

    def __init__(self, ocp: CondensedOCP, tol: float = 1e-8) -> None:
        self.ocp = ocp
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_bound_frac": 1e-9,
            "ipopt.warm_start_slack_bound_push": 1e-9,
            "ipopt.warm_start_slack_bound_frac": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.mu_init": 1e-6,
            "ipopt.bound_relax_factor": 0.0,
        }
        self._nlp = ca.nlpsol(
            "exact", "ipopt", {"x": ocp.w, "p": ocp.p, "f": ocp.cost, "g": ocp.g}, opts
        )
        self.reset()

    def reset(self) -> None:
        """Forget the dual warm start."""
        self._lam_x = np.zeros(self.ocp.N + 1)
        self._lam_g = np.zeros(self.ocp.g.numel())

    def solve(self, p: np.ndarray, w_prev: np.ndarray) -> _Result:
        """Solve to convergence from the shifted plan and the last duals."""
        ocp = self.ocp
        x0 = _shift(w_prev, ocp.mpc.moves_per_solve, ocp.N)
        x0[:ocp.N] = np.clip(x0[:ocp.N], ocp.lbw[:ocp.N], ocp.ubw[:ocp.N])
        N, m = ocp.N, ocp.mpc.moves_per_solve
        # Duals shifted like the primal: each block of g has one row per prediction step.
        lam_g = self._lam_g.reshape(3, N)
        lam_g = np.concatenate([lam_g[:, m:], np.repeat(lam_g[:, -1:], m, axis=1)], axis=1)
        lam_x = _shift(self._lam_x, m, N)
        sol = self._nlp(
            x0=x0, p=p, lbx=ocp.lbw, ubx=ocp.ubw, lbg=ocp.lbg, ubg=ocp.ubg,
            lam_x0=lam_x, lam_g0=lam_g.ravel(),
        )
        st = self._nlp.stats()
        ok = bool(st.get("success", False))
        w = np.asarray(sol["x"]).ravel()
        if ok:
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
        return _Result(w, float(sol["f"]), int(st.get("iter_count", 0)), ok,
                       "" if ok else str(st.get("return_status", "failed")))


class TorqueMPC:
    """Nonlinear MPC of the corrective steering torque (SPEC sections 6 and 9).

    Parameters
    ----------
    vehicle, steering : prediction-model parameters.
    mpc : OCP settings (horizon, weights, torque and rate limits, Ts, T_mpc).
    safety, road, idm : parameters of the safety boxes, the lanes and the TV prediction
        used for the lateral bounds (10).
    solver : ``"rti"`` (real-time iteration, qpOASES) or ``"exact"`` (IPOPT to convergence).
    sqp_steps : Gauss-Newton steps per solve for ``"rti"`` [-].
    fail_hook : optional callable, called once per solve; when it returns True the solver's
        output is discarded as if it had failed (fault injection). If it has a ``reset()``
        method, :meth:`reset` calls it (e.g. :class:`steerguard.sim.sensors.SolverFaults`).
    identify : whether to identify J_eq, b_eq, k_eq online and solve with the estimate.
    prediction : ``"paper"`` (the paper's (7), no driver torque) or ``"intent"`` (the
        driver's estimated torque carried over the horizon).
    identification : settings of the identifier; default the paper's values as the prior
        (``steering``) with :class:`IdentificationParams`' defaults.
    intent : settings of the intent estimator.
    probe : amplitude of the two-tone probing torque for identification [Nm], at most
        0.2; 0 (default): no probe. Used only with ``identify`` and the default
        ``identification`` (:meth:`IdentificationParams.probing`); the probe pauses while
        the plan holds any corrective torque.

    Notes
    -----
    Every :meth:`step` returns ``mpc.moves_per_solve`` moves: ``u_0`` for the first Ts,
    then ``u_1``, ...; the last one is the next solve's ``u_{-1}`` unless the observation
    reports the applied torque (SPEC section 9).
    """

    def __init__(
        self,
        vehicle: VehicleParams = VehicleParams(),
        steering: SteeringParams = SteeringParams(),
        mpc: MPCParams = MPCParams(),
        safety: SafetyParams = SafetyParams(),
        road: RoadParams = RoadParams(),
        idm: IDMParams = IDMParams(),
        solver: str = "rti",
        sqp_steps: int = 1,
        fail_hook: Callable[[], bool] | None = None,
        identify: bool = False,
        prediction: str = "paper",
        identification: IdentificationParams | None = None,
        intent: IntentParams = IntentParams(),
        probe: float = 0.0,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r}: expected one of {', '.join(SOLVERS)}")
        if prediction not in PREDICTIONS:
            raise ValueError(f"prediction = {prediction!r}: expected one of "
                             f"{', '.join(PREDICTIONS)}")
        self.identify, self.prediction = bool(identify), prediction
        # Default: learn from the probe only (none with probe = 0, so the prior is kept).
        # Learning from interventions is confounded by a driver who yields (docs/drivers.md)
        # and is available only by passing identification= explicitly.
        self.identification = (IdentificationParams.probing(steering, amplitude=probe)
                               if identification is None else identification)
        self._identifier = SteeringIdentifier(self.identification) if identify else None
        self.probe_nm = self.identification.probe_amplitude if identify else 0.0
        """Amplitude of the probing torque added to every move [Nm] (0: none)."""
        self._intent = IntentEstimator(steering, intent) if prediction == "intent" else None
        self.vehicle, self.steering, self.mpc = vehicle, steering, mpc
        self.safety, self.road, self.idm = safety, road, idm
        self.solver = solver
        self.fail_hook = fail_hook
        self.ocp = build_ocp(vehicle, steering, mpc)
        self._solver = _RTISolver(self.ocp, sqp_steps) if solver == "rti" else _ExactSolver(
            self.ocp)
        self.reset()

    def reset(self) -> None:
        """Forget the plan, the warm start and the last move (a new run)."""
        N = self.mpc.N
        self._plan = np.zeros(N + 1)
        self._remaining = 0  # real (not padded) moves left in self._plan
        self._last_move = 0.0
        self._solver.reset()
        reset_hook = getattr(self.fail_hook, "reset", None)
        if reset_hook is not None:  # a seeded fault injector restarts its sequence per run
            reset_hook()
        self._t_observed = -math.inf
        self._last_probe = 0.0
        self._model = self.steering
        self._history: list[tuple[float, float, float, float, bool, float]] = []
        if self._identifier is not None:
            self._identifier.reset()
        if self._intent is not None:
            self._intent.set_steering(self.steering)
            self._intent.reset()

    # -- estimation ----------------------------------------------------------------------

    def observe(self, t: float, theta: float, theta_dot: float, tau_c: float,
                tau_d: float = math.nan, vx: float | None = None) -> None:
        """Take one EPS measurement for the online estimators (call it at every one, e.g.
        100 Hz; a no-op when neither identification nor intent prediction is on).

        Parameters
        ----------
        t : time [s]
        theta : measured steering-wheel angle [rad]
        theta_dot : measured steering-wheel rate [rad/s]
        tau_c : corrective torque applied over the interval that ends at ``t`` [Nm]
        tau_d : driver torque from the torque sensor [Nm] (NaN when unknown)
        vx : vehicle speed [m/s], None when unknown
        """
        self._t_observed = t
        if self._identifier is not None:
            self._identifier.update(t, theta, theta_dot, tau_c, tau_d, vx)
        if self._intent is not None:
            self._intent.update(t, theta, theta_dot, tau_c, tau_d)

    @property
    def estimate(self) -> SteeringEstimate | None:
        """The identifier's current estimate; None when ``identify`` is off."""
        return None if self._identifier is None else self._identifier.estimate

    @property
    def identified(self) -> dict[str, float] | None:
        """``{"J_eq", "b_eq", "k_eq"}`` of the current estimate; None when not identifying."""
        est = self.estimate
        return None if est is None else est.as_dict()

    @property
    def history(self) -> dict[str, list]:
        """Per solve: time [s], the model's J_eq, b_eq, k_eq, whether the estimate was
        confident, and the predicted driver torque w_0 [Nm]."""
        cols = ("t", "J_eq", "b_eq", "k_eq", "confident", "w0")
        return {c: [row[i] for row in self._history] for i, c in enumerate(cols)}

    def _probe(self, t: float) -> np.ndarray:
        """Probing torque of each move of this solve [Nm] (zeros unless enabled)."""
        m = self.mpc.moves_per_solve
        if self._identifier is None or self.probe_nm == 0.0:
            return np.zeros(m)
        return np.array([self._identifier.probe_torque(t + k * self.mpc.Ts) for k in range(m)])

    def _solve_model(self, obs: Observation):
        """The model (7) and the driver torques ``w`` for this solve."""
        if self._t_observed < obs.t and (self._identifier is not None
                                       or self._intent is not None):
            # No measurement hook in this loop: learn from the observation itself.
            s = np.asarray(obs.state, dtype=float)
            self.observe(obs.t, float(s[X.THETA]), float(s[X.THETA_DOT]),
                         obs.tau_applied if math.isfinite(obs.tau_applied)
                         else self._last_move, obs.tau_d, float(s[X.VX]))
        est = self.estimate
        model = self.steering if est is None else est
        if self._intent is not None and model is not self._model:
            if (model.J_eq, model.b_eq, model.k_eq) != (self._model.J_eq, self._model.b_eq,
                                                         self._model.k_eq):
                self._intent.set_steering(model)
        self._model = model
        w = None
        if self._intent is not None:
            w = np.asarray(self._intent.predicted_driver_torque(self.mpc.N, self.mpc.Ts),
                           dtype=float)
            w = np.clip(np.where(np.isfinite(w), w, 0.0), -W_MAX, W_MAX)
        self._history.append((float(obs.t), float(model.J_eq), float(model.b_eq),
                              float(model.k_eq), bool(getattr(model, "confident", False)),
                              0.0 if w is None else float(w[0])))
        return model, w

    # -- helpers -------------------------------------------------------------------------

    def _guard(self, moves: np.ndarray, u_prev: float) -> np.ndarray:
        """Final guard: each move within the rate limit of the one before, then within the
        torque limits (the absolute limit wins); NaN becomes the previous move."""
        mp = self.mpc
        out = np.empty(len(moves))
        prev = u_prev
        for k, u in enumerate(moves):
            u = prev if not math.isfinite(u) else u
            u = min(max(u, prev + mp.dtau_min * mp.Ts), prev + mp.dtau_max * mp.Ts)  # (13d)
            u = min(max(u, mp.tau_min), mp.tau_max)  # (13c)
            out[k] = prev = u
        return out

    def _ramp(self, u_prev: float) -> np.ndarray:
        """Moves toward zero torque as fast as the rate limit (13d) allows."""
        mp = self.mpc
        out = np.empty(mp.moves_per_solve)
        prev = u_prev
        for k in range(mp.moves_per_solve):
            prev = max(prev + mp.dtau_min * mp.Ts, 0.0) if prev > 0 else min(
                prev + mp.dtau_max * mp.Ts, 0.0)
            out[k] = prev
        return out

    def _finish(self, moves: np.ndarray, u_prev: float, info: StepInfo) -> Command:
        moves = self._guard(moves, u_prev)
        self._last_move = float(moves[-1])
        return Command(moves=moves, dt=self.mpc.Ts, info=info)

    # -- the step ------------------------------------------------------------------------

    def step(self, obs: Observation) -> Command:
        """One solve: bounds, OCP, fallbacks, guard.

        Parameters
        ----------
        obs : Observation
            Measured state, curvature [1/m], targets, whether the assistance is on, and
            the torque the EPS applied last [Nm] (NaN when unknown).

        Returns
        -------
        Command
            ``mpc.moves_per_solve`` torques [Nm], each held ``mpc.Ts`` [s], and a
            :class:`~steerguard.state.StepInfo`.
        """
        mp = self.mpc
        N, m = mp.N, mp.moves_per_solve
        u_prev = obs.tau_applied if math.isfinite(obs.tau_applied) else self._last_move
        if not obs.active:  # zero torque first: switched off -> let go, within the rate limit
            self._plan = np.zeros(N + 1)
            self._remaining = 0
            self._last_probe = 0.0
            return self._finish(self._ramp(u_prev), u_prev,
                                StepInfo("inactive", message="assistance switched off"))

        zeta0 = np.asarray(obs.state, dtype=float)
        b = lateral_bounds(
            float(zeta0[X.EY]), float(zeta0[X.S]), float(zeta0[X.VX]), obs.targets, N, mp.Ts,
            self.road, self.vehicle, self.safety, self.idm,
        )
        model, w = self._solve_model(obs)
        # A probing torque (identification only, off by default) is added to the OCP's
        # moves, not planned: the OCP's u_{-1} is its own last move, without the probe. The
        # final guard then holds the sum to the limits (13c), (13d).
        probe = self._probe(float(obs.t))
        if np.any(np.abs(self._plan[:N]) > PROBE_PAUSE_NM):
            probe = np.zeros(m)  # an intervention is planned or under way: do not probe
        p = self.ocp.pack(zeta0, u_prev - self._last_probe, obs.kappa, b.ey_min[1:],
                          b.ey_max[1:], model, w)

        t0 = time.perf_counter()
        try:
            res = self._solver.solve(p, self._plan)
        except RuntimeError as exc:  # CasADi raises on a failed QP / evaluation error
            res = _Result(np.full(N + 1, np.nan), math.nan, 0, False,
                          f"solver error: {str(exc).strip().splitlines()[-1]}")
        solve_ms = 1e3 * (time.perf_counter() - t0)

        failure = ""
        if not res.ok:
            failure = res.message or "solver failed"
        elif not np.all(np.isfinite(res.w)):
            failure = "non-finite solver output"
        elif self.fail_hook is not None and self.fail_hook():
            failure = "fault injected by fail_hook"

        if not failure:
            w = res.w
            if np.any(np.abs(w[:N]) > PROBE_PAUSE_NM):
                probe = np.zeros(m)
            plan_x = res.plan_x
            if plan_x is None:
                plan_x = np.asarray(self.ocp.rollout(zeta0, w[:N], p[NX + 1:NX + 1 + N],
                                                     p[self.ocp.model_slice])).T
            self._plan, self._remaining = w.copy(), N
            info = StepInfo(
                "ok", iterations=res.iterations, cost=res.cost, slack=float(w[N]),
                solve_ms=solve_ms, ey_min=b.ey_min, ey_max=b.ey_max, plan_u=w[:N].copy(),
                plan_x=plan_x, message=res.message,
            )
            self._last_probe = float(probe[-1])
            return self._finish(w[:m] + probe, u_prev, info)

        # Fallback: the previous plan shifted by the moves applied since, while it lasts.
        self._remaining -= m
        if self._remaining >= m:
            self._plan = _shift(self._plan, m, N)
            plan_u = self._plan[:N].copy()
            plan_x = np.asarray(self.ocp.rollout(zeta0, plan_u, p[NX + 1:NX + 1 + N],
                                                 p[self.ocp.model_slice])).T
            info = StepInfo(
                "fallback-shift", iterations=res.iterations, slack=float("nan"),
                solve_ms=solve_ms, ey_min=b.ey_min, ey_max=b.ey_max, plan_u=plan_u,
                plan_x=plan_x, message=f"{failure}; applying the shifted previous plan",
            )
            self._last_probe = float(probe[-1])
            return self._finish(plan_u[:m] + probe, u_prev, info)
        self._plan = np.zeros(N + 1)
        self._remaining = 0
        self._last_probe = 0.0
        info = StepInfo(
            "fallback-ramp", iterations=res.iterations, slack=float("nan"), solve_ms=solve_ms,
            ey_min=b.ey_min, ey_max=b.ey_max,
            message=f"{failure}; no previous plan left, ramping to zero torque",
        )
        return self._finish(self._ramp(u_prev), u_prev, info)
