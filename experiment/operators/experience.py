"""What a simulated participant lived through in one trial: the input of their post-session ratings.

Everything here is recorded from the participant's own perception (the :class:`Observation` stream, seen
with the reaction delay) and their own intention (the voluntary command) — never from the condition's
name, the real robot or λ_min. :class:`ExperienceRecorder` is fed by the operator at every control step;
:meth:`ExperienceRecorder.summary` gives the trial's :class:`Experience`.

The quantities (their use is :mod:`experiment.operators.ratings`):

* time: ``duration_s`` (the last moment seen) and ``time_limit_s`` (what the participant was told: the
  observation's time left, else the scenario's limit from the paper's instructions);
* progress as shown: #1 the switches shown green (``shown_done`` of ``shown_total``), #2 the tiles shown
  visited; ``finished``: #1 the trial ended before the limit (it ends only on the last switch), #2 the
  participant ended it with every tile shown visited;
* ``failed_passes`` (#1): passes on which the estimated robot went over the red switch and it did not turn
  green (the paper's "multiple passes on the switch until the real robot finally activated it");
* the arrow (CG-V): seconds it was visible (``arrow_visible_s``, at least ``ARROW_VISIBLE_M`` long on
  screen), seconds heeded, and the mean cosine between the heeded arrow and the participant's own
  intended direction (``arrow_agreement`` ∈ [−1, 1]; steps without a direction of their own count 0);
* the force on the hand (CG-H): seconds felt (``force_felt_s``, at least ``FORCE_FELT_N``), its mean
  size, and its mean components along and against the intended direction (``force_along_n``,
  ``force_against_n``); while the participant holds still (no intended direction) the whole force
  pushes the hand off the point it holds: it counts as against.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

__all__ = ["ARROW_VISIBLE_M", "FORCE_FELT_N", "HOLD_SPEED", "Experience", "ExperienceRecorder"]

#: An arrow shorter than this (m, drawn on the floor) is not seen as guidance. Assumed: ~1 % of the 9 m
#: floor on a screen, a few pixels.
ARROW_VISIBLE_M = 0.02
#: A force smaller than this (N) is not felt. Of the order of force-detection thresholds at the hand
#: (≈ 0.05–0.1 N; Jones 1989, and Jones & Lederman 2006, ch. 5); assumed 0.1 N through a grasped handle.
FORCE_FELT_N = 0.1
#: An intended rate below this (m/s) is "holding still". Assumed (≈ 2 % of the 0.5 m/s top rate).
HOLD_SPEED = 0.02


@dataclass(frozen=True)
class Experience:
    """One trial as the participant lived it (module docstring); plain numbers, JSON-ready."""

    scenario: str
    duration_s: float
    time_limit_s: float
    finished: bool
    shown_done: int
    shown_total: int
    failed_passes: int = 0
    arrow_visible_s: float = 0.0
    arrow_heeded_s: float = 0.0
    arrow_agreement: float = 0.0
    force_felt_s: float = 0.0
    force_mean_n: float = 0.0
    force_along_n: float = 0.0
    force_against_n: float = 0.0

    @property
    def progress(self) -> float:
        """The share of the task shown done, in [0, 1]."""
        return self.shown_done / self.shown_total if self.shown_total > 0 else 0.0

    @property
    def time_used(self) -> float:
        """The share of the time limit used, in [0, 1]."""
        return min(1.0, max(0.0, self.duration_s / self.time_limit_s)) if self.time_limit_s > 0 else 1.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Experience:
        """From :meth:`to_dict` (keys this version does not know are ignored)."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


class ExperienceRecorder:
    """Running sums behind an :class:`Experience` (one per trial)."""

    def __init__(self, scenario: str, default_time_limit: float) -> None:
        self.scenario = scenario
        self.default_time_limit = float(default_time_limit)
        self.t_last = 0.0
        self.dt = 0.0
        self.time_limit: float | None = None
        self.time_left_last: float | None = None
        self.shown_done = 0
        self.shown_total = 0
        self.ended_by_self = False
        self.arrow_visible = self.arrow_heeded = self.arrow_cos = 0.0
        self.force_felt = self.force_sum = self.force_along = self.force_against = 0.0

    def see(self, t: float, dt: float, time_left: float | None) -> None:
        """A new observation at ``t`` (the current one: time is read off the screen clock)."""
        self.t_last, self.dt = float(t), float(dt)
        if time_left is not None:
            self.time_left_last = float(time_left)
            if self.time_limit is None:
                self.time_limit = float(t) + float(time_left)

    def progress(self, done: int, total: int) -> None:
        self.shown_done, self.shown_total = int(done), int(total)

    def arrow(self, ax: float, ay: float, heeded: bool, ux: float, uy: float, dt: float) -> None:
        """The arrow seen (delayed), whether heeded, and the intended command (ux, uy)."""
        size = math.hypot(ax, ay)
        if size < ARROW_VISIBLE_M:
            return
        self.arrow_visible += dt
        if heeded:
            self.arrow_heeded += dt
            u = math.hypot(ux, uy)
            if u >= HOLD_SPEED:
                self.arrow_cos += dt * (ax * ux + ay * uy) / (size * u)

    def force(self, fx: float, fy: float, ux: float, uy: float, dt: float) -> None:
        """The force on the hand now and the intended command (ux, uy)."""
        size = math.hypot(fx, fy)
        if size < FORCE_FELT_N:
            return
        self.force_felt += dt
        self.force_sum += dt * size
        u = math.hypot(ux, uy)
        if u >= HOLD_SPEED:
            along = (fx * ux + fy * uy) / u
            self.force_along += dt * max(0.0, along)
            self.force_against += dt * max(0.0, -along)
        else:
            self.force_against += dt * size

    def summary(self, failed_passes: int = 0) -> Experience:
        """The trial so far as an :class:`Experience`."""
        duration = self.t_last + self.dt
        limit = self.time_limit if self.time_limit is not None else self.default_time_limit
        if self.scenario == "power_grid":
            # the trial ends early only on the last switch: the participant saw it turn green
            left = self.time_left_last if self.time_left_last is not None else limit - self.t_last
            finished = left > 1.5 * self.dt if self.dt > 0 else False
            done = self.shown_total if finished else self.shown_done
        else:
            finished = self.ended_by_self and self.shown_done == self.shown_total
            done = self.shown_done
        felt = self.force_felt
        return Experience(
            scenario=self.scenario,
            duration_s=duration,
            time_limit_s=limit,
            finished=bool(finished),
            shown_done=int(done),
            shown_total=int(self.shown_total),
            failed_passes=int(failed_passes),
            arrow_visible_s=self.arrow_visible,
            arrow_heeded_s=self.arrow_heeded,
            arrow_agreement=self.arrow_cos / self.arrow_heeded if self.arrow_heeded > 0 else 0.0,
            force_felt_s=felt,
            force_mean_n=self.force_sum / felt if felt > 0 else 0.0,
            force_along_n=self.force_along / felt if felt > 0 else 0.0,
            force_against_n=self.force_against / felt if felt > 0 else 0.0,
        )
