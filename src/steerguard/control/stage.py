"""Stage-structured (multiple-shooting) solvers of the OCP (13): the RTI on HPIPM and fatrop.

The condensed QP of :mod:`.rti` is dense in the N torques, so its cost grows like N^3.
Here the same problem keeps the states as variables and hands its stage structure to a
Riccati-based solver, whose cost grows linearly in N: HPIPM (interior-point QP) through
CasADi's ``conic(..., "hpipm", ...)`` for the RTI (:class:`StageRTI`), and fatrop
(interior-point NLP) through ``nlpsol(..., "fatrop", ...)`` to convergence
(:class:`StageFatrop`).

Stage ``k`` has the state ``x_k = [zeta_k (8), v_k, eps_k]`` and the torques of its
shooting interval (``block`` prediction steps, the last interval shorter): ``v_k`` carries
the torque before the interval, u_{j-1} [Nm] (for the rate rows (13d)), and ``eps_k`` the
one slack of (13e) [m], both as states so that every constraint and cost term involves one
stage only. With intervals of one step::

    zeta_{k+1} = F(zeta_k, u_k + w_k, kappa_k)                        (13b)
    v_{k+1} = u_k,   eps_{k+1} = eps_k
    zeta_0, v_0 = measured zeta, u_{-1};  eps_0 >= 0                   (13f)
    du_min <= u_k - v_k <= du_max                         k = 0..N-1   (13d)
    ey_k + eps_k >= ey_min,k,  eps_k - ey_k >= -ey_max,k  k = 1..N     (13e)
    tau_min <= u_k <= tau_max                                          (13c)
    cost: sum_k Q u_k^2 + R (u_k - v_k)^2, plus M eps_0                (13a)

With longer intervals F is the interval's rollout and the (13e) rows inside an interval are
functions of its first state and its torques (partial condensing: fewer, larger stages).
The variables are ordered ``[x_0, u_0, x_1, u_1, ..., x_K]`` and the rows ``[gap_0, stage
rows_0, gap_1, stage rows_1, ..., stage rows_K]``, the gap rows ``x_{k+1} - F(x_k, u_k) =
0``: the layout CasADi's HPIPM and fatrop interfaces take, given to them explicitly (``N``,
``nx``, ``nu``, ``ng``).

The RTI linearises along the rollout of the shifted previous plan from the measured state:
the gaps are closed at the linearisation point, so its QP is the condensed RTI's QP written
with the states, and its step the same to the QP solvers' tolerances. Both classes have the
interface of :class:`.rti.CondensedRTI` (one CasADi call per solve, ``reset``, ``solve``,
``function``), so :class:`~.mpc.TorqueMPC` uses any of them.
"""

from __future__ import annotations

import contextlib
import os
import sys
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..state import NX, X
from .fallback import SolveResult
from .ocp import CondensedOCP
from .rti import quiet_stdout

__all__ = ["StageRTI", "StageFatrop", "HPIPM_OPTIONS", "HPIPM_INF", "FATROP_OPTIONS", "NS",
           "default_block"]

NS = NX + 2
"""States per stage of the multiple-shooting QP: zeta (8), the previous torque, the slack."""
_V, _EPS = NX, NX + 1  # where v_k and eps_k sit in x_k

HPIPM_OPTIONS: dict = {"mode": "robust", "iter_max": 100, "res_g_max": 1e-9,
                       "res_b_max": 1e-9, "res_d_max": 1e-9, "res_m_max": 1e-9}
"""Options of HPIPM (CasADi's ``hpipm`` dict): its robust mode, residuals to 1e-9 and up
to 100 iterations. On the paper case's states at N = 10 the first moves are then 2e-11 Nm
from the condensed qpOASES RTI's (1e-8 Nm with HPIPM's defaults); the solve time hardly
depends on these tolerances (measured at N = 50)."""

HPIPM_INF = 1e4
"""What HPIPM is given for an infinite bound (CasADi's ``inf``) [unit of the bound]: its
interface bounds every variable, and with the default 1e8 the interior point stopped at its
iteration limit (measured; 1e5 worked, 1e6 did not). The QP is written in steps from the
linearisation point, so a bound of 1e4 on a step never binds."""


@contextlib.contextmanager
def _quiet():
    """Silence C-level stdout and stderr: when HPIPM fails inside a Function, CasADi prints
    the QP's data (a screenful) to stderr before it raises; the failure is reported as a
    fallback instead."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        with quiet_stdout():
            yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
            try:
                with quiet_stdout():
                    yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)


def _stage_problem(ocp: CondensedOCP, block: int) -> SimpleNamespace:
    """The multiple-shooting form of (13) (module docstring) with shooting intervals of
    ``block`` steps, in SX: variables ``z`` in stage order, parameters ``p`` (as the
    condensed OCP's), constraints ``lbg(p) <= g(z, p) <= ubg(p)`` in stage order (gap rows,
    then the stage's own rows), bounds ``lbx(p) <= z <= ubx(p)``, the cost (13a) with its
    constant Hessian ``H`` and gradient at zero ``gvec``, ``nu`` and ``ng`` per stage, where
    the torques sit in ``z`` (``iu``) and ``zbar``: ``z`` along the rollout of torques ``U``
    with slack ``eps_bar`` (both symbols).

    Parameters
    ----------
    ocp : CondensedOCP
        The description of (13) (its ``stage`` function, bounds, weights, layout of ``p``).
    block : int
        Prediction steps per shooting interval [-], 1..N.

    Returns
    -------
    SimpleNamespace
        ``z, p, g, lbg, ubg, cost, H, gvec, lbx, ubx, U, eps_bar, zbar, nus, ngs, iu, nv``.
    """
    mpc, N, nb = ocp.mpc, ocp.N, block
    Ts = ocp.Ts
    p = ca.SX.sym("p", ocp.n_p)
    zeta0, u_prev = p[:NX], p[NX]
    kappa = p[NX + 1:NX + 1 + N]
    ey_min = p[NX + 1 + N:NX + 1 + 2 * N]
    ey_max = p[NX + 1 + 2 * N:NX + 1 + 3 * N]
    model = p[ocp.model_slice]
    eq, wd = model[:3], model[3:]

    # Stage k = 0..K-1 holds the torques of steps k nb .. k nb + nu_k - 1.
    steps = [list(range(j, min(j + nb, N))) for j in range(0, N, nb)]
    K = len(steps)
    nus = [len(st) for st in steps] + [0]
    offs = np.concatenate([[0], np.cumsum([NS + n for n in nus])]).astype(int)
    nv = int(offs[-1])
    z = ca.SX.sym("z", nv)

    def xk(k):
        return z[int(offs[k]):int(offs[k]) + NS]

    def uk(k):
        return z[int(offs[k]) + NS:int(offs[k + 1])]

    # The constraints g(z) in stage order, nonlinear (an interval's rollout), and the
    # cost (13a), quadratic in z.
    rows, lb, ub, ngs = [], [], [], []
    cost = mpc.M * z[_EPS] + 0.5e-6 * z[_EPS] ** 2  # the slack's curvature, as condensed
    zero = ca.DM.zeros(1)
    for k in range(K + 1):
        x = xk(k)
        g_k, lg, ug = [], [], []
        if k < K:
            u = uk(k)
            zeta, prev = x[:NX], x[_V]
            ey_rows = []  # (13e) of the indices inside the interval, from its rollout
            for i, j in enumerate(steps[k]):
                if i > 0:
                    ey_rows.append(zeta[X.EY])
                du = u[i] - prev
                g_k.append(du)  # (13d)
                lg.append(mpc.dtau_min * Ts)
                ug.append(mpc.dtau_max * Ts)
                cost += mpc.Q * u[i] ** 2 + mpc.R * du ** 2  # (13a)
                zeta = ocp.stage(zeta, u[i] + wd[j], kappa[j], eq)  # (13b)
                prev = u[i]
            nxt = xk(k + 1)
            # Gap rows: x_{k+1} = F_k(x_k, u_k), the last torque, the slack.
            # (written so, x_{k+1} - F, as fatrop requires; HPIPM takes either sign).
            gap = [nxt[:NX] - zeta, nxt[_V] - prev, nxt[_EPS] - x[_EPS]]
            first = steps[k][0]  # index of x_k: its own (13e) rows come first
            idx = ([first] if k > 0 else []) + steps[k][1:]
            eys = ([x[X.EY]] if k > 0 else []) + ey_rows
        else:
            gap = []
            idx, eys = [N], [x[X.EY]]
        for i, ey in zip(idx, eys, strict=True):  # (13e), index i
            g_k += [ey + x[_EPS], x[_EPS] - ey]
            lg += [ey_min[i - 1], -ey_max[i - 1]]
            ug += [np.inf, np.inf]
        if gap:
            rows += gap
            lb += [ca.DM.zeros(NX), zero, zero]
            ub += [ca.DM.zeros(NX), zero, zero]
        rows += g_k
        lb += lg
        ub += ug
        ngs.append(len(g_k))
    g = ca.vertcat(*rows)
    H, grad = ca.hessian(cost, z)
    H = ca.evalf(H)
    gvec = ca.evalf(ca.substitute(grad, z, ca.DM.zeros(nv)))

    inf = np.inf
    lbx = ca.SX(np.full(nv, -inf))
    ubx = ca.SX(np.full(nv, inf))
    for k in range(K):  # (13c)
        lbx[int(offs[k]) + NS:int(offs[k + 1])] = mpc.tau_min
        ubx[int(offs[k]) + NS:int(offs[k + 1])] = mpc.tau_max
    lbx[:NX], ubx[:NX] = zeta0, zeta0  # (13f): the measured state
    lbx[_V], ubx[_V] = u_prev, u_prev
    lbx[_EPS] = 0.0  # eps >= 0 (13f)

    # The QP in the step dz from the linearisation point zbar (the rollout of U, the
    # torques shifted into v, the slack): its bounds stay of the size of a step, whatever
    # the size of the states (HPIPM bounds every state, infinities by +-inf).
    U = ca.SX.sym("U", N)
    eps_bar = ca.SX.sym("eps")
    parts = []
    zeta, prev = zeta0, u_prev
    for k in range(K + 1):
        parts += [zeta, prev, eps_bar]
        if k < K:
            parts.append(U[steps[k]])
            for j in steps[k]:
                zeta = ocp.stage(zeta, U[j] + wd[j], kappa[j], eq)
            prev = U[steps[k][-1]]
    zbar = ca.vertcat(*parts)
    zbar = ca.vertcat(*parts)
    iu = [int(offs[k]) + NS + i for k in range(K) for i in range(nus[k])]
    return SimpleNamespace(z=z, p=p, g=g, lbg=ca.vertcat(*lb), ubg=ca.vertcat(*ub),
                           cost=cost, H=H, gvec=gvec, lbx=lbx, ubx=ubx, U=U,
                           eps_bar=eps_bar, zbar=zbar, nus=nus, ngs=ngs, iu=iu, nv=nv)


def default_block(N: int) -> int:
    """Steps per shooting interval of :class:`StageRTI` for horizon ``N`` [-]:
    ``max(2, N // 10)``, at most N.

    Measured on the paper case's states (HPIPM, rti): at N = 50, intervals of 1, 2, 5, 10,
    25, 50 steps took 2.7, 1.7, 1.1, 1.1, 1.8, 3.1 ms (median wall time, one run each); at
    N = 10, 1 and 2 steps 0.54 and 0.34 ms. The per-stage overhead of the HPIPM interface
    favours fewer stages, the dense blocks more of them.

    Parameters
    ----------
    N : int
        Horizon [steps].
    """
    return min(N, max(2, N // 10))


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
    block : int, optional
        Prediction steps per shooting interval [-], 1..N: 1 is plain multiple shooting (a
        stage per step); ``b > 1`` keeps the states every ``b`` steps only, the torques of
        an interval in one stage (partial condensing: fewer, larger stages). Default
        :func:`default_block`.
    """

    def __init__(self, ocp: CondensedOCP, name: str = "rti_hpipm", sqp_steps: int = 1,
                 step_tol: float | None = None, hpipm: dict | None = None,
                 block: int | None = None) -> None:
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
        block = default_block(ocp.N) if block is None else block
        if not 1 <= block <= ocp.N:
            raise ValueError(f"block = {block!r}: expected an integer in 1..N = {ocp.N}")
        self.block = int(block)
        self._build()

    # -- the QP data, in SX ---------------------------------------------------------------

    def _qp_data(self) -> tuple[ca.Function, ca.DM, list[int], list[int]]:
        """``data(U, eps, p) -> (A, lba, uba, lbx, ubx, g, zbar)`` of the QP in the step from
        ``zbar``, the rollout of ``U`` with the slack ``eps`` (SX); the QP's (constant)
        Hessian, and ``nu`` and ``ng`` per stage."""
        pr = _stage_problem(self.ocp, self.block)
        z, p, zbar, H = pr.z, pr.p, pr.zbar, pr.H
        lin = ca.Function("stage_lin", [z, p], [pr.g, ca.jacobian(pr.g, z)])
        g0, A = lin(zbar, p)
        data = ca.Function(
            "stage_qp_data", [pr.U, pr.eps_bar, p],
            [A, pr.lbg - g0, pr.ubg - g0, pr.lbx - zbar, pr.ubx - zbar,
             pr.gvec + ca.mtimes(H, zbar), zbar],
            ["U", "eps", "p"], ["A", "lba", "uba", "lbx", "ubx", "g", "zbar"])
        self._iu = pr.iu
        return data, H, pr.nus, pr.ngs

    def _iterate(self, U: ca.MX, eps: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX, list]:
        """The solver's part of the step function: ``sqp_steps`` Gauss-Newton steps on HPIPM.

        Parameters
        ----------
        U : casadi.MX
            The shifted torques u_0..u_{N-1} [Nm].
        eps : casadi.MX
            The previous slack [m].
        p : casadi.MX
            The OCP parameters.

        Returns
        -------
        tuple
            The new torques [Nm], slack [m], the last step's largest torque change [Nm] and
            a list of extra outputs (the QPs' multipliers).
        """
        data, H, nus, ngs = self._qp_data()
        H = ca.sparsify(H)
        nv = data.sparsity_out(0).size2()
        K = len(ngs) - 1
        opts = {"N": K, "nx": [NS] * (K + 1), "nu": nus, "ng": ngs,
                "error_on_fail": True, "inf": HPIPM_INF, "hpipm": self._hpipm}
        with quiet_stdout():
            qp = ca.conic(f"{self.name}_qp", "hpipm",
                          {"h": H.sparsity(), "a": data.sparsity_out(0)}, opts)
        iu = self._iu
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
        return U, eps, step, lam

    def _build(self) -> None:
        """Build the step function around :meth:`_iterate`, and make the warm-up call."""
        ocp, N = self.ocp, self.N
        m = ocp.mpc.moves_per_solve
        w_prev = ca.MX.sym("w_prev", N + 1)
        p = ca.MX.sym("p", ocp.n_p)
        U = ca.vertcat(w_prev[m:N], ca.repmat(w_prev[N - 1], m, 1))  # the shift
        U, eps, step, lam = self._iterate(U, w_prev[N], p)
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
        self._nw = N + 1
        self._in_w = np.zeros(N + 1)
        self._in_p = np.zeros(ocp.n_p)
        self._n_out = N + 2 + (N + 1) * NX
        self._out = np.zeros(self._n_out + (self.step_tol is not None))
        self._buf, self._eval = self._fn.buffer()
        self._buf.set_arg(0, memoryview(self._in_w))
        self._buf.set_arg(1, memoryview(self._in_p))
        self._buf.set_res(0, memoryview(self._out))
        self._lam = np.zeros(self._fn.numel_out(1))  # the multipliers (not used)
        self._buf.set_res(1, memoryview(self._lam))
        z = np.zeros(NX)
        z[X.VX] = 10.0
        self._in_p[:] = ocp.pack(z, 0.0, 0.0, np.full(N, -1.0), np.full(N, 1.0))
        with _quiet():
            try:
                self._eval()  # warm-up: allocations now, not in the first solve
            except RuntimeError:
                # At this made-up state (all zero, bounds of +-1 m) HPIPM can stop at its
                # iteration limit with a partially condensed QP (seen: N = 10, block 5);
                # the memory is allocated all the same.
                pass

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
        with _quiet():
            self._eval()
        out = self._out.copy()  # the buffer is overwritten by the next call
        if not np.all(np.isfinite(out[:self._n_out])):
            nan.message = f"{self.qp_plugin} failed (non-finite solution)"
            return nan
        return SolveResult.from_step(out, self.N, NX, self.sqp_steps, self.step_tol)


FATROP_OPTIONS: dict = {"print_level": 0, "tol": 1e-9, "mu_init": 1e-6, "bound_push": 1e-8,
                        "bound_frac": 1e-8, "max_iter": 100}
"""Options of fatrop (CasADi's ``fatrop`` dict). Started at the rollout of the shifted plan,
which is close to the solution, a small initial barrier and bound push cut the iterations
from 7 to 4 at N = 10 (measured on the paper case's states; fatrop 1.1.8 as built into
CasADi 3.8.2 refuses ``warm_start_init_point``)."""


class StageFatrop(StageRTI):
    """fatrop (an interior-point NLP solver on the stage structure, Riccati recursion) to
    convergence on the multiple-shooting form of (13) (module docstring), one CasADi call
    per solve, started from the rollout of the shifted previous plan.

    The structure is given to fatrop (``structure_detection = "manual"``): variables in
    stage order, the gap rows ``x_{k+1} - F(x_k, u_k) = 0`` of each stage followed by its
    own rows (13d), (13e); the measured state (13f) is fixed by equality rows of stage 0.

    Parameters
    ----------
    ocp : CondensedOCP
        The description of (13); its ``stage`` function gives the dynamics (13b).
    name : str, optional
        Name of the CasADi functions (diagnostics only).
    fatrop : dict, optional
        fatrop options (default :data:`FATROP_OPTIONS`).
    block : int, optional
        Prediction steps per shooting interval [-], 1..N (default 1: a stage per step).
    """

    def __init__(self, ocp: CondensedOCP, name: str = "fatrop", fatrop: dict | None = None,
                 block: int = 1) -> None:
        self._fatrop = dict(FATROP_OPTIONS if fatrop is None else fatrop)
        super().__init__(ocp, name, block=block)
        self.qp_plugin = "fatrop"

    def _iterate(self, U: ca.MX, eps: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX, list]:
        """fatrop to convergence, started at the rollout of ``U`` with slack ``eps``.

        Parameters
        ----------
        U : casadi.MX
            The shifted torques u_0..u_{N-1} [Nm].
        eps : casadi.MX
            The previous slack [m].
        p : casadi.MX
            The OCP parameters.

        Returns
        -------
        tuple
            The torques [Nm], slack [m], 0 (no step size) and ``[lam_g]``.
        """
        pr = _stage_problem(self.ocp, self.block)
        n0, nf = NS, NX + 1  # after the gap rows of stage 0: fix zeta_0 and v_0 (13f)
        fix = pr.z[:nf] - pr.p[:nf]
        g = ca.vertcat(pr.g[:n0], fix, pr.g[n0:])
        ngs = list(pr.ngs)
        ngs[0] += nf
        zeros = ca.DM.zeros(nf)
        lbg = ca.vertcat(pr.lbg[:n0], zeros, pr.lbg[n0:])
        ubg = ca.vertcat(pr.ubg[:n0], zeros, pr.ubg[n0:])
        lbx = ca.vertcat(-ca.DM.inf(nf), pr.lbx[nf:])
        ubx = ca.vertcat(ca.DM.inf(nf), pr.ubx[nf:])
        bounds = ca.Function("fatrop_bounds", [pr.U, pr.eps_bar, pr.p],
                             [lbg, ubg, lbx, ubx, pr.zbar])
        K = len(ngs) - 1
        opts = {"structure_detection": "manual", "N": K, "nx": [NS] * (K + 1),
                "nu": pr.nus, "ng": ngs, "fatrop": self._fatrop, "print_time": False,
                "error_on_fail": True}
        with quiet_stdout():
            nlp = ca.nlpsol(f"{self.name}_nlp", "fatrop",
                            {"x": pr.z, "p": pr.p, "f": pr.cost, "g": g}, opts)
        lbg_, ubg_, lbx_, ubx_, z0 = bounds(U, eps, p)
        sol = nlp(x0=z0, p=p, lbg=lbg_, ubg=ubg_, lbx=lbx_, ubx=ubx_)
        z = sol["x"]
        return (ca.vertcat(*[z[i] for i in pr.iu]), z[_EPS], ca.MX(0.0), [sol["lam_g"]])

    def reset(self) -> None:
        """Nothing to forget: every solve starts from the shifted plan alone."""
