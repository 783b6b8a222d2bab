"""Simulated operators: a participant model that can be run thousands of times.

:class:`SimulatedOperator` turns the stream of :class:`Observation` (what a participant sees and feels)
into :class:`Command` (the rate ``u_h`` of the controlled point, and whether the trial is ended), with a
reaction delay, an internal forward model, signal-dependent Ornstein–Uhlenbeck motor noise, saturation,
an attention-gated response to the visual arrow (CG-V), an arm-compliance response to the haptic force
(CG-H), a trait for taking or resisting guidance, and the task strategies the paper saw people use
(:mod:`experiment.operators.model`, :mod:`experiment.operators.strategies`). What each participant lives
through is an :class:`Experience` (:mod:`experiment.operators.experience`), from which they answer the
post-session questionnaire (:mod:`experiment.operators.ratings`). :func:`sample_operator_params` and
:func:`sample_rater_params` draw one person by seed from the documented distributions
(:data:`PARAM_SPECS`, :data:`RATER_SPECS`, each with its source).
"""

from experiment.operators.experience import Experience, ExperienceRecorder
from experiment.operators.model import Command, Observation, OperatorParams, SimulatedOperator
from experiment.operators.population import (
    PARAM_SPECS,
    ParamSpec,
    describe,
    sample_operator_params,
    sample_population,
)
from experiment.operators.ratings import (
    RATER_SPECS,
    RaterParams,
    describe_raters,
    experienced_score,
    rate_session,
    rater_seed,
    sample_rater_params,
)

__all__ = [
    "PARAM_SPECS",
    "RATER_SPECS",
    "Command",
    "Experience",
    "ExperienceRecorder",
    "Observation",
    "OperatorParams",
    "ParamSpec",
    "RaterParams",
    "SimulatedOperator",
    "describe",
    "describe_raters",
    "experienced_score",
    "rate_session",
    "rater_seed",
    "sample_operator_params",
    "sample_population",
    "sample_rater_params",
]
