"""Baseline: a steering-*angle* MPC followed by a low-level torque loop.

This is the architecture the paper argues against (Gray et al. 2013, as cited by Ercan et
al.: "the authors use a low-level controller to calculate corrective torque reference. This
controller needs to be tuned so that the magnitude and rate of the corrective torque feels
comfortable"). It exists so that a comparison can show what planning the torque itself buys.

Upper level: minimal-intervention MPC in the angle domain
    The same bicycle model (1)-(4) (:func:`steerguard.models.bicycle_rhs`, one source) with
    the road-wheel angle as input, the same soft lateral bounds (10), (13e) from
    :func:`steerguard.control.constraints.lateral_bounds`, the same horizon and Ts. Written
    in the correction ``v_i = delta_i - delta_drv``, where ``delta_drv`` is the driver's own
    road-wheel angle held over the horizon::

        min  sum_i Q v_i^2 + R (v_i - v_{i-1})^2 + M eps                    (13a) in angle
        s.t. xi_{i+1} = xi_i + Ts f(xi_i, delta_drv + v_i, kappa_i)           (13b), (1)-(4)
             |v_i| <= AngleMPCParams.dv_max                                  (13c) in angle
             |v_i - v_{i-1}| <= AngleMPCParams.ddelta_max Ts                 (13d) in angle
             ey_min,i+1 - eps <= ey_i+1 <= ey_max,i+1 + eps, eps >= 0        (13e), (13f)

    so that when the driver's motion is safe the optimum is ``v = 0``: no intervention.
    ``delta_drv`` is estimated as the measured angle less the steady deflection the last
    applied torque causes on the arms per (7): ``(theta - tau_applied / k_eq) / i_s``
    (without this the MPC would take its own push for the driver's wish and let go every
    other solve). Solved like :class:`~steerguard.control.mpc.TorqueMPC`'s ``"rti"``:
    condensed single shooting, one Gauss-Newton step, qpOASES, the shift, rollout,
    linearisation and QP in one CasADi ``Function``.

Lower level: the torque loop (the part the paper criticises)
    ``tau_k = Kp (theta_ref,k - theta_k) + Kd (theta_ref_dot,k - theta_dot_k)`` with
    ``theta_ref,k = i_s delta_k`` from the angle plan and ``theta_ref_dot,k`` its difference
    per Ts, once per move (Ts = 0.1 s), then clipped to the torque and rate limits of
    :class:`~steerguard.params.MPCParams` (+-5 Nm, +-5 Nm/s). It acts only while the plan
    corrects the driver (``|v_0| > deadband``); otherwise it ramps to zero torque. No
    static feed-forward: the one (7) suggests, ``k_eq theta_ref``, assumes the arms hold
    the wheel at zero; around the driver's own angle it is ``k_eq (theta_ref - theta_drv)``,
    which is the P term with Kp = k_eq, so Kp includes it.

    A production low-level loop runs on the EPS ECU at 1 kHz on the measured angle. The
    controller protocol here gives one measurement per solve (T_mpc = 0.2 s), so the loop
    is evaluated at the moves' rate: the first move on the measured state, the later ones
    on the state the column model (7) (arms around ``theta_drv``) predicts under the
    torques before. Its gains are held modest for that reason (a 10 Hz sampled PD on a
    J = 0.5 kg m^2 column goes unstable near Kp = 60 Nm/rad); a faster loop could track more
    stiffly, and would saturate the rate limit sooner still.

Tuning (defaults)
    Q, R = 1e5 [1/rad^2]: the torque MPC's Q = R = 10 [1/Nm^2] mapped through the steady
    state of (7), ``delta = tau / (k_eq i_s)`` (1 Nm <-> 0.01 rad), so both MPCs weigh an
    intervention alike; M = 1e4 as in Table 3. ``dv_max`` = 0.05 rad and ``ddelta_max`` =
    0.05 rad/s are what 5 Nm and 5 Nm/s give on those arms in steady state: the angle plan
    asks, in steady state, only for what the torque limits can deliver. Kp = 20 Nm/rad,
    Kd = 2 Nm s/rad: a well-damped column (about 0.7 with b_eq) that tracks 76 % of a step
    in steady state; the deadband 1e-3 rad road-wheel (0.9 deg at the steering wheel).

``StepInfo.plan_u`` holds *torques* [Nm]: the low-level loop's torques along the angle
plan, predicted with (7), so logs and plots read the same unit for every controller; the
moves are its first ``T_mpc / Ts`` entries. ``plan_x`` is the 8-state layout of
:class:`~steerguard.state.X` with ``theta = i_s delta`` of the angle plan and
``theta_dot`` its difference per Ts.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..docfill import fill_doc
from ..models.bicycle import bicycle_rhs
from ..params import (
    AngleMPCParams,
    IDMParams,
    MPCParams,
    RoadParams,
    SafetyParams,
    SteeringParams,
    VehicleParams,
)
from ..state import NX, NXI, Command, Observation, StepInfo, X
from .base import UNGUARDED, Controller
from .constraints import lateral_bounds
from .fallback import MoveGuard, WarmPlan, attempt_solve, guard_moves, ramp_to_zero
from .rti import CondensedRTI

__all__ = ["AngleMPCParams", "AngleMPC"]


class _AngleRTI(CondensedRTI):
    """One Gauss-Newton RTI step on the condensed angle problem (:mod:`.rti`).

    ``w = [v_0..v_{N-1}, eps]``; ``p = [xi_0 (6), delta_drv, v_{-1}, kappa (N), ey_min_1..N,
    ey_max_1..N]``; ``plan_x`` of a solve is xi only.
    """

    def __init__(self, vehicle: VehicleParams, mpc: MPCParams, ap: AngleMPCParams,
                 sqp_steps: int = 1) -> None:
        N, Ts = mpc.N, mpc.Ts
        self.n_p = NXI + 2 + 3 * N

        # Condensed rollout (13b) with the angle as input, SX.
        V = ca.SX.sym("v", N)
        xi0 = ca.SX.sym("xi0", NXI)
        d_drv = ca.SX.sym("delta_drv")
        kap = ca.SX.sym("kappa", N)
        xs = [xi0]
        for i in range(N):
            xs.append(xs[-1] + Ts * bicycle_rhs(xs[-1], d_drv + V[i], kap[i], vehicle))  # (13b)
        XI = ca.horzcat(*xs)
        ey = XI[X.EY, 1:].T
        self.rollout = ca.Function("angle_rollout", [xi0, d_drv, V, kap], [XI])
        lin = ca.Function("angle_ey_lin", [V, xi0, d_drv, kap], [ey, ca.jacobian(ey, V)])

        k0 = NXI + 2

        def args(p):  # xi_0, delta_drv, kappa
            return p[:NXI], p[NXI], p[k0:k0 + N]

        def cost(w, p):  # (13a) in angle
            Vw, v_prev = w[:N], p[NXI + 1]
            return (ap.Q * ca.sumsqr(Vw) + ap.R * ca.sumsqr(Vw - ca.vertcat(v_prev, Vw[:-1]))
                    + ap.M * w[N])

        def rollout(w, p):
            xi, dd, kappa = args(p)
            return self.rollout(xi, dd, w[:N], kappa)

        rate = ap.ddelta_max * Ts
        z = np.zeros(self.n_p)
        z[X.VX] = 10.0
        z[k0 + N:k0 + 2 * N], z[k0 + 2 * N:] = -1.0, 1.0
        super().__init__(
            "angle_rti", N=N, moves_per_solve=mpc.moves_per_solve, n_p=self.n_p,
            Q=ap.Q, R=ap.R, M=ap.M, du_min=-rate, du_max=rate,  # (13d) in angle
            lbw=np.append(np.full(N, -ap.dv_max), 0.0),  # (13c) in angle, eps >= 0
            ubw=np.append(np.full(N, ap.dv_max), np.inf),
            linearisation=lin, args=args, u_prev=lambda p: p[NXI + 1],
            bounds=lambda p: (p[k0 + N:k0 + 2 * N], p[k0 + 2 * N:k0 + 3 * N]),
            cost=cost, rollout=rollout, n_state=NXI, warmup_p=z, sqp_steps=sqp_steps,
        )

    def pack(self, xi0, delta_drv: float, v_prev: float, kappa, ey_min, ey_max) -> np.ndarray:
        """Parameter vector from its parts (see the class docstring)."""
        N = self.N
        out = np.empty(self.n_p)
        out[:NXI] = xi0
        out[NXI] = delta_drv
        out[NXI + 1] = v_prev
        k0 = NXI + 2
        out[k0:k0 + N] = np.broadcast_to(kappa, (N,))
        out[k0 + N:k0 + 2 * N] = ey_min
        out[k0 + 2 * N:] = ey_max
        return out


@fill_doc(unguarded=UNGUARDED)
class AngleMPC(Controller):
    """Angle MPC plus low-level torque loop: the baseline the paper argues against
    (module docstring). Unguarded: see the Notes.

    Parameters
    ----------
    vehicle, steering : VehicleParams, SteeringParams, optional
        Prediction-model parameters (steering: ratio i_s and the column (7) the low-level
        loop predicts with).
    mpc : MPCParams, optional
        Horizon [steps], Ts and T_mpc [s], and the torque [Nm] and torque-rate [Nm/s]
        limits of the output.
    safety, road, idm : SafetyParams, RoadParams, IDMParams, optional
        The lateral bounds (10), as for :class:`TorqueMPC`.
    angle : AngleMPCParams, optional
        Settings of the angle MPC and the torque loop.
    sqp_steps : int, optional
        Gauss-Newton steps per solve [-].
    fail_hook : callable, optional
        Called once per solve; when it returns True the solver's output is discarded as if
        it had failed (fault injection).

    Notes
    -----
    {unguarded}

    Implements the controller protocol like :class:`TorqueMPC`: ``mpc.moves_per_solve``
    torques per step, each held ``mpc.Ts``, within the torque and rate limits whatever the
    solver did; on a solver failure the previous angle plan, shifted, while it lasts, then a
    ramp to zero torque.
    """

    kind = "angle-mpc"

    def __init__(self, vehicle: VehicleParams = VehicleParams(),
                 steering: SteeringParams = SteeringParams(), mpc: MPCParams = MPCParams(),
                 safety: SafetyParams = SafetyParams(), road: RoadParams = RoadParams(),
                 idm: IDMParams = IDMParams(), angle: AngleMPCParams = AngleMPCParams(),
                 sqp_steps: int = 1, fail_hook: Callable[[], bool] | None = None) -> None:
        self.vehicle, self.steering, self.mpc = vehicle, steering, mpc
        self.safety, self.road, self.idm, self.angle = safety, road, idm, angle
        self.fail_hook = fail_hook
        self._solver = _AngleRTI(vehicle, mpc, angle, sqp_steps)
        self._moves = MoveGuard(mpc)
        self._plan = WarmPlan(mpc.N, mpc.moves_per_solve)  # [v_0..v_{N-1}, eps] [rad, m]
        self.reset()

    def reset(self) -> None:
        """Forget the plan, the warm start and the last move (a new run)."""
        self._plan.clear()
        self._moves.reset()
        self._solver.reset()  # a fresh QP memory, so that runs are bit-identical

    # -- the low-level torque loop -------------------------------------------------------

    def _torque_loop(self, theta_ref: np.ndarray, theta: float, theta_dot: float,
                     theta_drv: float, u_prev: float, direction: float) -> np.ndarray:
        """Torques of the PD loop along ``theta_ref`` (one per Ts) [Nm], each clipped by
        the guard; the column between moves is predicted by (7) around ``theta_drv``.
        ``direction`` is the sign of the plan's correction (for ``one_sided``)."""
        ap, sp, mp = self.angle, self.steering, self.mpc
        h = mp.Ts / ap.substeps
        out = np.empty(theta_ref.size)
        th, thd, prev, ref_prev = theta, theta_dot, u_prev, theta
        for k, ref in enumerate(theta_ref):
            ref_dot = (ref - ref_prev) / mp.Ts
            tau = ap.Kp * (ref - th) + ap.Kd * (ref_dot - thd)
            if ap.one_sided and tau * direction < 0.0:
                tau = 0.0
            tau = guard_moves(np.array([tau]), prev, mp)[0]
            out[k] = prev = tau
            ref_prev = ref
            for _ in range(ap.substeps):  # (7), the arms around the driver's angle
                thdd = (tau - sp.b_eq * thd - sp.k_eq * (th - theta_drv)) / sp.J_eq
                th, thd = th + h * thd, thd + h * thdd
        return out

    # -- the step ------------------------------------------------------------------------

    def step(self, obs: Observation) -> Command:
        """One solve of the angle MPC, then the torque loop along its plan (the
        :meth:`Controller.step` protocol; ``plan_u`` of the info is in Nm, see the module
        docstring)."""
        mp, ap, sp = self.mpc, self.angle, self.steering
        N, m = mp.N, mp.moves_per_solve
        u_prev = self._moves.previous(obs)
        if not obs.active:  # zero torque first: switched off -> let go, within the rate limit
            self._plan.clear()
            return self._moves.switched_off(u_prev)

        zeta0 = np.asarray(obs.state, dtype=float)
        theta, theta_dot = float(zeta0[X.THETA]), float(zeta0[X.THETA_DOT])
        # The driver's own angle: the measured one less what our torque deflects (7).
        push = u_prev / sp.k_eq if ap.compensate_torque and sp.k_eq > 0 else 0.0
        theta_drv = theta - push
        delta_drv = theta_drv / sp.ratio
        v_prev = (theta - theta_drv) / sp.ratio
        b = lateral_bounds(
            float(zeta0[X.EY]), float(zeta0[X.S]), float(zeta0[X.VX]), obs.targets, N, mp.Ts,
            self.road, self.vehicle, self.safety, self.idm,
        )
        kap = obs.kappa if self.road.profile is None else b.kappa[:N]  # map: kappa(s_i)
        p = self._solver.pack(zeta0[:NXI], delta_drv, v_prev, kap, b.ey_min[1:],
                              b.ey_max[1:])
        kappa = p[NXI + 2:NXI + 2 + N]

        res, solve_ms, failure = attempt_solve(self._solver.solve, p, self._plan.w,
                                               self.fail_hook)

        if not failure:
            self._plan.accept(res.w)
            V, xi_plan, status = res.w[:N], res.plan_x, "ok"
            kw = dict(iterations=res.iterations, cost=res.cost, slack=float(res.w[N]),
                      message=res.message)
        else:
            if not self._plan.fall_back():
                info = StepInfo(
                    "fallback-ramp", iterations=res.iterations, slack=math.nan,
                    solve_ms=solve_ms, ey_min=b.ey_min, ey_max=b.ey_max,
                    message=f"{failure}; no previous plan left, ramping to zero torque")
                return self._moves.ramp(u_prev, info)
            V = self._plan.w[:N].copy()
            xi_plan = np.asarray(self._solver.rollout(zeta0[:NXI], delta_drv, V, kappa)).T
            status = "fallback-shift"
            kw = dict(iterations=res.iterations, slack=math.nan,
                      message=f"{failure}; applying the shifted previous plan")

        theta_ref = theta_drv + sp.ratio * V  # i_s delta_i, delta_i = delta_drv + v_i
        if abs(V[0]) > ap.deadband:
            plan_u = self._torque_loop(theta_ref, theta, theta_dot, theta_drv, u_prev,
                                       math.copysign(1.0, V[0]))
        else:  # the plan does not correct the driver now: no torque
            plan_u = ramp_to_zero(u_prev, N, mp)
        plan_x = np.empty((N + 1, NX))
        plan_x[:, :NXI] = xi_plan
        plan_x[0, X.THETA:] = theta, theta_dot
        plan_x[1:, X.THETA] = theta_ref
        plan_x[1:, X.THETA_DOT] = np.diff(np.concatenate([[theta], theta_ref])) / mp.Ts
        info = StepInfo(status, solve_ms=solve_ms, ey_min=b.ey_min, ey_max=b.ey_max,
                        plan_u=plan_u, plan_x=plan_x, **kw)
        return self._moves.finish(plan_u[:m], u_prev, info)

