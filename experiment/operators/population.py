"""Parameter distributions of simulated participants: one draw per person, by seed.

Every person-specific parameter of :class:`~experiment.operators.model.OperatorParams` has an entry in
:data:`PARAM_SPECS`: its distribution, the interval it is truncated to (values outside are redrawn, so
there is no pile-up at the bounds), its unit and where the numbers come from. The numbers are
**modelling choices** informed by the cited literature, not measurements of the paper's participants
(the paper reports none); a lab piloting a design should vary them. The table is the single source of
truth: the sampler draws from it, the tests check the draws against it, and :func:`describe` prints it.

Device constants (``max_rate``, ``rate_gain``) and the perceptual thresholds of the model are not drawn:
they keep the defaults of :class:`OperatorParams` unless given as overrides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from experiment.operators.model import OperatorParams

__all__ = ["PARAM_SPECS", "ParamSpec", "describe", "format_spec", "sample_operator_params", "sample_population"]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's distribution.

    ``dist`` is ``"normal"`` (a = mean, b = sd), ``"lognormal"`` (a = median, b = sd of log),
    ``"uniform"`` (a = low, b = high), ``"loguniform"`` (a = low, b = high), ``"beta"`` (a, b shape
    parameters) or ``"integer"`` (uniform on a..b inclusive). Draws are truncated to [lo, hi].
    """

    dist: str
    a: float
    b: float
    lo: float
    hi: float
    unit: str
    source: str

    def draw(self, rng: np.random.Generator) -> float:
        for _ in range(100):
            x = self._draw_once(rng)
            if self.lo <= x <= self.hi:
                return x
        return float(min(max(x, self.lo), self.hi))  # pragma: no cover - needs a 1e-100 event

    def _draw_once(self, rng: np.random.Generator) -> float:
        if self.dist == "normal":
            return float(rng.normal(self.a, self.b))
        if self.dist == "lognormal":
            return float(self.a * math.exp(self.b * rng.standard_normal()))
        if self.dist == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.dist == "loguniform":
            return float(math.exp(rng.uniform(math.log(self.a), math.log(self.b))))
        if self.dist == "beta":
            return float(rng.beta(self.a, self.b))
        if self.dist == "integer":
            return float(rng.integers(int(self.a), int(self.b) + 1))
        raise ValueError(f"unknown distribution {self.dist!r}")  # pragma: no cover


#: Person-specific parameters, in the order they are drawn (changing the order changes every draw).
PARAM_SPECS: dict[str, ParamSpec] = {
    "delay": ParamSpec(
        "normal",
        0.25,
        0.03,
        0.18,
        0.35,
        "s",
        "simple visual reaction time ≈ 0.2–0.25 s in young adults (Luce 1986; Welford 1980); the "
        "effective time delay of the human in compensatory manual tracking is ≈ 0.15–0.3 s "
        "(McRuer & Jex 1967, crossover model)",
    ),
    "gain": ParamSpec(
        "lognormal",
        2.0,
        0.3,
        1.0,
        4.0,
        "1/s",
        "assumed: for an integrating (rate-controlled) plant the crossover model makes the "
        "human a gain K, crossover ω_c = K of a few rad/s (McRuer & Jex 1967); kept below π/(2·delay) "
        "so the delayed loop is stable",
    ),
    "max_speed": ParamSpec(
        "uniform",
        0.25,
        0.5,
        0.25,
        0.5,
        "m/s",
        "assumed: the fastest rate a person chooses to command, up to the device limit",
    ),
    "correction_time": ParamSpec(
        "lognormal",
        1.0,
        0.4,
        0.4,
        3.0,
        "s",
        "assumed: time constant with which the delayed sight of the controlled point corrects "
        "the efference-copy estimate of it (state estimation from a forward model and delayed feedback, "
        "Wolpert, Ghahramani & Jordan 1995; Smith-predictor hypothesis, Miall, Weir, Wolpert & Stein "
        "1993); kept above 2·delay/π, where the delayed correction loop is stable",
    ),
    "noise_const": ParamSpec(
        "lognormal",
        0.01,
        0.4,
        0.003,
        0.04,
        "m/s",
        "assumed: constant (signal-independent) part of the command noise, a few mm/s "
        "(hand tremor and drift through the position→rate map)",
    ),
    "noise_sdn": ParamSpec(
        "lognormal",
        0.1,
        0.35,
        0.04,
        0.25,
        "1",
        "signal-dependent motor noise: SD proportional to the command (Harris & Wolpert 1998); a "
        "coefficient of variation of the order of 5–20 % is assumed in that spirit",
    ),
    "noise_tau": ParamSpec(
        "uniform",
        0.1,
        0.4,
        0.1,
        0.4,
        "s",
        "assumed: correlation time of the Ornstein–Uhlenbeck noise (smooth, not white)",
    ),
    "compliance": ParamSpec(
        "loguniform",
        1.0 / 800.0,
        1.0 / 150.0,
        1.0 / 800.0,
        1.0 / 150.0,
        "m/N",
        "inverse of hand endpoint stiffness, stiffness log-uniform in 150–800 N/m: postural hand "
        "stiffness is of the order of 100–1000 N/m (Mussa-Ivaldi, Hogan & Bizzi 1985; Burdet et al. "
        "2001, who also show it is modulated by co-contraction)",
    ),
    "attention": ParamSpec(
        "beta",
        6.0,
        2.0,
        0.3,
        0.98,
        "1",
        "assumed: long-run fraction of time the arrow is heeded (mean 0.75); the paper reports "
        "users who found the guidance 'not useful' or 'distracting' (Sec. VI)",
    ),
    "attention_period": ParamSpec(
        "uniform",
        2.0,
        8.0,
        2.0,
        8.0,
        "s",
        "assumed: mean duration of one heed-the-arrow + ignore-it cycle",
    ),
    "visual_gain": ParamSpec(
        "lognormal",
        0.7,
        0.35,
        0.2,
        1.5,
        "1",
        "assumed: rate added per unit of displayed arrow while it is heeded",
    ),
    "overshoot": ParamSpec(
        "uniform",
        0.15,
        0.5,
        0.15,
        0.5,
        "m",
        "assumed (#1): how far beyond the switch the controlled point is aimed, along the "
        "robot's approach line, so that the path crosses the switch",
    ),
    "lateral_sd": ParamSpec(
        "uniform",
        0.03,
        0.15,
        0.03,
        0.15,
        "m",
        "assumed (#1): SD (per axis) of the aim jitter around the switch centre on each new "
        "pass — the line varies from pass to pass (the paper's users 'had to perform multiple passes', "
        "Sec. V)",
    ),
    "replan_period": ParamSpec(
        "uniform",
        0.3,
        0.8,
        0.3,
        0.8,
        "s",
        "intermittent re-planning of the goal (#2): the psychological refractory period and the "
        "intermittency of human control are ≈ 0.2–0.5 s (Craik 1947; Loram, Gollee, Lakie & "
        "Gawthrop 2011); the value assumed",
    ),
    "patience": ParamSpec(
        "lognormal",
        20.0,
        0.4,
        8.0,
        60.0,
        "s",
        "assumed (#2): time without a new tile shown visited after which the person gives up "
        "on the last few tiles and ends the trial",
    ),
    "give_up_count": ParamSpec(
        "integer",
        1,
        4,
        1,
        4,
        "tiles",
        "assumed (#2): 'nearly all' — at most this many tiles left when giving up",
    ),
    "guidance_uptake": ParamSpec(
        "beta",
        2.0,
        2.0,
        0.0,
        1.0,
        "1",
        "assumed: share of the motion the guidance (arrow heeded, force on the hand) causes that the person "
        "lets stand rather than steering back to their own aim — 0 resists it all, 1 goes with it; a broad "
        "Beta(2, 2) (mean 0.5) because the paper reports both kinds of users: some 'appreciated the "
        "capability of the visual arrow in providing the guiding information without forcing/pushing their "
        "motion', others the force 'gently pushing them toward the right direction, without the need of "
        "additional thinking' (Sec. VI); no figure for the split is given",
    ),
    "sweep_window": ParamSpec(
        "uniform",
        0.2,
        0.5,
        0.2,
        0.5,
        "1",
        "assumed (#2): the fraction of the loop ahead of the robot that the person places over unvisited "
        "tiles — 'they tended to position only a small part of the robot path on areas of interest (e.g., "
        "unvisited tiles)' (Sec. VI); 'small part' read as a fifth to a half of the loop",
    ),
}

_FIELD_NAMES = {f.name for f in fields(OperatorParams)}
assert set(PARAM_SPECS) <= _FIELD_NAMES, "PARAM_SPECS names a field OperatorParams lacks"


def sample_operator_params(
    seed: int | np.random.Generator | np.random.SeedSequence | None = None, **overrides
) -> OperatorParams:
    """Draw one simulated participant's parameters.

    ``seed`` is an int, a ``SeedSequence`` or a ``numpy.random.Generator`` (which is advanced). Keyword
    ``overrides`` fix any field of :class:`OperatorParams` (drawn or not, e.g. ``max_rate``); the
    other draws are the same with or without overrides.
    """
    unknown = sorted(set(overrides) - _FIELD_NAMES)
    if unknown:
        raise ValueError(
            f"unknown operator parameter(s) {', '.join(unknown)}; expected some of {', '.join(sorted(_FIELD_NAMES))}"
        )
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    values: dict[str, float | int] = {}
    for name, spec in PARAM_SPECS.items():
        x = spec.draw(rng)
        values[name] = int(round(x)) if spec.dist == "integer" else x
    values.update(overrides)
    return replace(OperatorParams(), **values)


def sample_population(n: int, seed: int | np.random.SeedSequence | None = 0, **overrides) -> list[OperatorParams]:
    """``n`` independent participants from one seed (children of a ``SeedSequence``)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return [sample_operator_params(np.random.default_rng(child), **overrides) for child in ss.spawn(n)]


def format_spec(name: str, s: ParamSpec) -> str:
    """One line of a distribution table: name, distribution, bounds, unit, source."""
    if s.dist == "normal":
        d = f"normal(mean {s.a:g}, sd {s.b:g})"
    elif s.dist == "lognormal":
        d = f"lognormal(median {s.a:g}, σ_log {s.b:g})"
    elif s.dist == "beta":
        d = f"beta({s.a:g}, {s.b:g})"
    elif s.dist == "integer":
        d = f"integer uniform {int(s.a)}..{int(s.b)}"
    else:
        d = f"{s.dist}({s.a:.4g}, {s.b:.4g})"
    return f"{name:18s} {d:38s} in [{s.lo:.4g}, {s.hi:.4g}] {s.unit:6s} — {s.source}"


def describe() -> str:
    """The distribution table as plain text (for docs and ``--help`` output)."""
    return "\n".join(format_spec(name, s) for name, s in PARAM_SPECS.items())
