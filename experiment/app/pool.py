"""The pool of simulated participants for power analysis: each runs every trial of the study once.

A pool participant is a simulated participant exactly as in ``navstudy demo`` and ``navstudy validate``:
pseudonym ``SIM0001``, …; the person's operator parameters drawn from
:func:`experiment.app.demo.person_seed` (pool seed, pseudonym); each trial's seed
:func:`participants.counterbalance.trial_seed` (pool seed, pseudonym, scenario, condition, attempt 1) and
the device's seed derived from it as the demo does. Every trial is run **metrics only**
(:func:`experiment.trial.run_trial` with ``out=None``: the outcome, no MCAP file — the same metrics the
report recomputes from a file) and keeps what the participant lived through
(:meth:`experiment.devices.SimulatedDevice.experience`). After the trials each participant answers the
post-session questionnaire as the demo's simulated participants do (:func:`session_ratings`:
:func:`experiment.operators.ratings.rate_session` of their own experiences, their attitudes
:func:`~experiment.operators.ratings.sample_rater_params` of
:func:`~experiment.operators.ratings.rater_seed` of their person seed, the noise seeded by pool seed and
pseudonym). The condition's name is never an input of a rating.

Each trial is one engine task whose key hashes (:func:`trial_inputs`) the protocol text, the condition,
the seeds, the operator's parameters and the build id, under the kind :data:`EXPERIENCED_KIND` (a result
is the outcome *and* the experience). So the pool is cached by content: a second run with the same
protocols, seed and build — more studies, other sizes, a larger pool — reads the trials it already has
from the cache and runs only the new ones; ``navstudy validate`` with the same seed shares them. The
pool's own key (:attr:`PoolSpec.key`, which names the cached study batches) also holds the rating model
(:data:`RATING_MODEL`), so a pool rated by an older model is never reused.

The simulated operator has no learning or fatigue: the order in which a participant does the trials does
not change them, so the pool is run once and studies reorder its trials by their own plan.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from typing import Any

import numpy as np
import pandas as pd

from experiment import build_id
from experiment.app.demo import person_seed
from experiment.app.engine import Engine, Job, content_key
from experiment.devices import SimulatedDevice
from experiment.operators.experience import Experience
from experiment.operators.model import OperatorParams
from experiment.operators.population import sample_operator_params
from experiment.protocol import Protocol, parse_protocol
from participants.counterbalance import derive_seed, trial_seed

TRIAL_KIND = "trial"
EXPERIENCED_KIND = "experienced-trial"
#: The questionnaire model of the pool (part of :attr:`PoolSpec.key`): each condition rated from the
#: participant's experience of its trial (:mod:`experiment.operators.ratings`).
RATING_MODEL = "rate_session(experience)"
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

    def experienced(self) -> ExperiencedTrial:
        """The same trial, whose result also holds the participant's experience."""
        return ExperiencedTrial(*(getattr(self, f.name) for f in fields(TrialTask)))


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


def _run(task: TrialTask) -> tuple[dict[str, Any], SimulatedDevice]:
    from experiment.trial import run_trial

    protocol = _protocol(task.protocol_text)
    device = SimulatedDevice(task.operator, protocol.kind.kind, task.operator_seed, label="simulated")
    return run_trial(protocol, task.condition, task.seed, device, out=None).outcome, device


def metrics_trial(task: TrialTask) -> dict[str, Any]:
    """Run one trial without a file and return its outcome (the ``/trial/outcome`` payload)."""
    return _run(task)[0]


@dataclass(frozen=True)
class ExperiencedTrial(TrialTask):
    """A metrics-only trial whose result also holds what the simulated participant lived through (so it is
    cached under a kind of its own): the power pool's and ``navstudy validate``'s trials."""

    def key(self) -> str:
        return content_key(EXPERIENCED_KIND, trial_inputs(self))


def experienced_trial(task: TrialTask) -> dict:
    """Run one trial without a file: ``{"outcome": the /trial/outcome payload, "experience": …}``."""
    outcome, device = _run(task)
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
            "rating_scale": list(self.rating_scale), "ratings": RATING_MODEL, "build": self.build,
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


Lived = dict[str, dict[str, dict[str, Experience]]]  # participant → scenario → condition → experience


@dataclass
class Pool:
    """The pool's ``trials`` (participant, scenario, condition, the outcome's metrics), what each participant
    lived through (``experiences[participant][scenario][condition]``) and their ``ratings`` (participant,
    scenario, condition, rating, preferred) — the trials and ratings are the tables a study is made of."""

    spec: PoolSpec
    trials: pd.DataFrame
    ratings: pd.DataFrame
    experiences: Lived = field(default_factory=dict)
    computed: int = 0
    cached: int = 0


def build_pool(engine: Engine, spec: PoolSpec) -> Pool:
    """Run (or read from the cache) every trial of the pool, then the simulated questionnaires."""
    tasks = pool_tasks(spec)
    jobs = [Job(t.experienced().key(), experienced_trial, (t,), f"{who} {scen} {cond}")
            for who, scen, cond, t in tasks]
    before = (engine.stats.cached.get(EXPERIENCED_KIND, 0), engine.stats.computed.get(EXPERIENCED_KIND, 0))
    results = engine.run(EXPERIENCED_KIND, jobs, desc=f"pool of {spec.size}: trials")
    rows, lived = [], {}
    for (who, scen, cond, _), res in zip(tasks, results, strict=True):
        rows.append({**res["outcome"], SUBJECT: who, "scenario": scen, WITHIN: cond, "simulated": True})
        lived.setdefault(who, {}).setdefault(scen, {})[cond] = Experience.from_dict(res["experience"])
    return Pool(spec, pd.DataFrame(rows), pool_ratings(spec, lived), lived,
                computed=engine.stats.computed.get(EXPERIENCED_KIND, 0) - before[1],
                cached=engine.stats.cached.get(EXPERIENCED_KIND, 0) - before[0])


def session_ratings(seed: int, pseudonym: str, lived: Mapping[str, Mapping[str, Experience]],
                    scale: tuple[int, int] = (0, 10)) -> tuple[dict[str, dict[str, int]], dict[str, str]]:
    """One simulated participant's questionnaire, as ``navstudy demo`` answers it
    (:func:`experiment.app.demo.answer_from_experience`): ``(ratings[scenario][condition],
    preferred[scenario])`` from ``lived[scenario][condition]``."""
    from experiment.operators.ratings import rate_session, rater_seed, sample_rater_params

    rater = sample_rater_params(rater_seed(person_seed(seed, pseudonym)))
    rng = np.random.default_rng(derive_seed("ratings", seed, pseudonym))
    return rate_session(lived, rater, rng, scale)


def pool_ratings(spec: PoolSpec, lived: Lived) -> pd.DataFrame:
    """Each pool participant's simulated ratings of every condition (:func:`session_ratings`)."""
    rows = []
    for who, per in lived.items():
        ratings, preferred = session_ratings(spec.seed, who, per, spec.rating_scale)
        for scenario, by_condition in ratings.items():
            rows += [{SUBJECT: who, "scenario": scenario, WITHIN: c, "rating": int(v),
                      "preferred": int(preferred[scenario] == c)} for c, v in by_condition.items()]
    return pd.DataFrame(rows, columns=[SUBJECT, "scenario", WITHIN, "rating", "preferred"])
