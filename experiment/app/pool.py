"""The pool of simulated participants for power analysis: each runs every trial of the study once.

A pool participant is a simulated participant exactly as in ``navstudy demo``: pseudonym ``SIM0001``, …;
the person's operator parameters drawn from :func:`experiment.app.demo.person_seed` (pool seed,
pseudonym); each trial's seed :func:`participants.counterbalance.trial_seed` (pool seed, pseudonym,
scenario, condition, attempt 1) and the device's seed derived from it as the demo does. Every trial is
run **metrics only** (:func:`experiment.trial.run_trial` with ``out=None``: the outcome, no MCAP file —
the same metrics the report recomputes from a file). After the trials each participant answers the
post-session questionnaire as the demo's simulated participants do
(:func:`participants.questionnaire.simulated_ratings` of their own results, seeded by pool seed and
pseudonym).

Each trial is one engine task whose key hashes (:func:`trial_inputs`) the protocol text, the condition,
the seeds, the operator's parameters and the build id. So the pool is cached by content: a second run
with the same protocols, seed and build — more studies, other sizes, a larger pool — reads the trials it
already has from the cache and runs only the new ones.

The simulated operator has no learning or fatigue: the order in which a participant does the trials does
not change them, so the pool is run once and studies reorder its trials by their own plan.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import pandas as pd

from experiment import build_id
from experiment.app.demo import person_seed
from experiment.app.engine import Engine, Job, content_key
from experiment.devices import SimulatedDevice
from experiment.operators.model import OperatorParams
from experiment.operators.population import sample_operator_params
from experiment.protocol import Protocol, parse_protocol
from participants.counterbalance import derive_seed, trial_seed

TRIAL_KIND = "trial"
SUBJECT, WITHIN = "participant", "condition"


@dataclass(frozen=True)
class TrialTask:
    """Everything one metrics-only trial depends on (picklable; :meth:`key` names it)."""

    protocol_text: str
    condition: str
    seed: int
    operator: OperatorParams
    operator_seed: int
    build: str

    def key(self) -> str:
        return content_key(TRIAL_KIND, trial_inputs(self))


def trial_inputs(task: TrialTask) -> dict[str, Any]:
    """The hashed inputs of a trial task (JSON-ready)."""
    return {
        "protocol": task.protocol_text,
        "condition": task.condition,
        "seed": int(task.seed),
        "operator": asdict(task.operator),
        "operator_seed": int(task.operator_seed),
        "build": task.build,
    }


@lru_cache(maxsize=16)
def _protocol(text: str) -> Protocol:
    return parse_protocol(text, "<pool protocol>")


def metrics_trial(task: TrialTask) -> dict[str, Any]:
    """Run one trial without a file and return its outcome (the ``/trial/outcome`` payload)."""
    from experiment.trial import run_trial

    protocol = _protocol(task.protocol_text)
    kind = protocol.kind.kind
    device = SimulatedDevice(task.operator, kind, task.operator_seed, label="simulated")
    return run_trial(protocol, task.condition, task.seed, device, out=None).outcome


VALIDATION_KIND = "validation-trial"


@dataclass(frozen=True)
class ValidationTrial(TrialTask):
    """A power pool's metrics-only trial whose result also holds what the simulated participant lived
    through (so it is cached under a kind of its own)."""

    def key(self) -> str:
        return content_key(VALIDATION_KIND, trial_inputs(self))


def validation_trial(task: ValidationTrial) -> dict:
    """Run one trial without a file: ``{"outcome": the /trial/outcome payload, "experience": …}``."""
    from experiment.trial import run_trial

    protocol = _protocol(task.protocol_text)
    device = SimulatedDevice(task.operator, protocol.kind.kind, task.operator_seed, label="simulated")
    outcome = run_trial(protocol, task.condition, task.seed, device, out=None).outcome
    return {"outcome": outcome, "experience": device.experience().to_dict()}


@dataclass(frozen=True)
class PoolSpec:
    """A pool: the scenarios' protocol texts (study order), the conditions, the seed, its size, fixed operator
    parameters (``operator_overrides``, e.g. from a sweep) and the questionnaire scale."""

    scenarios: tuple[tuple[str, str], ...]  # (scenario name, protocol text)
    conditions: tuple[str, ...]
    seed: int
    size: int
    operator_overrides: tuple[tuple[str, Any], ...] = ()
    rating_scale: tuple[int, int] = (0, 10)
    build: str = field(default_factory=build_id)

    @property
    def key(self) -> str:
        """The population's content hash (every input but the size: a larger pool extends a smaller one)."""
        return content_key("pool", {
            "scenarios": [list(s) for s in self.scenarios], "conditions": list(self.conditions),
            "seed": int(self.seed), "operator_overrides": [list(o) for o in self.operator_overrides],
            "rating_scale": list(self.rating_scale), "build": self.build,
        })

    @property
    def trials_per_participant(self) -> int:
        return len(self.scenarios) * len(self.conditions)


def pseudonyms(size: int) -> list[str]:
    return [f"SIM{i:04d}" for i in range(1, size + 1)]


def participant_params(spec: PoolSpec, pseudonym: str) -> OperatorParams:
    return sample_operator_params(person_seed(spec.seed, pseudonym), **dict(spec.operator_overrides))


def pool_tasks(spec: PoolSpec) -> list[tuple[str, str, str, TrialTask]]:
    """``(pseudonym, scenario, condition, task)`` for every trial of the pool."""
    out = []
    for who in pseudonyms(spec.size):
        params = participant_params(spec, who)
        for scenario, text in spec.scenarios:
            for condition in spec.conditions:
                seed = trial_seed(spec.seed, who, scenario, condition, 1)
                out.append((who, scenario, condition, TrialTask(text, condition, seed, params, seed ^ 0x5EED,
                                                                spec.build)))
    return out


@dataclass
class Pool:
    """The pool's ``trials`` (participant, scenario, condition, the outcome's metrics) and ``ratings``
    (participant, scenario, condition, rating) — the two tables a study of the report is made of."""

    spec: PoolSpec
    trials: pd.DataFrame
    ratings: pd.DataFrame
    computed: int = 0
    cached: int = 0


def build_pool(engine: Engine, spec: PoolSpec) -> Pool:
    """Run (or read from the cache) every trial of the pool, then the simulated questionnaires."""
    tasks = pool_tasks(spec)
    jobs = [Job(t.key(), metrics_trial, (t,), f"{who} {scen} {cond}") for who, scen, cond, t in tasks]
    before = (engine.stats.cached.get(TRIAL_KIND, 0), engine.stats.computed.get(TRIAL_KIND, 0))
    outcomes = engine.run(TRIAL_KIND, jobs, desc=f"pool of {spec.size}: trials")
    rows = [{**out, SUBJECT: who, "scenario": scen, WITHIN: cond, "simulated": True}  # the study's names
            for (who, scen, cond, _), out in zip(tasks, outcomes, strict=True)]
    trials = pd.DataFrame(rows)
    return Pool(spec, trials, pool_ratings(spec, trials),
                computed=engine.stats.computed.get(TRIAL_KIND, 0) - before[1],
                cached=engine.stats.cached.get(TRIAL_KIND, 0) - before[0])


def pool_ratings(spec: PoolSpec, trials: pd.DataFrame) -> pd.DataFrame:
    """Each pool participant's simulated 0–10 ratings of every condition, from their own trials."""
    from participants.questionnaire import simulated_ratings

    rows = []
    metrics = [c for c in trials.columns if c not in (SUBJECT, "scenario", WITHIN, "simulated")]
    for who, mine in trials.groupby(SUBJECT, sort=False):
        perf = {s: {r[WITHIN]: _clean({m: r[m] for m in metrics}) for _, r in part.iterrows()}
                for s, part in mine.groupby("scenario", sort=False)}
        rng = np.random.default_rng(derive_seed("ratings", spec.seed, who))
        answers = simulated_ratings(perf, rng, scale=spec.rating_scale)
        for scenario, per in answers.ratings.items():
            rows += [{SUBJECT: who, "scenario": scenario, WITHIN: c, "rating": int(v)} for c, v in per.items()]
    return pd.DataFrame(rows, columns=[SUBJECT, "scenario", WITHIN, "rating"])


def _clean(metrics: dict[str, Any]) -> dict[str, Any]:
    """A trial's metrics with NaN (a metric the scenario has not) as None."""
    return {k: (None if isinstance(v, float) and v != v else v) for k, v in metrics.items()}
