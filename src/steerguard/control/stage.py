"""Stage-structured (multiple-shooting) solvers of the OCP (13): the RTI on HPIPM.

The condensed QP of :mod:`.rti` is dense in the N torques, so its cost grows like N^3.
Here the same Gauss-Newton step is solved as the *non-condensed* QP, with the states kept as
variables and the stage structure handed to HPIPM (a Riccati-based interior-point method,
cost linear in N), through CasADi's ``conic(..., "hpipm", ...)``.

Stage ``k = 0..N`` has the state ``x_k = [zeta_k (8), v_k, eps_k]`` and, for ``k < N``,
the input ``u_k`` [Nm]: ``v_k`` carries the previous torque u_{k-1} [Nm] (for the rate
rows (13d)) and ``eps_k`` the one slack of (13e) [m], both as states so that every
constraint and cost term involves one stage only::

    zeta_{k+1} = F(zeta_k, u_k + w_k, kappa_k)                        (13b)
    v_{k+1} = u_k,   eps_{k+1} = eps_k
    zeta_0, v_0 = measured zeta, u_{-1};  eps_0 >= 0                   (13f)
    du_min <= u_k - v_k <= du_max                         k = 0..N-1   (13d)
    ey_k + eps_k >= ey_min,k,  eps_k - ey_k >= -ey_max,k  k = 1..N     (13e)
    tau_min <= u_k <= tau_max                                          (13c)
    cost: sum_k Q u_k^2 + R (u_k - v_k)^2, plus M eps_0                (13a)

The dynamics are linearised along the rollout of the shifted previous plan from the measured
state (so the gaps are closed at the linearisation point and the QP is the condensed RTI's
QP, written with the states). The QP's variables are ordered ``[x_0, u_0, x_1, u_1, ...,
x_N]`` and its rows ``[gap_0, stage rows_0, gap_1, stage rows_1, ..., stage rows_N]``, with
the gap rows ``A_k x_k + B_k u_k - x_{k+1} = -c_k``: the layout of CasADi's HPIPM
interface, given to it explicitly (``N``, ``nx``, ``nu``, ``ng``).

:class:`StageRTI` has the interface of :class:`.rti.CondensedRTI` (one CasADi call per
solve, ``reset``, ``solve``, ``function``), so :class:`~.mpc.TorqueMPC` uses either.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..state import NX, X
from .fallback import SolveResult
from .ocp import CondensedOCP
from .rti import quiet_stdout

__all__ = ["StageRTI", "HPIPM_OPTIONS", "HPIPM_INF", "NS"]

NS = NX + 2
"""States per stage of the multiple-shooting QP: zeta (8), the previous torque, the slack."""
_V, _EPS = NX, NX + 1  # where v_k and eps_k sit in x_k

HPIPM_OPTIONS: dict = {"mode": "robust", "iter_max": 100, "res_g_max": 1e-9,
                       "res_b_max": 1e-9, "res_d_max": 1e-9, "res_m_max": 1e-9}
"""Options of HPIPM (CasADi's ``hpipm`` dict). Its default tolerances (1e-8 on the
residuals, in its own scaling) left the first move about 1e-5 Nm from qpOASES' active-set
answer; these make the interior point converge further (measured)."""

HPIPM_INF = 1e4
"""What HPIPM is given for an infinite bound (CasADi's ``inf``) [unit of the bound]: its
interface bounds every variable, and with the default 1e8 the interior point stopped at its
iteration limit (measured; 1e5 worked, 1e6 did not). The QP is written in steps from the
linearisation point, so a bound of 1e4 on a step never binds."""


class StageRTI:
    """Gauss-Newton RTI on the multiple-shooting form of (13) (module docstring), with
    HPIPM on the stage-structured QP; one CasADi call per solve.

    Parameters
    ----------
    ocp : CondensedOCP
        The description of (13); its ``stage`` function gives the dynamics (13b).
    name : str, optional
        Name of the CasADi functions (diagnostics only).
    sqp_steps : int, optional
        Gauss-Newton steps per solve [-], >= 1 (each relinearises along the rollout of the
        last step's torques).
    step_tol : float, optional
        With it, a solve counts as failed unless the last Gauss-Newton step moved no torque
        by more than this [Nm] (converged Gauss-Newton); None: a plain RTI.
    hpipm : dict, optional
        HPIPM options (default :data:`HPIPM_OPTIONS`).
    """

    def __init__(self, ocp: CondensedOCP, name: str = "rti_hpipm", sqp_steps: int = 1,
                 step_tol: float | None = None, hpipm: dict | None = None) -> None:
        if sqp_steps < 1:
            raise ValueError(f"sqp_steps = {sqp_steps!r}: expected an integer >= 1")
        if ocp.stage is None:
            raise ValueError("StageRTI: the OCP has no stage function (build it with "
                             "build_ocp)")
        self.ocp, self.name = ocp, name
        self.N, self.sqp_steps, self.step_tol = ocp.N, int(sqp_steps), step_tol
        self.n_state = NX
        self.qp_plugin = "hpipm"
        self._hpipm = dict(HPIPM_OPTIONS if hpipm is None else hpipm)
        self._build()

    # -- the QP data, in SX ---------------------------------------------------------------

    def _qp_data(self) -> tuple[ca.Function, ca.Sparsity, ca.DM, np.ndarray, list[int]]:
        """``data(U, eps, p) -> (A, lba, uba, lbx, ubx, g, zbar)`` of the QP in the step from
        ``zbar``, the rollout of ``U`` with the slack ``eps`` (SX), the QP's (constant)
        Hessian and ``ng`` per stage."""
        ocp, mpc, N = self.ocp, self.ocp.mpc, self.ocp.N
        Ts = ocp.Ts
        U = ca.SX.sym("U", N)
        eps_bar = ca.SX.sym("eps")
        p = ca.SX.sym("p", ocp.n_p)
        zeta0, u_prev = p[:NX], p[NX]
        kappa = p[NX + 1:NX + 1 + N]
        ey_min = p[NX + 1 + N:NX + 1 + 2 * N]
        ey_max = p[NX + 1 + 2 * N:NX + 1 + 3 * N]
        model = p[ocp.model_slice]
        eq, wd = model[:3], model[3:]

        # Linearise F along the rollout of U: F(z, u) ~ F(zb, ub) + Az (z - zb) + Bz (u - ub).
        zs, zb, us = ca.SX.sym("z", NX), ca.SX.sym("u"), ca.SX.sym("k")
        eqs = ca.SX.sym("eq", 3)
        f = ocp.stage(zs, zb, us, eqs)
        jac = ca.Function("stage_jac", [zs, zb, us, eqs],
                          [f, ca.jacobian(f, zs), ca.jacobian(f, zb)])

        nv = NS * (N + 1) + N
        z = ca.SX.sym("z", nv)

        def xk(k):
            return z[(NS + 1) * k:(NS + 1) * k + NS]

        def uk(k):
            return z[(NS + 1) * k + NS]

        rows, lb, ub, ngs = [], [], [], []
        zbar = zeta0
        zero = ca.DM.zeros(1)
        for k in range(N + 1):
            x = xk(k)
            if k < N:
                fb, Az, Bz = jac(zbar, U[k] + wd[k], kappa[k], eq)
                c = fb - ca.mtimes(Az, zbar) - Bz * U[k]
                nxt = xk(k + 1)
                # Gap rows: A_k x_k + B_k u_k - x_{k+1} = -c_k (13b), v_{k+1} = u_k, eps.
                rows += [ca.mtimes(Az, x[:NX]) + Bz * uk(k) - nxt[:NX],
                         uk(k) - nxt[_V], x[_EPS] - nxt[_EPS]]
                lb += [-c, zero, zero]
                ub += [-c, zero, zero]
                zbar = fb
            g_k, lg, ug = [], [], []
            if k < N:  # (13d)
                g_k.append(uk(k) - x[_V])
                lg.append(mpc.dtau_min * Ts)
                ug.append(mpc.dtau_max * Ts)
            if k > 0:  # (13e), index k
                g_k += [x[X.EY] + x[_EPS], x[_EPS] - x[X.EY]]
                lg += [ey_min[k - 1], -ey_max[k - 1]]
                ug += [np.inf, np.inf]
            rows += g_k
            lb += lg
            ub += ug
            ngs.append(len(g_k))
        g = ca.vertcat(*rows)
        A = ca.jacobian(g, z)

        inf = np.inf
        lbx = ca.SX(np.full(nv, -inf))
        ubx = ca.SX(np.full(nv, inf))
        for k in range(N):  # (13c)
            lbx[(NS + 1) * k + NS], ubx[(NS + 1) * k + NS] = mpc.tau_min, mpc.tau_max
        lbx[:NX], ubx[:NX] = zeta0, zeta0  # (13f): the measured state
        lbx[_V], ubx[_V] = u_prev, u_prev
        lbx[_EPS] = 0.0  # eps >= 0 (13f)

        # Hessian of (13a) (times 2, CasADi's 1/2 x'Hx) and its linear part M eps_0.
        H = np.zeros((nv, nv))
        gvec = np.zeros(nv)
        for k in range(N):
            o = (NS + 1) * k
            iu, iv = o + NS, o + _V
            H[iu, iu] += 2.0 * (mpc.Q + mpc.R)
            H[iv, iv] += 2.0 * mpc.R
            H[iu, iv] = H[iv, iu] = -2.0 * mpc.R
        H[_EPS, _EPS] = 1e-6  # as the condensed QP: a little curvature in the slack
        gvec[_EPS] = mpc.M

        # The QP in the step dz from the linearisation point zbar (the rollout of U, the
        # torques shifted into v, the slack): its bounds stay of the size of a step, whatever
        # the size of the states (HPIPM bounds every state, infinities by +-inf).
        zbar_parts = []
        zk = zeta0
        for k in range(N + 1):
            zbar_parts += [zk, u_prev if k == 0 else U[k - 1], eps_bar]
            if k < N:
                zbar_parts.append(U[k])
                zk = ocp.stage(zk, U[k] + wd[k], kappa[k], eq)
        zbar = ca.vertcat(*zbar_parts)
        g0 = ca.substitute(g, z, zbar)  # g is linear in z: g(zbar + dz) = g0 + A dz
        data = ca.Function(
            "stage_qp_data", [U, eps_bar, p],
            [A, ca.vertcat(*lb) - g0, ca.vertcat(*ub) - g0, lbx - zbar, ubx - zbar,
             gvec + ca.mtimes(ca.DM(H), zbar), zbar],
            ["U", "eps", "p"], ["A", "lba", "uba", "lbx", "ubx", "g", "zbar"])
        return data, ca.DM(H), ngs

    def _build(self) -> None:
        """Build the QP and the step function, and make the warm-up call."""
        ocp, N = self.ocp, self.N
        m = ocp.mpc.moves_per_solve
        data, H, ngs = self._qp_data()
        H = ca.sparsify(H)
        nv = NS * (N + 1) + N
        opts = {"N": N, "nx": [NS] * (N + 1), "nu": [1] * N + [0], "ng": ngs,
                "error_on_fail": True, "inf": HPIPM_INF, "hpipm": self._hpipm}
        with quiet_stdout():
            qp = ca.conic(f"{self.name}_qp", "hpipm",
                          {"h": H.sparsity(), "a": data.sparsity_out(0)}, opts)

        w_prev = ca.MX.sym("w_prev", N + 1)
        p = ca.MX.sym("p", ocp.n_p)
        U = ca.vertcat(w_prev[m:N], ca.repmat(w_prev[N - 1], m, 1))  # the shift
        eps = w_prev[N]
        iu = [(NS + 1) * k + NS for k in range(N)]
        zeros_v, zeros_a = ca.DM.zeros(nv), ca.DM.zeros(data.sparsity_out(0).size1())
        step = ca.MX(0.0)
        lam = []
        for _ in range(self.sqp_steps):
            A, lba, uba, lbx, ubx, gq, zbar = data(U, eps, p)
            # Every input given and the multipliers of the gap rows used (an output below):
            # CasADi 3.8's HPIPM interface reads x0 and writes lam_a without checking for
            # them, and an MX Function passes what it does not use as null pointers
            # (measured: a segmentation fault).
            sol = qp(h=H, g=gq, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=zeros_v,
                     lam_x0=zeros_v, lam_a0=zeros_a)
            lam.append(sol["lam_a"])
            z = zbar + sol["x"]
            U_new = ca.vertcat(*[z[i] for i in iu])
            step = ca.norm_inf(U_new - U)
            U, eps = U_new, z[_EPS]
        w = ca.vertcat(U, eps)
        kappa = p[NX + 1:NX + 1 + N]
        Xs = ocp.rollout(p[:NX], U, kappa, p[ocp.model_slice])
        cost = ca.Function("cost", [ocp.w, ocp.p], [ocp.cost])(w, p)
        out = [w, cost, ca.vec(Xs)]
        if self.step_tol is not None:
            out.append(step)
        self._fn = ca.Function(f"{self.name}_step", [w_prev, p],
                               [ca.vertcat(*out), ca.vertcat(*lam)],
                               ["w_prev", "p"], ["out", "lam_a"])
        self._nw, self._nv = N + 1, nv
        self._in_w = np.zeros(N + 1)
        self._in_p = np.zeros(ocp.n_p)
        self._n_out = N + 2 + (N + 1) * NX
        self._out = np.zeros(self._n_out + (self.step_tol is not None))
        self._buf, self._eval = self._fn.buffer()
        self._buf.set_arg(0, memoryview(self._in_w))
        self._buf.set_arg(1, memoryview(self._in_p))
        self._buf.set_res(0, memoryview(self._out))
        self._lam = np.zeros(self._fn.numel_out(1))  # the QPs' multipliers (not used)
        self._buf.set_res(1, memoryview(self._lam))
        z = np.zeros(NX)
        z[X.VX] = 10.0
        self._in_p[:] = ocp.pack(z, 0.0, 0.0, np.full(N, -1.0), np.full(N, 1.0))
        with quiet_stdout():
            self._eval()  # warm-up: allocations now, not in the first solve

    @property
    def function(self) -> ca.Function:
        """The step as one CasADi ``Function(w_prev, p) -> (out, lam_a)``, ``out = [w,
        cost, vec(states)]`` (and the last step's size with ``step_tol``), ``lam_a`` the
        QPs' constraint multipliers."""
        return self._fn

    def reset(self) -> None:
        """Nothing to forget: HPIPM starts every QP afresh (a run is bit-identical to one
        with a new solver)."""

    def solve(self, p: np.ndarray, w_prev: np.ndarray) -> SolveResult:
        """One RTI step (``sqp_steps`` Gauss-Newton steps) from the previous plan.

        Parameters
        ----------
        p : ndarray
            OCP parameter vector, length ``n_p`` (initial state, u_{-1}, bounds, ...).
        w_prev : ndarray
            Previous plan ``[u_0..u_{N-1}, eps]``, length ``N + 1`` (Nm, slack [m]);
            shifted by ``moves_per_solve`` inside the step.

        Returns
        -------
        SolveResult
            The new plan, its cost (13a), ``sqp_steps`` iterations and the rollout's
            states (``N + 1`` rows); failed (fallback) if HPIPM fails, on a non-finite
            parameter, or when not converged to ``step_tol``.
        """
        nan = SolveResult(np.full(self._nw, np.nan), np.nan, 0, False, "")
        if not np.all(np.isfinite(p)):
            nan.message = "non-finite parameter"
            return nan
        self._in_w[:] = w_prev
        self._in_p[:] = p
        self._eval()
        out = self._out.copy()  # the buffer is overwritten by the next call
        nw, n = self._nw, self._n_out
        if not np.all(np.isfinite(out[:n])):
            nan.message = "HPIPM failed (non-finite solution)"
            return nan
        ok, msg = True, ""
        if self.step_tol is not None and not out[n] <= self.step_tol:
            ok, msg = False, (f"not converged: the last Gauss-Newton step moved a torque by "
                              f"{out[n]:.3g} Nm > {self.step_tol:g} Nm")
        return SolveResult(out[:nw], float(out[nw]), self.sqp_steps, ok, msg,
                           out[nw + 1:n].reshape(self.N + 1, NX))
