"""The torque-based steering-assistance NMPC (docs/equations.md sections 6 and 9).

Two solvers are built once from the one description of (13) in :mod:`.ocp`:

- ``"rti"``: real-time iteration. One (or ``sqp_steps``) Gauss-Newton SQP step(s) on the
  condensed problem with qpOASES; the shift of the previous plan, the rollout, the
  linearisation of e_y(U) and the QP are one CasADi ``Function``, so Python is crossed once
  per solve. The Hessian is constant because the cost (13a) is quadratic.
- ``"exact"``: IPOPT to convergence on the condensed NLP, warm-started in primal and dual.

:class:`TorqueMPC` owns the warm start, the shift, the fallbacks and a final guard that
clips every move to the torque and rate limits, whatever the solver returned.

Adapting to the driver: an :class:`~.adaptation.Adaptation` (the ``adaptation``
argument) gives every solve its model (7), J_eq, b_eq, k_eq identified online, and the
driver's predicted torque ``w_i`` of (7'), and adds its probing torque to the moves. Both
are OCP *parameters*, so neither rebuilds anything. A loop that has every measurement
(about 100 Hz) passes it to :meth:`TorqueMPC.observe`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..docfill import fill_doc
from ..params import IDMParams, MPCParams, RoadParams, SafetyParams, SteeringParams, VehicleParams
from ..state import NX, Command, Observation, StepInfo, X, eps_sample_doc
from .adaptation import PREDICTIONS, Adaptation
from .base import UNGUARDED, Controller, ControllerReport
from .constraints import lateral_bounds
from .fallback import MoveGuard, SolveResult, WarmPlan, attempt_solve, shift_plan
from .identification import SteeringEstimate
from .ocp import CondensedOCP, build_ocp
from .rti import CondensedRTI, quiet_stdout
from .stage import StageFatrop, StageRTI

__all__ = ["TorqueMPC", "SOLVERS", "PREDICTIONS"]

SOLVERS = ("rti", "exact", "rti-daqp", "rti-qrqp", "gn", "sqp", "rti-hpipm", "gn-hpipm",
           "fatrop")
"""Names of the solvers :class:`TorqueMPC` can be built with: ``"rti"`` (qpOASES),
``"rti-daqp"`` and ``"rti-qrqp"`` (the same RTI on DAQP or qrqp, see :data:`.rti.QP_PLUGINS`),
``"exact"`` (IPOPT), ``"gn"`` (Gauss-Newton SQP on qpOASES, ``GN_STEPS`` steps in one
CasADi call, checked for convergence) and ``"sqp"`` (CasADi's SQP method on qpOASES), the
last three to convergence; ``"rti-hpipm"`` and ``"gn-hpipm"``: the RTI and the converged
Gauss-Newton SQP on the stage-structured (multiple-shooting) QP, solved by HPIPM, and
``"fatrop"``, the stage-structured interior-point NLP solver, to convergence
(:mod:`.stage`)."""

GN_STEPS = 4
"""Gauss-Newton steps per solve of the ``"gn"`` solver [-]."""
GN_STEP_TOL = 1e-9
"""The ``"gn"`` solve has converged when its last step moves no torque by more than this
[Nm]; otherwise it counts as failed (fallback)."""

_RTI_PLUGINS = {"rti": "qpoases", "rti-daqp": "daqp", "rti-qrqp": "qrqp"}

PROBE_PAUSE_NM = 0.05
"""The identification probe pauses while the plan holds a corrective torque above this
[Nm] (the intervention is not disturbed, and its data are not used anyway)."""


def _rti_solver(ocp: CondensedOCP, sqp_steps: int = 1, qp_plugin: str = "qpoases",
                step_tol: float | None = None, name: str = "rti") -> CondensedRTI:
    """Gauss-Newton RTI on the condensed problem (13), one CasADi call per solve, with the
    QP plugin ``qp_plugin`` (qpOASES by default); ``step_tol``: see :class:`CondensedRTI`."""
    mpc, N, Ts = ocp.mpc, ocp.N, ocp.Ts

    # Linearisation of the lateral offsets, in SX (fast to evaluate).
    Us = ca.SX.sym("U", N)
    z0s = ca.SX.sym("zeta0", NX)
    ks = ca.SX.sym("kappa", N)
    ms = ca.SX.sym("model", N + 3)  # J_eq, b_eq, k_eq, w_0..w_{N-1}
    ey = ocp.ey_of_u(Us, z0s, ks, ms)
    lin = ca.Function("ey_lin", [Us, z0s, ks, ms], [ey, ca.jacobian(ey, Us)])
    cost_fn = ca.Function("cost", [ocp.w, ocp.p], [ocp.cost])

    # p = [zeta_0, u_{-1}, kappa, ey_min, ey_max, model] (see .ocp)
    def zeta0(p):
        return p[:NX]

    def kappa(p):
        return p[NX + 1:NX + 1 + N]

    def model(p):
        return p[ocp.model_slice]

    z = np.zeros(NX)
    z[X.VX] = 10.0
    return CondensedRTI(
        name, N=N, moves_per_solve=mpc.moves_per_solve, n_p=ocp.n_p,
        Q=mpc.Q, R=mpc.R, M=mpc.M, du_min=mpc.dtau_min * Ts, du_max=mpc.dtau_max * Ts,
        lbw=ocp.lbw, ubw=ocp.ubw, linearisation=lin,
        args=lambda p: (zeta0(p), kappa(p), model(p)),
        u_prev=lambda p: p[NX],
        bounds=lambda p: (p[NX + 1 + N:NX + 1 + 2 * N], p[NX + 1 + 2 * N:NX + 1 + 3 * N]),
        cost=cost_fn,
        rollout=lambda w, p: ocp.rollout(zeta0(p), w[:N], kappa(p), model(p)),
        n_state=NX, warmup_p=ocp.pack(z, 0.0, 0.0, np.full(N, -1.0), np.full(N, 1.0)),
        sqp_steps=sqp_steps, qp_plugin=qp_plugin, step_tol=step_tol,
    )


class _ExactSolver:
    """IPOPT to convergence on the condensed NLP, warm-started in primal and dual; with
    ``method="sqp"`` CasADi's SQP method on qpOASES instead (active set: a warm-started
    solve takes one or two QPs)."""

    def __init__(self, ocp: CondensedOCP, tol: float = 1e-8, method: str = "ipopt") -> None:
        self.ocp = ocp
        if method == "sqp":
            with quiet_stdout():  # qpOASES' banner
                self._nlp = ca.nlpsol("sqp", "sqpmethod", {"x": ocp.w, "p": ocp.p,
                                                           "f": ocp.cost, "g": ocp.g},
                                      _SQP_OPTIONS)
            self._g = ca.Function("g", [ocp.w, ocp.p], [ocp.g])
            self.method, self._called = method, False
            self.reset()
            return
        self.method = method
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

    def solve(self, p: np.ndarray, w_prev: np.ndarray) -> SolveResult:
        """Solve to convergence from the shifted plan and the last duals."""
        ocp = self.ocp
        x0 = shift_plan(w_prev, ocp.mpc.moves_per_solve, ocp.N)
        x0[:ocp.N] = np.clip(x0[:ocp.N], ocp.lbw[:ocp.N], ocp.ubw[:ocp.N])
        N, m = ocp.N, ocp.mpc.moves_per_solve
        # Duals shifted like the primal: each block of g has one row per prediction step.
        lam_g = self._lam_g.reshape(3, N)
        lam_g = np.concatenate([lam_g[:, m:], np.repeat(lam_g[:, -1:], m, axis=1)], axis=1)
        lam_x = shift_plan(self._lam_x, m, N)
        args = dict(x0=x0, p=p, lbx=ocp.lbw, ubx=ocp.ubw, lbg=ocp.lbg, ubg=ocp.ubg,
                    lam_x0=lam_x, lam_g0=lam_g.ravel())
        if self.method == "sqp" and not self._called:
            with quiet_stdout():  # qpOASES prints its banner on the first call too
                sol = self._nlp(**args)
            self._called = True
        else:
            sol = self._nlp(**args)
        st = self._nlp.stats()
        ok = bool(st.get("success", False))
        w = np.asarray(sol["x"]).ravel()
        if (not ok and self.method == "sqp"
                and st.get("return_status") == "Search_Direction_Becomes_Too_Small"):
            # The SQP step fell below min_step_size: the iterate is a fixed point of the
            # iteration (e.g. a warm start that is already optimal). Converged if feasible.
            g = np.asarray(self._g(w, p)).ravel()
            viol = max(float(np.max(ocp.lbg - g)), float(np.max(g - ocp.ubg)),
                       float(np.max(ocp.lbw - w)), float(np.max(w - ocp.ubw)))
            ok = viol <= 1e-8
        if ok:
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
        return SolveResult(w, float(sol["f"]), int(st.get("iter_count", 0)), ok,
                       "" if ok else str(st.get("return_status", "failed")))


_SQP_OPTIONS = {
    "qpsol": "qpoases",
    "qpsol_options": {"printLevel": "none", "sparse": False, "error_on_fail": False},
    "print_header": False, "print_iteration": False, "print_status": False,
    "print_time": False, "tol_pr": 1e-9, "tol_du": 1e-9, "max_iter": 50,
    "error_on_fail": False,
}
"""Options of the ``"sqp"`` solver (CasADi ``sqpmethod``)."""


@fill_doc(unguarded=UNGUARDED)
class TorqueMPC(Controller):
    """Nonlinear MPC of the corrective steering torque (docs/equations.md sections 6 and 9).

    {unguarded}

    Parameters
    ----------
    vehicle, steering : VehicleParams, SteeringParams, optional
        Prediction-model parameters.
    mpc : MPCParams, optional
        OCP settings (horizon [steps], weights, torque [Nm] and rate [Nm/s] limits, Ts and
        T_mpc [s]).
    safety, road, idm : SafetyParams, RoadParams, IDMParams, optional
        Parameters of the safety boxes, the lanes and the TV prediction used for the
        lateral bounds (10).
    solver : str, optional
        ``"rti"`` (real-time iteration, qpOASES), ``"rti-daqp"``, ``"rti-qrqp"`` (the same
        on DAQP, qrqp), ``"exact"`` (IPOPT to convergence), ``"gn"`` (Gauss-Newton SQP to
        convergence, one CasADi call), ``"sqp"`` (SQP on qpOASES to convergence),
        ``"rti-hpipm"`` or ``"gn-hpipm"`` (RTI or converged Gauss-Newton on the
        stage-structured QP, HPIPM), ``"fatrop"`` (fatrop to convergence on the
        stage-structured NLP); see :data:`SOLVERS`.
    sqp_steps : int, optional
        Gauss-Newton steps per solve for the ``"rti*"`` solvers [-].
    fail_hook : callable, optional
        Called once per solve; when it returns True the solver's output is discarded as if
        it had failed (fault injection). If it has a ``reset()`` method, :meth:`reset`
        calls it (e.g. :class:`steerguard.sim.sensors.SolverFaults`).
    adaptation : Adaptation, optional
        What the controller learns online (identifier, intent estimator, probe), e.g.
        :func:`~.adaptation.make_adaptation`; default ``Adaptation()``, the paper's model
        (7) with no driver torque. One per controller: :meth:`reset` resets it.

    Notes
    -----
    Every :meth:`step` returns ``mpc.moves_per_solve`` moves: ``u_0`` for the first Ts,
    then ``u_1``, ...; the last one is the next solve's ``u_{-1}`` unless the observation
    reports the applied torque (docs/equations.md section 9).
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
        adaptation: Adaptation | None = None,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r}: expected one of {', '.join(SOLVERS)}")
        self.adaptation = Adaptation() if adaptation is None else adaptation
        self.vehicle, self.steering, self.mpc = vehicle, steering, mpc
        self.safety, self.road, self.idm = safety, road, idm
        self.solver = solver
        self.kind = solver
        self.fail_hook = fail_hook
        self.ocp = build_ocp(vehicle, steering, mpc)
        if solver in _RTI_PLUGINS:
            self._solver = _rti_solver(self.ocp, sqp_steps, _RTI_PLUGINS[solver])
        elif solver == "gn":
            self._solver = _rti_solver(self.ocp, max(sqp_steps, GN_STEPS), step_tol=GN_STEP_TOL)
        elif solver == "rti-hpipm":
            self._solver = StageRTI(self.ocp, sqp_steps=sqp_steps)
        elif solver == "gn-hpipm":
            self._solver = StageRTI(self.ocp, "gn_hpipm", max(sqp_steps, GN_STEPS),
                                    step_tol=GN_STEP_TOL)
        elif solver == "fatrop":
            self._solver = StageFatrop(self.ocp)
        else:
            self._solver = _ExactSolver(self.ocp, method="sqp" if solver == "sqp" else "ipopt")
        self._moves = MoveGuard(mpc)
        self._plan = WarmPlan(mpc.N, mpc.moves_per_solve)
        self.reset()

    def reset(self) -> None:
        """Forget the plan, the warm start and the last move (a new run)."""
        self._plan.clear()
        self._moves.reset()
        self._solver.reset()  # RTI: a fresh QP memory, so that runs are bit-identical
        reset_hook = getattr(self.fail_hook, "reset", None)
        if reset_hook is not None:  # a seeded fault injector restarts its sequence per run
            reset_hook()
        self._last_probe = 0.0
        self.adaptation.reset(self.steering)

    # -- the adaptation, for the loop and the run log -------------------------------------

    @eps_sample_doc
    def observe(self, t: float, theta: float, theta_dot: float, tau_c: float,
                tau_d: float = math.nan, vx: float | None = None) -> None:
        """Take one EPS measurement for the online estimators (call it at every one, e.g.
        100 Hz; a no-op when the adaptation adapts nothing): :meth:`Adaptation.observe`.

        Parameters
        ----------
        {eps_sample}
        """
        self.adaptation.observe(t, theta, theta_dot, tau_c, tau_d, vx)

    @property
    def prediction(self) -> str:
        """The prediction model, ``"paper"`` or ``"intent"`` (:data:`PREDICTIONS`)."""
        return self.adaptation.prediction

    @property
    def probe_nm(self) -> float:
        """Amplitude of the probing torque added to every move [Nm] (0: none)."""
        return self.adaptation.probe_nm

    @property
    def estimate(self) -> SteeringEstimate | None:
        """The identifier's current estimate; None when not identifying."""
        return self.adaptation.estimate

    @property
    def identified(self) -> dict[str, float] | None:
        """``{"J_eq", "b_eq", "k_eq"}`` of the current estimate; None when not identifying."""
        return self.adaptation.identified

    def report(self) -> ControllerReport:
        """Kind (the solver), prediction model, final estimate, probe and model history."""
        return ControllerReport(self.kind, prediction=self.prediction,
                                identified=self.identified, probe_nm=float(self.probe_nm),
                                history=self.history)

    @property
    def history(self) -> dict[str, list]:
        """Per solve: time [s], the model's J_eq, b_eq, k_eq, whether the estimate was
        confident, and the predicted driver torque w0 [Nm]."""
        return self.adaptation.history

    # -- the step ------------------------------------------------------------------------

    def _bounds(self, zeta0: np.ndarray, obs: Observation):
        """The lateral bounds (10) of this solve (a subclass may choose other bounds).

        Parameters
        ----------
        zeta0 : numpy.ndarray
            Measured state, laid out as :class:`~steerguard.state.X`.
        obs : Observation
            The observation of the solve (its targets).
        """
        return lateral_bounds(
            float(zeta0[X.EY]), float(zeta0[X.S]), float(zeta0[X.VX]), obs.targets,
            self.mpc.N, self.mpc.Ts, self.road, self.vehicle, self.safety, self.idm,
        )

    def step(self, obs: Observation) -> Command:
        """One solve: bounds, OCP, fallbacks, guard (the :meth:`Controller.step` protocol:
        ``mpc.moves_per_solve`` torques [Nm], each held ``mpc.Ts`` [s])."""
        mp = self.mpc
        N, m = mp.N, mp.moves_per_solve
        u_prev = self._moves.previous(obs)
        if not obs.active:  # zero torque first: switched off -> let go, within the rate limit
            self._plan.clear()
            self._last_probe = 0.0
            return self._moves.switched_off(u_prev)

        zeta0 = np.asarray(obs.state, dtype=float)
        b = self._bounds(zeta0, obs)
        model, w = self.adaptation.model(obs, u_prev, N, mp.Ts)
        # A probing torque (identification only, off by default) is added to the OCP's
        # moves, not planned: the OCP's u_{-1} is its own last move, without the probe. The
        # final guard then holds the sum to the limits (13c), (13d).
        probe = self.adaptation.probe_moves(float(obs.t), m, mp.Ts)
        if np.abs(self._plan.w[:N]).max() > PROBE_PAUSE_NM:  # (NaN: False, as np.any)
            probe = np.zeros(m)  # an intervention is planned or under way: do not probe
        # kappa_i: measured (constant road) or from the map at the predicted s_i (profile).
        kap = obs.kappa if self.road.profile is None else b.kappa[:N]
        p = self.ocp.pack(zeta0, u_prev - self._last_probe, kap, b.ey_min[1:],
                          b.ey_max[1:], model, w)

        res, solve_ms, failure = attempt_solve(self._solver.solve, p, self._plan.w,
                                               self.fail_hook)
        if not failure:
            w = res.w
            if np.abs(w[:N]).max() > PROBE_PAUSE_NM:
                probe = np.zeros(m)
            plan_x = res.plan_x
            if plan_x is None:
                plan_x = np.asarray(self.ocp.rollout(zeta0, w[:N], p[NX + 1:NX + 1 + N],
                                                     p[self.ocp.model_slice])).T
            self._plan.accept(w)
            info = StepInfo(
                "ok", iterations=res.iterations, cost=res.cost, slack=float(w[N]),
                solve_ms=solve_ms, ey_min=b.ey_min, ey_max=b.ey_max, plan_u=w[:N].copy(),
                plan_x=plan_x, message=res.message,
            )
            self._last_probe = float(probe[-1])
            return self._moves.finish(w[:m] + probe, u_prev, info)

        # Fallback: the previous plan shifted by the moves applied since, while it lasts.
        if self._plan.fall_back():
            plan_u = self._plan.w[:N].copy()
            plan_x = np.asarray(self.ocp.rollout(zeta0, plan_u, p[NX + 1:NX + 1 + N],
                                                 p[self.ocp.model_slice])).T
            info = StepInfo(
                "fallback-shift", iterations=res.iterations, slack=float("nan"),
                solve_ms=solve_ms, ey_min=b.ey_min, ey_max=b.ey_max, plan_u=plan_u,
                plan_x=plan_x, message=f"{failure}; applying the shifted previous plan",
            )
            self._last_probe = float(probe[-1])
            return self._moves.finish(plan_u[:m] + probe, u_prev, info)
        self._last_probe = 0.0
        info = StepInfo(
            "fallback-ramp", iterations=res.iterations, slack=float("nan"), solve_ms=solve_ms,
            ey_min=b.ey_min, ey_max=b.ey_max,
            message=f"{failure}; no previous plan left, ramping to zero torque",
        )
        return self._moves.ramp(u_prev, info)
