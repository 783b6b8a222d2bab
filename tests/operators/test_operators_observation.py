"""The simulated operator sees only what a participant sees: the Observation carries no condition name, no
real-robot state and no λ_min — by its fields' names and types, and by what a real trial puts in it."""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
import pytest

from experiment.devices import SimulatedDevice
from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.operators import Observation, OperatorParams
from experiment.protocol import load_protocol
from experiment.trial import run_trial

# what a field may be: a number, or an array of numbers / booleans (no strings, no nested objects)
ALLOWED_TYPES = {float, np.ndarray, np.ndarray | None, float | None}
FORBIDDEN_WORDS = ("condition", "mode", "true", "truth", "real", "lambda", "lam", "eig", "covariance", "cov",
                   "information", "gramian", "schatten", "quality", "nees", "error", "feedback_kind", "name")


def test_observation_fields_name_nothing_a_participant_cannot_perceive():
    hints = typing.get_type_hints(Observation)
    for f in dataclasses.fields(Observation):
        assert hints[f.name] in ALLOWED_TYPES, f"Observation.{f.name}: {hints[f.name]} is not a number or an array"
        parts = f.name.lower().split("_")
        for word in FORBIDDEN_WORDS:
            assert word not in parts and word != f.name.lower(), f"Observation.{f.name} names {word!r}"
    # slots: nothing can be attached to an observation afterwards
    ob = Observation(0.0, 0.05, np.zeros(3), np.zeros(2), np.zeros((4, 2)))
    with pytest.raises((AttributeError, TypeError)):
        ob.condition = "CG-H"  # type: ignore[attr-defined]


class _Recorder(SimulatedDevice):
    """The simulated participant, keeping every observation it is given."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seen: list[Observation] = []

    def read(self, obs: Observation):
        self.seen.append(obs)
        return super().read(obs)


def _values(ob: Observation) -> list:
    return [getattr(ob, f.name) for f in dataclasses.fields(Observation)]


@pytest.mark.parametrize(("scenario", "kind", "condition"),
                         [("power_grid", "power_grid", "CG-H"), ("infrastructure_monitoring", "monitoring", "CG-V")])
def test_a_trial_shows_the_estimate_never_the_truth(tmp_path, scenario, kind, condition):
    protocol = load_protocol(scenario).with_time_limit(3.0)
    device = _Recorder(OperatorParams(), kind, 7)
    out = tmp_path / "t.mcap"
    result = run_trial(protocol, condition, 7, device, out=out)
    log = read_trial(out, [lf.TOPIC_TRUTH_POSE, lf.TOPIC_ESTIMATE_POSE, lf.TOPIC_COVARIANCE])
    truth = [p["pose"]["position"] for p in log.payloads(lf.TOPIC_TRUTH_POSE)]
    est = [p["pose"]["position"] for p in log.payloads(lf.TOPIC_ESTIMATE_POSE)]
    seen = device.seen
    assert len(seen) == result.steps
    lam = {round(float(x), 9) for x in result.lambda_series}
    for k, ob in enumerate(seen):
        for v in _values(ob):
            assert not isinstance(v, str | bytes | dict), f"step {k}: a {type(v).__name__} in the observation"
            if isinstance(v, float) and v != ob.t and v != ob.dt:
                assert round(v, 9) not in lam, f"step {k}: λ_min(P⁻¹) in the observation"
        if k >= 1:  # the observation of step k is the state after step k − 1, as logged
            x, y = float(ob.estimated_pose[0]), float(ob.estimated_pose[1])
            assert math.isclose(x, est[k - 1]["x"], abs_tol=1e-12) and math.isclose(y, est[k - 1]["y"], abs_tol=1e-12)
            assert math.hypot(x - truth[k - 1]["x"], y - truth[k - 1]["y"]) > 1e-6  # the truth differs
    # the guidance a participant perceives is there: the force in CG-H, the arrow in CG-V, never both
    if condition == "CG-H":
        assert all(ob.arrow is None for ob in seen) and any(ob.force is not None for ob in seen)
    else:
        assert all(ob.force is None for ob in seen) and any(ob.arrow is not None for ob in seen)


def test_the_switch_colours_come_from_the_display():
    from experiment.world.scenarios import PowerGridState

    pg = PowerGridState()
    ob = Observation.build(0.0, 0.05, [0, 0, 0], [0, 0], np.zeros((4, 2)), pg.display(), time_left=90.0)
    assert ob.switches_on is not None and ob.switches_on.dtype == bool and not ob.switches_on.any()
    assert ob.time_left == 90.0
