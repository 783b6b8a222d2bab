"""Post-session ratings of a simulated participant, from what happened to them in each condition.

The paper's questionnaire: after the session, each condition's perceived effectiveness on an 11-point
scale, 0 "very low" … 10 "very high", and the preferred condition (Sec. V). A simulated participant
answers from their :class:`~experiment.operators.experience.Experience` of each trial — what they saw and
felt — through the model below with per-participant attitudes (:class:`RaterParams`, drawn by
:func:`sample_rater_params` from :data:`RATER_SPECS`). The condition's name is never an input: two
trials with the same experience get the same expected rating whatever their condition.

Model, per scenario and condition (``e`` the trial's experience, ``r`` the person's attitudes)::

    score = r.w_progress · (progress − 1)                 the task shown done (switches green, tiles shown)
          − r.w_time · (time_used − ½)                    the share of the time limit used ("as fast as possible")
          − r.w_unfinished · [not finished]               ran out of time (or gave up)
          − r.w_fail · min(failed_passes, MAX_FAILS)      the robot went over the switch and it stayed red:
                                                          "users becoming quickly frustrated" (Sec. VI)
          + a · (r.guidance_credit − r.style)             the arrow was on screen a share a of the trial …
          + h · r.w_agreement · agreement                 … heeded a share h, agreeing with the own aim
          + f · (r.guidance_credit + r.style)             a force was felt a share f of the trial …
          + f · r.w_agreement · (along − against) / FORCE_REF   … helping or fighting the hand
    x      = r.baseline + score + ε,   ε ~ N(0, r.noise_sd²)   (one draw per rating, scenarios and
                                                                conditions in sorted order)
    rating = clip(round(x), 0, 10)

``guidance_credit`` is what the person grants guidance for itself (they were told what it is for);
``style`` tilts it towards the force (> 0) or the arrow (< 0). The preferred condition is the highest
rating, a tie broken by the higher x. Every weight is in rating points; :data:`RATER_SPECS` gives the
distributions and where their numbers come from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

from experiment.operators.experience import Experience
from experiment.operators.population import ParamSpec, format_spec

__all__ = [
    "FORCE_REF",
    "MAX_FAILS",
    "RATER_SPECS",
    "RaterParams",
    "describe_raters",
    "experienced_score",
    "rate_session",
    "rater_seed",
    "sample_rater_params",
]

#: N: a force of this size, all along (or all against) the own aim, counts w_agreement points. Assumed:
#: a clearly felt, steady push (the shipped protocols cap the force at 5 N).
FORCE_REF = 5.0
#: Failed passes beyond this many add no more frustration. Assumed.
MAX_FAILS = 4
_RATER_STREAM = 0x52415445  # "RATE": the ratings' draws are independent of the operator's


@dataclass(frozen=True)
class RaterParams:
    """One simulated participant's attitudes (defaults: the medians of :data:`RATER_SPECS`)."""

    baseline: float = 6.0
    noise_sd: float = 0.75
    w_progress: float = 4.0
    w_time: float = 2.0
    w_unfinished: float = 1.0
    w_fail: float = 0.75
    guidance_credit: float = 1.0
    style: float = 0.0
    w_agreement: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ValueError(f"rater parameter {f.name}: expected a finite number, got {v!r}")
        for name in ("noise_sd", "w_progress", "w_time", "w_unfinished", "w_fail", "w_agreement"):
            if getattr(self, name) < 0:
                raise ValueError(f"rater parameter {name}: expected ≥ 0, got {getattr(self, name)!r}")


#: The attitudes' distributions, in draw order (changing the order changes every draw).
RATER_SPECS: dict[str, ParamSpec] = {
    "baseline": ParamSpec(
        "normal", 6.0, 1.2, 2.0, 9.0, "points",
        "assumed: the personal level at which a person uses a 0–10 scale (response styles differ between "
        "people: Baumgartner & Steenkamp 2001) — the rating of a condition done in half the time with no "
        "guidance; a mid-upper level (6) as raters of tools they were trained on tend to give",
    ),
    "noise_sd": ParamSpec(
        "uniform", 0.5, 1.0, 0.5, 1.0, "points",
        "assumed: the response noise of one 0–10 item (its test–retest spread of about ±1 point)",
    ),
    "w_progress": ParamSpec(
        "lognormal", 4.0, 0.3, 1.5, 8.0, "points",
        "assumed: rating points between none and all of the task shown done",
    ),
    "w_time": ParamSpec(
        "lognormal", 2.0, 0.4, 0.5, 5.0, "points",
        "assumed: rating points between finishing at once and using the whole limit (participants were "
        "'asked to complete the task as fast as possible', Sec. V-A)",
    ),
    "w_unfinished": ParamSpec(
        "lognormal", 1.0, 0.4, 0.3, 3.0, "points",
        "assumed: the extra penalty of running out of time (or giving up) with the task not shown done",
    ),
    "w_fail": ParamSpec(
        "lognormal", 0.75, 0.4, 0.2, 2.0, "points",
        "points per failed pass (at most MAX_FAILS = 4): the paper's users, passing over the switch again "
        "and again 'until the real robot finally activated it', became 'quickly frustrated' (Sec. VI); "
        "the size is assumed",
    ),
    "guidance_credit": ParamSpec(
        "normal", 1.0, 1.2, -3.0, 4.0, "points",
        "what a person grants guidance for itself (they were told what it is for): N(1.0, 1.2) puts "
        "P(credit < 0) = 0.20, the paper's 'two users out of ten judging both CG-V and CG-H \"not useful\" "
        "and \"distracting\"' (Sec. VI); the scale (1.2 points) is assumed",
    ),
    "style": ParamSpec(
        "normal", 0.0, 0.75, -2.0, 2.0, "points",
        "tilt of the credit towards the force (> 0) or the arrow (< 0): 'one group of users appreciated the "
        "capability of the visual arrow (...) another group of users appreciated the capability of force "
        "feedback' (Sec. VI); symmetric (no preference on average) and its size assumed",
    ),
    "w_agreement": ParamSpec(
        "lognormal", 1.0, 0.4, 0.3, 3.0, "points",
        "assumed: points for guidance that all along agreed with the own aim (a force of FORCE_REF = 5 N "
        "along it) against guidance that all along opposed it — help against a fight with the hand",
    ),
}
_RATER_FIELDS = {f.name for f in fields(RaterParams)}
assert set(RATER_SPECS) == _RATER_FIELDS, "RATER_SPECS and RaterParams differ"


def rater_seed(person_seed: int) -> np.random.SeedSequence:
    """The seed of a person's attitudes, from the seed of their operator parameters (same person)."""
    return np.random.SeedSequence([int(person_seed), _RATER_STREAM])


def sample_rater_params(
    seed: int | np.random.Generator | np.random.SeedSequence | None = None, **overrides: float
) -> RaterParams:
    """Draw one person's attitudes (``overrides`` fix any of them; the other draws do not change)."""
    unknown = sorted(set(overrides) - _RATER_FIELDS)
    if unknown:
        raise ValueError(f"unknown rater parameter(s) {', '.join(unknown)}; expected some of "
                         f"{', '.join(sorted(_RATER_FIELDS))}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    values = {name: spec.draw(rng) for name, spec in RATER_SPECS.items()}
    values.update(overrides)
    return replace(RaterParams(), **values)


def experienced_score(e: Experience, r: RaterParams) -> float:
    """The score of one trial's experience (module docstring), in rating points."""
    s = (r.w_progress * (e.progress - 1.0) - r.w_time * (e.time_used - 0.5)
         - r.w_unfinished * (0.0 if e.finished else 1.0) - r.w_fail * min(e.failed_passes, MAX_FAILS))
    d = e.duration_s
    if d > 0 and e.arrow_visible_s > 0:
        s += (e.arrow_visible_s / d) * (r.guidance_credit - r.style)
        s += (e.arrow_heeded_s / d) * r.w_agreement * e.arrow_agreement
    if d > 0 and e.force_felt_s > 0:
        f = e.force_felt_s / d
        s += f * (r.guidance_credit + r.style)
        s += f * r.w_agreement * (e.force_along_n - e.force_against_n) / FORCE_REF
    return s


def rate_session(
    experiences: Mapping[str, Mapping[str, Experience]],
    rater: RaterParams,
    rng: np.random.Generator | int,
    scale: tuple[int, int] = (0, 10),
) -> tuple[dict[str, dict[str, int]], dict[str, str]]:
    """``(ratings[scenario][condition], preferred[scenario])`` from ``experiences[scenario][condition]``."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    lo, hi = scale
    ratings: dict[str, dict[str, int]] = {}
    preferred: dict[str, str] = {}
    for scenario in sorted(experiences):
        per = experiences[scenario]
        if not per:
            raise ValueError(f"simulated ratings: no trials for scenario {scenario}")
        xs: dict[str, float] = {}
        for condition in sorted(per):
            x = rater.baseline + experienced_score(per[condition], rater) + float(rng.normal(0.0, rater.noise_sd))
            xs[condition] = x
        ratings[scenario] = {c: int(min(hi, max(lo, math.floor(x + 0.5)))) for c, x in xs.items()}
        preferred[scenario] = max(xs, key=lambda c: (ratings[scenario][c], xs[c]))
    return ratings, preferred


def describe_raters() -> str:
    """The attitudes' distribution table as plain text."""
    return "\n".join(format_spec(name, s) for name, s in RATER_SPECS.items())
