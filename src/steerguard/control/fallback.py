"""What every MPC of this package does around its solver: the solve attempt, the plan it
falls back on, and the final clip to the torque and rate limits (docs/equations.md section 9).

One place for both :class:`~steerguard.control.mpc.TorqueMPC` and
:class:`~steerguard.control.angle_mpc.AngleMPC`, so that a fallback or a limit cannot
differ between the controllers a comparison puts side by side.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..params import MPCParams
from ..state import Command, Observation, StepInfo

__all__ = ["MoveGuard", "SolveResult", "WarmPlan", "attempt_solve", "guard_moves",
           "ramp_to_zero", "shift_plan", "quiet_solver", "solver_output"]

_SOLVER_OUTPUT = {"on": False, "null": None}


def solver_output(on: bool) -> None:
    """Let the solvers' own printing through to stderr (``steerguard --verbose``) or not
    (the default).

    Parameters
    ----------
    on : bool
        True: CasADi's dump of a failed solve's matrices (about 50 lines per failure)
        reaches stderr.
    """
    _SOLVER_OUTPUT["on"] = bool(on)


class _Null(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


@contextlib.contextmanager
def quiet_solver():
    """Silence CasADi's printing around a solve: it prints every input matrix of a failed
    QP (about 50 lines) through Python's ``sys.stderr``, whatever the solver's print
    options; the failure itself is reported in the solve's status. A no-op when
    :func:`solver_output` is on."""
    if _SOLVER_OUTPUT["on"]:
        yield
        return
    if _SOLVER_OUTPUT["null"] is None:
        _SOLVER_OUTPUT["null"] = _Null()
    saved = sys.stderr
    sys.stderr = _SOLVER_OUTPUT["null"]
    try:
        yield
    finally:
        sys.stderr = saved


@dataclass
class SolveResult:
    """What a solver returns for one solve.

    Attributes
    ----------
    w : numpy.ndarray
        Decision vector ``[u_0..u_{N-1}, eps]`` (input unit, slack [m]).
    cost : float
        Value of (13a) at ``w`` [-].
    iterations : int
        SQP / interior-point iterations [-].
    ok : bool
        Whether the solver reports success.
    message : str
        The solver's word on a failure ("" when ok).
    plan_x : numpy.ndarray or None
        Predicted states along ``w``, one row per step (None: not computed).
    """

    w: np.ndarray
    cost: float
    iterations: int
    ok: bool
    message: str
    plan_x: np.ndarray | None = None

    @classmethod
    def from_step(cls, out: np.ndarray, N: int, n_state: int, iterations: int,
                  step_tol: float | None = None) -> SolveResult:
        """The result of an RTI step function's output vector ``out = [w (N + 1), cost,
        vec(states) ((N + 1) n_state)]``, followed with ``step_tol`` by the last
        Gauss-Newton step's largest torque change [Nm]; not ok when that exceeds
        ``step_tol`` (not converged).

        Parameters
        ----------
        out : numpy.ndarray
            The step's output (a copy: the result keeps views of it).
        N : int
            Horizon [steps].
        n_state : int
            States per step of the rollout [-].
        iterations : int
            Gauss-Newton steps of the solve [-].
        step_tol : float, optional
            Largest torque change of the last step for a converged solve [Nm].
        """
        nw = N + 1
        n = nw + 1 + (N + 1) * n_state
        ok, msg = True, ""
        if step_tol is not None and not out[n] <= step_tol:
            ok, msg = False, (f"not converged: the last Gauss-Newton step moved a torque by "
                              f"{out[n]:.3g} Nm > {step_tol:g} Nm")
        return cls(out[:nw], float(out[nw]), iterations, ok, msg,
                   out[nw + 1:n].reshape(N + 1, n_state))


def shift_plan(w: np.ndarray, n: int, N: int) -> np.ndarray:
    """Drop the first ``n`` inputs of the plan ``w = [U, eps]`` (``U`` of length ``N``),
    repeat the last one; the slack is kept (the warm-start shift).

    Parameters
    ----------
    w : ndarray
        Plan ``[u_0..u_{N-1}, eps]`` (input unit, slack [m]).
    n : int
        Moves applied since the plan was made [-].
    N : int
        Horizon [steps], the length of ``U``.

    Returns
    -------
    ndarray
        The shifted plan, the shape of ``w``.
    """
    U = w[:N]
    return np.concatenate([U[n:], np.repeat(U[-1], n), w[N:]])


def guard_moves(moves: np.ndarray, u_prev: float, mpc: MPCParams) -> np.ndarray:
    """Final guard: each torque within the rate limit of the one before, then within the
    torque limits (the absolute limit wins); NaN becomes the previous move.

    Parameters
    ----------
    moves : ndarray
        Torques to apply, one per ``mpc.Ts`` [Nm].
    u_prev : float
        Torque applied before the first move, u_{-1} [Nm].
    mpc : MPCParams
        The torque limits [Nm], rate limits [Nm/s] and ``Ts`` [s].

    Returns
    -------
    numpy.ndarray
        The moves within (13c) and (13d) [Nm].
    """
    out = np.empty(len(moves))
    prev = u_prev
    for k, u in enumerate(moves):
        u = prev if not math.isfinite(u) else u
        u = min(max(u, prev + mpc.dtau_min * mpc.Ts), prev + mpc.dtau_max * mpc.Ts)  # (13d)
        u = min(max(u, mpc.tau_min), mpc.tau_max)  # (13c)
        out[k] = prev = u
    return out


def ramp_to_zero(u_prev: float, n: int, mpc: MPCParams) -> np.ndarray:
    """``n`` torques toward zero as fast as the rate limit (13d) allows [Nm].

    Parameters
    ----------
    u_prev : float
        Torque applied before the first move, u_{-1} [Nm].
    n : int
        Moves [-], one per ``mpc.Ts``.
    mpc : MPCParams
        The torque limits [Nm], rate limits [Nm/s] and ``Ts`` [s].

    Returns
    -------
    ndarray
        The ``n`` moves [Nm].
    """
    return guard_moves(np.zeros(n), u_prev, mpc)


def attempt_solve(solve: Callable[[np.ndarray, np.ndarray], SolveResult], p: np.ndarray,
                  plan: np.ndarray, fail_hook: Callable[[], bool] | None
                  ) -> tuple[SolveResult, float, str]:
    """Call ``solve(p, plan)``, time it, and say whether its output may be used.

    Parameters
    ----------
    solve : callable
        The solver's ``solve(p, w_prev) -> SolveResult``.
    p : ndarray
        OCP parameter vector.
    plan : ndarray
        The previous (unshifted) plan, the warm start.
    fail_hook : callable or None
        Optional fault injector; when it returns True the output is discarded.

    Returns
    -------
    result : SolveResult
        The solver's result (a failed one when it raised).
    solve_ms : float
        Wall time of the solve [ms].
    failure : str
        Why the output may not be used; "" when it may.
    """
    n = len(plan)
    t0 = time.perf_counter()
    try:
        with quiet_solver():
            res = solve(p, plan)
    except RuntimeError as exc:  # CasADi raises on a failed QP / evaluation error
        res = SolveResult(np.full(n, np.nan), math.nan, 0, False,
                          f"solver error: {str(exc).strip().splitlines()[-1]}")
    solve_ms = 1e3 * (time.perf_counter() - t0)
    failure = ""
    if not res.ok:
        failure = res.message or "solver failed"
    elif not np.isfinite(res.w).all():
        failure = "non-finite solver output"
    elif fail_hook is not None and fail_hook():
        failure = "fault injected by fail_hook"
    return res, solve_ms, failure


class WarmPlan:
    """The last accepted plan ``w = [u_0..u_{N-1}, eps]``: the next solve's warm start and
    the fallback while it lasts.

    Parameters
    ----------
    N : int
        Horizon [steps].
    moves_per_solve : int
        Moves applied per solve, T_mpc / Ts [-].
    """

    def __init__(self, N: int, moves_per_solve: int) -> None:
        self.N, self.m = N, moves_per_solve
        self.clear()

    def clear(self) -> None:
        """No plan: zeros, nothing left to fall back on."""
        self.w = np.zeros(self.N + 1)
        self.remaining = 0  # real (not padded) moves left in self.w

    def accept(self, w: np.ndarray) -> None:
        """A solver's usable output becomes the plan.

        Parameters
        ----------
        w : ndarray
            Plan ``[u_0..u_{N-1}, eps]`` (input unit, slack [m]), copied.
        """
        self.w, self.remaining = w.copy(), self.N

    def fall_back(self) -> bool:
        """A solve failed: shift the plan by the moves applied since. True when it still
        holds a whole solve's worth of real moves; otherwise it is cleared (False)."""
        self.remaining -= self.m
        if self.remaining >= self.m:
            self.w = shift_plan(self.w, self.m, self.N)
            return True
        self.clear()
        return False


class MoveGuard:
    """The frame of every MPC step: which input was applied last (13f), zero torque when
    switched off, and the final clip of whatever the step produced.

    Parameters
    ----------
    mpc : MPCParams
        Limits (13c), (13d), the move length Ts and the moves per solve.
    """

    def __init__(self, mpc: MPCParams) -> None:
        self.mpc = mpc
        self.last_move = 0.0
        """The last move returned [Nm]."""

    def reset(self) -> None:
        """A new run: nothing applied yet."""
        self.last_move = 0.0

    def previous(self, obs: Observation) -> float:
        """u_{-1} [Nm]: the torque the EPS reports applying, else our own last move.

        Parameters
        ----------
        obs : Observation
            Its ``tau_applied`` [Nm] is used when finite.

        Returns
        -------
        float
            u_{-1} [Nm].
        """
        return obs.tau_applied if math.isfinite(obs.tau_applied) else self.last_move

    def finish(self, moves: np.ndarray, u_prev: float, info: StepInfo) -> Command:
        """Clip ``moves`` [Nm] to the limits from ``u_prev`` and wrap them in a Command.

        Parameters
        ----------
        moves : ndarray
            Torques to apply, one per Ts [Nm].
        u_prev : float
            Torque applied before the first move, u_{-1} [Nm].
        info : StepInfo
            The step's diagnostic record, passed through.

        Returns
        -------
        Command
            The clipped moves, ``dt = Ts`` [s].
        """
        moves = guard_moves(moves, u_prev, self.mpc)  # whatever came before, the limits hold
        self.last_move = float(moves[-1])
        return Command(moves=moves, dt=self.mpc.Ts, info=info)

    def ramp(self, u_prev: float, info: StepInfo) -> Command:
        """One solve period of moves from ``u_prev`` toward zero within the rate limit, as
        a Command.

        Parameters
        ----------
        u_prev : float
            The torque applied last, u_{-1} [Nm]: where the ramp starts.
        info : StepInfo
            The step's diagnostic record, passed through.
        """
        return self.finish(ramp_to_zero(u_prev, self.mpc.moves_per_solve, self.mpc), u_prev,
                           info)

    def switched_off(self, u_prev: float) -> Command:
        """The first branch of every step: assistance off -> let go, within the rate limit.

        Parameters
        ----------
        u_prev : float
            Torque applied before the first move, u_{-1} [Nm].

        Returns
        -------
        Command
            Moves toward zero [Nm], status ``"inactive"``.
        """
        return self.ramp(u_prev, StepInfo("inactive", message="assistance switched off"))
