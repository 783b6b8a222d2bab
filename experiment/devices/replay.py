"""The ``replay`` driver: a logged command stream played back (verification, counterfactual re-runs)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from experiment.devices.base import InputExhaustedError
from experiment.operators.model import Command, Observation


@dataclass
class ReplayDevice:
    """Plays back a logged command stream (u_h per step and the 'ended' flags), ignoring what it sees."""

    u_h: Sequence[Sequence[float]]
    ended: Sequence[bool]
    name: str = "replay"
    paced: bool = False
    _k: int = 0

    def read(self, obs: Observation) -> Command:
        if self._k >= len(self.u_h):
            raise InputExhaustedError(f"the logged input stream has {len(self.u_h)} commands; the trial wants more")
        cmd = Command(np.array(self.u_h[self._k], dtype=float), bool(self.ended[self._k]))
        self._k += 1
        return cmd

    def render_force(self, force: np.ndarray) -> None:
        pass

    def close(self) -> None:
        pass
