"""The one controller protocol, and the null controller that is the no-assist baseline."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..params import MPCParams
from ..state import Command, Observation, StepInfo

__all__ = ["Controller", "NullController"]


@runtime_checkable
class Controller(Protocol):
    """Anything stepped every ``mpc.T_mpc`` that turns an observation into torque moves."""

    mpc: MPCParams

    def reset(self) -> None:
        """Forget the plan and the last applied input (a new run)."""

    def step(self, obs: Observation) -> Command:
        """Return the moves to apply until the next call, each held ``mpc.Ts``."""


class NullController:
    """No assistance: zero torque, always. The baseline of every comparison."""

    def __init__(self, mpc: MPCParams = MPCParams()) -> None:
        self.mpc = mpc

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, obs: Observation) -> Command:
        """Zero torque for one solve period."""
        return Command(np.zeros(self.mpc.moves_per_solve), self.mpc.Ts, StepInfo("inactive"))
