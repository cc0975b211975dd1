"""Real-time iteration on a condensed, single-shooting MPC (docs/equations.md section 9), qpOASES.

Both MPCs of this package (:class:`~steerguard.control.mpc.TorqueMPC`'s ``"rti"`` and
:class:`~steerguard.control.angle_mpc.AngleMPC`) solve the same shape of problem, in
``w = [u_0..u_{N-1}, eps]``::

    min  sum_i Q u_i^2 + R (u_i - u_{i-1})^2 + M eps                         (13a)
    s.t. lbw <= w <= ubw                                                     (13c), eps >= 0
         du_min <= u_i - u_{i-1} <= du_max                                   (13d)
         ey_min,i+1 - eps <= ey_i+1(U) <= ey_max,i+1 + eps                    (13e)

with the lateral offsets ``ey(U)`` of a rollout. :class:`CondensedRTI` builds, from a
description of ``ey(U)`` and the bounds, one CasADi ``Function`` that shifts the previous
plan, linearises ``ey``, solves the QP (one or more Gauss-Newton steps) and rolls the
result out, so Python is crossed once per solve. The Hessian is constant because (13a)
is quadratic.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from .fallback import SolveResult

__all__ = ["CondensedRTI", "QP_PLUGINS", "quiet_stdout"]

QP_PLUGINS: dict[str, dict] = {
    "qpoases": {"printLevel": "none", "error_on_fail": True, "sparse": False},
    # DAQP and qrqp need the Hessian regularised on the slack (``_build`` adds 1e-6): the
    # slack has no quadratic cost and without it both returned torques 1.7-3.5 Nm off.
    # DAQP's default zero_tol cut a pivot here: 0.15 Nm off qpOASES at one step of the
    # paper case at N = 10; with 1e-14, 9e-5 Nm (measured).
    "daqp": {"error_on_fail": True, "daqp": {"zero_tol": 1e-14, "eps_prox": 1e-4}},
    "qrqp": {"error_on_fail": True, "print_iter": False, "print_header": False,
             "print_info": False},
}
"""QP plugins of :class:`CondensedRTI` and their CasADi options. qpOASES is the reference;
DAQP (dual active set, dense) and qrqp (CasADi's own active set) generate self-contained
C (qrqp without any library), see :mod:`steerguard.control.codegen`."""


@functools.cache
def _libc() -> ctypes.CDLL:
    """The C library, loaded once (each ``CDLL`` builds classes: 20 us)."""
    return ctypes.CDLL(None)


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout: qpOASES prints its copyright banner whenever a problem
    object is created, whatever ``printLevel`` says (CasADi creates one at construction
    and one on the first call of an enclosing Function)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    libc = _libc()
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


def _expanded(fn: ca.Function) -> ca.Function:
    """``fn`` as one SX algorithm when it holds nothing but SX-expandable operations (no
    embedded solver), else ``fn``: an MX function steps through its nodes one by one."""
    try:
        return fn.expand()
    except RuntimeError:
        return fn


class CondensedRTI:
    """Gauss-Newton RTI on a condensed problem (module docstring), one CasADi call per
    solve.

    Parameters
    ----------
    name : name of the CasADi functions (diagnostics only).
    N : horizon [steps].
    moves_per_solve : moves applied between solves (the shift), T_mpc / Ts [-].
    n_p : length of the parameter vector ``p``.
    Q, R, M : weights of (13a): on ``u_i^2``, on ``(u_i - u_{i-1})^2``, on the slack.
    du_min, du_max : bounds of ``u_i - u_{i-1}`` per step, (13d) (rate limit times Ts).
    lbw, ubw : bounds of ``w``, (13c) and ``eps >= 0`` (length ``N + 1``).
    linearisation : ``Function(U, *args) -> (ey, d ey / d U)``, SX (fast to evaluate).
    args : ``p -> args`` of ``linearisation`` (after ``U``), MX.
    u_prev : ``p -> u_{-1}``, MX.
    bounds : ``p -> (ey_min_1..N, ey_max_1..N)``, MX.
    cost : ``(w, p) -> (13a)``, MX.
    rollout : ``(w, p) -> states``, one column per step ``0..N`` (``n_state`` rows), MX.
    n_state : rows of ``rollout``.
    warmup_p : a valid ``p`` for the warm-up call at construction.
    sqp_steps : Gauss-Newton steps per solve [-], >= 1.
    qp_plugin : CasADi ``conic`` plugin of the QP: ``"qpoases"`` (default), or another
        with code generation, e.g. ``"daqp"`` or ``"qrqp"`` (see :data:`QP_PLUGINS`).
    step_tol : float, optional
        With it, the step's output also carries the last Gauss-Newton step's largest torque
        change, and a solve counts as failed unless it is at most this [Nm] (converged
        Gauss-Newton, ``"gn"``); None: a plain RTI.

    Notes
    -----
    qpOASES hot-starts each QP from its memory of the last one, so a run depends on the
    solves before it (by ~1e-33 Nm, but not bitwise the same). That memory belongs to the
    QP function itself, whichever function calls it (a new buffer of the step function
    keeps it). :meth:`reset` therefore, when it has solved since, builds a new QP and the
    thin step function around it (the shift, the QP's data and the rollout are built once,
    as functions without memory): a run after ``reset()`` is then bit-identical to one
    with a freshly built solver.
    """

    def __init__(
        self,
        name: str,
        *,
        N: int,
        moves_per_solve: int,
        n_p: int,
        Q: float,
        R: float,
        M: float,
        du_min: float,
        du_max: float,
        lbw: np.ndarray,
        ubw: np.ndarray,
        linearisation: ca.Function,
        args: Callable[[ca.MX], Sequence[ca.MX]],
        u_prev: Callable[[ca.MX], ca.MX],
        bounds: Callable[[ca.MX], tuple[ca.MX, ca.MX]],
        cost: Callable[[ca.MX, ca.MX], ca.MX],
        rollout: Callable[[ca.MX, ca.MX], ca.MX],
        n_state: int,
        warmup_p: np.ndarray,
        sqp_steps: int = 1,
        qp_plugin: str = "qpoases",
        step_tol: float | None = None,
    ) -> None:
        if sqp_steps < 1:
            raise ValueError(f"sqp_steps = {sqp_steps!r}: expected an integer >= 1")
        if qp_plugin not in QP_PLUGINS:
            raise ValueError(f"qp_plugin = {qp_plugin!r}: expected one of "
                             f"{', '.join(QP_PLUGINS)}")
        self.qp_plugin, self.step_tol = qp_plugin, step_tol
        self.name, self.N, self.sqp_steps = name, int(N), int(sqp_steps)
        self.n_state = int(n_state)
        self._spec = dict(moves_per_solve=moves_per_solve, n_p=n_p, Q=Q, R=R, M=M,
                          du_min=du_min, du_max=du_max, lbw=lbw, ubw=ubw,
                          linearisation=linearisation, args=args, u_prev=u_prev,
                          bounds=bounds, cost=cost, rollout=rollout)
        self._warmup_p = np.asarray(warmup_p, dtype=float)
        self._build()

    def _build(self) -> None:
        """Build what every QP memory shares, once: the Hessian, and the pieces of the step
        around the QP as CasADi Functions (the shift and the linear cost term, the QP's data
        at a linearisation point, the rollout and cost of the result)."""
        s, N = self._spec, self.N
        m, nw = s["moves_per_solve"], N + 1
        lin = s["linearisation"]

        # Constant Hessian of (13a): 2 (Q I + R D^T D) on the inputs, 1e-6 on the slack
        # (without it the slack has no curvature; measured: some QP solvers then go wrong).
        D = np.eye(N) - np.eye(N, k=-1)
        H = np.zeros((nw, nw))
        H[:N, :N] = 2.0 * (s["Q"] * np.eye(N) + s["R"] * D.T @ D)
        H[N, N] = 1e-6
        H = ca.DM(H)

        # Constraint matrix: rate rows (exact, linear) and the two soft-bound blocks.
        Jsym = ca.MX.sym("J", lin.sparsity_out(1))
        one = ca.MX.ones(N, 1)
        A_expr = ca.vertcat(
            ca.horzcat(ca.MX(ca.DM(D)), ca.MX(N, 1)),  # (13d)
            ca.horzcat(Jsym, one),  # (13e) lower, linearised
            ca.horzcat(-Jsym, one),  # (13e) upper, linearised
        )
        A_fn = ca.Function("A", [Jsym], [A_expr])
        self._qp_sparsity = {"h": H.sparsity(), "a": A_expr.sparsity()}

        w_prev = ca.MX.sym("w_prev", nw)
        p = ca.MX.sym("p", s["n_p"])
        args = list(s["args"](p))
        u_prev = s["u_prev"](p)
        lb, ub = s["bounds"](p)

        # Shift the previous plan by the moves applied since (docs/equations.md section 9).
        U = ca.vertcat(w_prev[m:N], ca.repmat(w_prev[N - 1], m, 1))
        e0 = ca.DM.zeros(N)
        e0[0] = 1.0
        gvec = ca.vertcat(-2.0 * s["R"] * u_prev * e0, s["M"])  # linear part of (13a)
        self._start = ca.Function(f"{self.name}_start", [w_prev, p],
                                  [ca.vertcat(U, 0.0), gvec])
        lba_rate = s["du_min"] + u_prev * e0  # (13d), u_0 - u_{-1} >= du_min
        uba_rate = s["du_max"] + u_prev * e0
        inf = ca.DM.inf(N)
        w = ca.MX.sym("w", nw)
        ey_bar, J = lin(w[:N], *args)
        c = ey_bar - ca.mtimes(J, w[:N])  # ey(U) ~ c + J U
        self._qp_data = _expanded(ca.Function(
            f"{self.name}_qp_data", [w, p],
            [A_fn(J), ca.vertcat(lba_rate, lb - c, c - ub),  # (13e) linearised
             ca.vertcat(uba_rate, inf, inf)]))
        # One output vector [w, cost, vec(X)]: each output costs microseconds of conversion.
        self._finish = _expanded(ca.Function(f"{self.name}_finish", [w, p], [ca.vertcat(
            w, s["cost"](w, p), ca.vec(s["rollout"](w, p)))]))
        self._nw = nw
        # The QP's constant data as MX, converted once (each call of _connect uses them).
        self._qp_const = dict(h=ca.MX(H), lbx=ca.MX(ca.DM(s["lbw"])),
                              ubx=ca.MX(ca.DM(s["ubw"])))
        # Called through a FunctionBuffer on NumPy memory: converting two NumPy arrays to DM
        # per call costs more than the QP itself (measured: 52 us per call as fn(w, p), 15 us
        # through the buffer). The buffer owns the function's memory (the QP's hot start).
        self._in_w = np.zeros(nw)
        self._in_p = np.zeros(self._warmup_p.size)
        self._n_out = nw + 1 + (self.N + 1) * self.n_state
        self._out = np.zeros(self._n_out + (self.step_tol is not None))
        self._connect()

    def _connect(self) -> None:
        """A new QP (a fresh qpOASES memory: the QP's memory is its own, whichever function
        calls it) and the step function around it, then the warm-up call. Only this is
        redone by :meth:`reset`: the pieces of :meth:`_build` have no memory between calls."""
        s, N = self._spec, self.N
        with quiet_stdout():
            qp = ca.conic(f"{self.name}_qp", self.qp_plugin, self._qp_sparsity,
                          QP_PLUGINS[self.qp_plugin])
        w_prev = ca.MX.sym("w_prev", self._nw)
        p = ca.MX.sym("p", s["n_p"])
        w, gvec = self._start(w_prev, p)
        step = ca.MX(0.0)
        for _ in range(self.sqp_steps):
            A, lba, uba = self._qp_data(w, p)
            sol = qp(g=gvec, a=A, lba=lba, uba=uba, x0=w, **self._qp_const)
            step = ca.norm_inf(sol["x"][:N] - w[:N])
            w = sol["x"]
        out = [self._finish(w, p)]
        if self.step_tol is not None:
            out.append(step)  # the last step's largest torque change [Nm]
        self._fn = ca.Function(
            f"{self.name}_step", [w_prev, p], [ca.vertcat(*out)], ["w_prev", "p"], ["out"],
        )
        self._buf, self._eval = self._fn.buffer()
        self._buf.set_arg(0, memoryview(self._in_w))
        self._buf.set_arg(1, memoryview(self._in_p))
        self._buf.set_res(0, memoryview(self._out))
        # Warm-up call: allocates the QP memory (and its banner) now, not in the first solve.
        self._in_w[:] = 0.0
        self._in_p[:] = self._warmup_p
        with quiet_stdout():
            self._eval()
        self._used = False

    @property
    def function(self) -> ca.Function:
        """The step as one CasADi ``Function(w_prev, p) -> out``, ``out = [w, cost,
        vec(states)]`` (and the last step's size with ``step_tol``); e.g. for code
        generation."""
        return self._fn

    def reset(self) -> None:
        """Forget the QP's hot-start memory (a new QP and the thin step function around it,
        if it has solved since), so that the next run is bit-identical to one with a new
        solver."""
        if self._used:
            self._connect()

    def solve(self, p: np.ndarray, w_prev: np.ndarray) -> SolveResult:
        """One RTI step from the previous (unshifted) plan ``w_prev``.

        Parameters
        ----------
        p : ndarray
            OCP parameter vector, length ``n_p`` (initial state, u_{-1}, bounds, ...).
        w_prev : ndarray
            Previous plan ``[u_0..u_{N-1}, eps]``, length ``N + 1`` (input unit, slack
            [m]); shifted by ``moves_per_solve`` inside the step.

        Returns
        -------
        SolveResult
            The new plan, its cost (13a), ``sqp_steps`` iterations and the rollout's
            states (``N + 1`` rows).
        """
        if self.qp_plugin != "qpoases" and not np.all(np.isfinite(p)):
            # qpOASES raises on NaN data; DAQP may return a finite, meaningless answer.
            return SolveResult(np.full(self._nw, np.nan), np.nan, 0, False,
                               "non-finite parameter")
        self._used = True
        self._in_w[:] = w_prev
        self._in_p[:] = p
        self._eval()
        out = self._out.copy()  # the buffer is overwritten by the next call
        return SolveResult.from_step(out, self.N, self.n_state, self.sqp_steps, self.step_tol)
