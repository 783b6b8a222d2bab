"""The ``simulated`` driver: a simulated participant at the handle (:mod:`experiment.operators`)."""

from __future__ import annotations

import numpy as np

from experiment.operators.experience import Experience
from experiment.operators.model import Command, Observation, OperatorParams, SimulatedOperator


class SimulatedDevice:
    """A simulated participant at the handle (the first driver): act() on what a participant sees; the
    haptic force reaches it through the observation (its arm compliance), so rendering is a no-op.
    Not paced unless asked: a simulated trial runs as fast as the machine can."""

    paced = False

    def __init__(self, params: OperatorParams, scenario: str, seed: int, *, label: str = "simulated",
                 paced: bool = False):
        self.params = params
        self.seed = int(seed)
        self.name = label
        self.paced = paced
        self._operator = SimulatedOperator(params, scenario, np.random.default_rng(self.seed))

    def experience(self) -> Experience:
        """What the simulated participant lived through in this trial (the input of their ratings)."""
        return self._operator.experience()

    def read(self, obs: Observation) -> Command:
        return self._operator.act(obs)

    def render_force(self, force: np.ndarray) -> None:
        pass

    def close(self) -> None:
        pass
