"""The optimal control problem (13) as a *description*, separate from the solvers built
from it (acados style; docs/equations.md section 6).

Condensed (single-shooting) form: the states are eliminated by the Euler rollout (13b), so
the decision variables are only the torques ``u_0..u_{N-1}`` and one slack ``eps``::

    w = [u_0, ..., u_{N-1}, eps]                      (N + 1 variables)
    p = [zeta_0 (8), u_{-1}, kappa_0..kappa_{N-1}, ey_min_1..ey_min_N, ey_max_1..ey_max_N]

The description is built once; the solvers in :mod:`steerguard.control.mpc` are built once
from it and are then called with new parameters ``p`` every T_mpc.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..models.augmented import euler_step
from ..params import MPCParams, SteeringParams, VehicleParams
from ..state import NX, X

__all__ = ["CondensedOCP", "build_ocp"]


@dataclass(frozen=True)
class CondensedOCP:
    """Symbolic description of (13) in condensed form, with its numeric bounds.

    All constraints are written as ``lbg <= g(w, p) <= ubg`` with *constant* ``lbg``,
    ``ubg`` (everything that changes between solves is in ``p``), and ``lbw <= w <= ubw``.
    """

    N: int
    """Horizon [steps]."""
    Ts: float
    """Model step [s]."""
    mpc: MPCParams
    """The settings the problem was built from."""
    w: ca.SX
    """Decision variables ``[u_0..u_{N-1} (Nm), eps (m)]``, shape (N+1, 1)."""
    p: ca.SX
    """Parameters, laid out as in the module docstring, shape (n_p, 1)."""
    cost: ca.SX
    """Objective (13a) [-]."""
    g: ca.SX
    """Constraints ``[u_i - u_{i-1} (N); ey_{i} + eps - ey_min_i (N); ey_max_i + eps - ey_i
    (N)]`` for i = 0..N-1 (rates) and i = 1..N (lateral bounds)."""
    lbg: np.ndarray
    """Lower bounds of ``g``."""
    ubg: np.ndarray
    """Upper bounds of ``g``."""
    lbw: np.ndarray
    """Lower bounds of ``w``: tau_min for each torque, 0 for the slack (13c), (13f)."""
    ubw: np.ndarray
    """Upper bounds of ``w``."""
    rollout: ca.Function
    """``rollout(zeta0 (8), U (N), kappa (N), model (N+3)) -> Xs (8, N+1)``: the Euler
    prediction (13b); ``model = [J_eq, b_eq, k_eq, w_0..w_{N-1}]``."""
    ey_of_u: ca.Function
    """``ey_of_u(U (N), zeta0 (8), kappa (N), model (N+3)) -> ey_1..ey_N (N)``: predicted
    lateral offsets."""
    steering: SteeringParams
    """The model (7) the problem was built with; its J_eq, b_eq, k_eq are the defaults of
    :meth:`pack`."""
    stage: ca.Function | None = None
    """``stage(zeta (8), u (1), kappa (1), eq (3)) -> zeta_next (8)``: one Euler step (13b)
    under the column torque ``u`` [Nm] (corrective plus driver), curvature ``kappa`` [1/m]
    and ``eq = [J_eq, b_eq, k_eq]`` of (7); the stage dynamics of the multiple-shooting
    solvers (:mod:`steerguard.control.stage`)."""

    @property
    def n_p(self) -> int:
        """Number of parameters [-]."""
        return self.p.numel()

    @property
    def model_slice(self) -> slice:
        """Where ``[J_eq, b_eq, k_eq, w_0..w_{N-1}]`` sits in ``p``."""
        start = NX + 1 + 3 * self.N
        return slice(start, start + 3 + self.N)

    def pack(self, zeta0, u_prev: float, kappa, ey_min, ey_max, steering=None,
             w=None) -> np.ndarray:
        """Parameter vector ``p`` from its parts.

        Parameters
        ----------
        zeta0 : array_like, shape (8,)
            Measured augmented state (13f), laid out as :class:`steerguard.state.X`.
        u_prev : float
            Input applied last, u_{-1} [Nm] (13f).
        kappa : float or array_like, shape (N,)
            Curvature per prediction step [1/m].
        ey_min, ey_max : array_like, shape (N,)
            Lateral bounds for prediction indices 1..N [m] (13e).
        steering : object with ``J_eq`` [kg m^2], ``b_eq`` [Nm s/rad], ``k_eq`` [Nm/rad], optional
            The model (7) for this solve (e.g. an online estimate); default the one built with.
        w : float or array_like, shape (N,), optional
            Driver torque added to ``u_i`` in (7) at prediction step i [Nm]; default 0.
        """
        N = self.N
        sp = self.steering if steering is None else steering
        out = np.empty(NX + 4 + 4 * N)
        out[:NX] = zeta0
        out[NX] = u_prev
        out[NX + 1:NX + 1 + N] = kappa  # a scalar or N values (broadcast as broadcast_to)
        out[NX + 1 + N:NX + 1 + 2 * N] = ey_min
        out[NX + 1 + 2 * N:NX + 1 + 3 * N] = ey_max
        j = NX + 1 + 3 * N
        out[j:j + 3] = (sp.J_eq, sp.b_eq, sp.k_eq)
        out[j + 3:] = 0.0 if w is None else w
        return out


def build_ocp(
    vehicle: VehicleParams = VehicleParams(),
    steering: SteeringParams = SteeringParams(),
    mpc: MPCParams = MPCParams(),
) -> CondensedOCP:
    """Build the condensed description of (13) once, with CasADi SX.

    Parameters
    ----------
    vehicle, steering : VehicleParams, SteeringParams, optional
        Parameter sets of the prediction model.
    mpc : MPCParams, optional
        Parameter set of the OCP (horizon [steps], Ts [s], weights, limits).

    Returns
    -------
    CondensedOCP
    """
    N, Ts = mpc.N, mpc.Ts
    U = ca.SX.sym("u", N)
    eps = ca.SX.sym("eps")
    zeta0 = ca.SX.sym("zeta0", NX)
    u_prev = ca.SX.sym("u_prev")
    kappa = ca.SX.sym("kappa", N)
    lb = ca.SX.sym("ey_min", N)
    ub = ca.SX.sym("ey_max", N)
    eq = ca.SX.sym("eq", 3)  # J_eq, b_eq, k_eq of (7)
    wd = ca.SX.sym("w", N)  # driver torque per prediction step, added to u_i in (7)
    model = ca.vertcat(eq, wd)
    # The model functions read p.J_eq, p.b_eq, p.k_eq, p.ratio: a namespace with symbols
    # serves them unchanged (one source for NumPy and CasADi).
    sp_sym = SimpleNamespace(J_eq=eq[0], b_eq=eq[1], k_eq=eq[2], ratio=steering.ratio)

    zs = [zeta0]
    for i in range(N):
        # u_i + w_i: the driver's torque enters (7) where the corrective torque does.
        zs.append(euler_step(zs[-1], U[i] + wd[i], kappa[i], Ts, vehicle, sp_sym))  # (13b)
    Xs = ca.horzcat(*zs)
    ey = Xs[X.EY, 1:].T  # ey_1..ey_N

    du = U - ca.vertcat(u_prev, U[:-1])  # u_i - u_{i-1}, i = 0..N-1
    cost = mpc.Q * ca.sumsqr(U) + mpc.R * ca.sumsqr(du) + mpc.M * eps  # (13a)
    g = ca.vertcat(
        du,  # (13d), bounded by dtau * Ts below
        ey + eps - lb,  # (13e) ey_min - eps <= ey
        ub + eps - ey,  # (13e) ey <= ey_max + eps
    )
    inf = np.inf
    lbg = np.concatenate([np.full(N, mpc.dtau_min * Ts), np.zeros(2 * N)])  # (13d), (13e)
    ubg = np.concatenate([np.full(N, mpc.dtau_max * Ts), np.full(2 * N, inf)])
    lbw = np.append(np.full(N, mpc.tau_min), 0.0)  # (13c), eps >= 0 (13f)
    ubw = np.append(np.full(N, mpc.tau_max), inf)  # (13c)

    zk, uk, kk = ca.SX.sym("zeta", NX), ca.SX.sym("u"), ca.SX.sym("kappa")
    stage = ca.Function("stage", [zk, uk, kk, eq], [euler_step(zk, uk, kk, Ts, vehicle, sp_sym)],
                        ["zeta", "u", "kappa", "eq"], ["zeta_next"])  # (13b), one step
    rollout = ca.Function("rollout", [zeta0, U, kappa, model], [Xs],
                          ["zeta0", "U", "kappa", "model"], ["X"])
    ey_of_u = ca.Function("ey_of_u", [U, zeta0, kappa, model], [ey],
                          ["U", "zeta0", "kappa", "model"], ["ey"])
    return CondensedOCP(
        N=N,
        Ts=Ts,
        mpc=mpc,
        w=ca.vertcat(U, eps),
        p=ca.vertcat(zeta0, u_prev, kappa, lb, ub, model),
        cost=cost,
        g=g,
        lbg=lbg,
        ubg=ubg,
        lbw=lbw,
        ubw=ubw,
        rollout=rollout,
        ey_of_u=ey_of_u,
        steering=steering,
        stage=stage,
    )
