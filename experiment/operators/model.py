"""A simulated participant: sees what a participant sees, commands the rate of the controlled point.

The observation (:class:`Observation`) is what the screen and the device give a participant at one
control step: the estimated robot, the path as displayed, the controlled point (the point s̃ ahead on the
path in #1, the path centroid in #2), the scenario's display (the switches and their colours — green
when on, the next one red; the tiles and which are shown visited, by the *estimated* robot), the arrow in
CG-V, the force on the hand in CG-H and the time left. The operator never sees the real robot, the
condition's name or λ_min (``tests/operators/test_operators_observation.py`` enforces it). The answer
(:class:`Command`) is ``u_h``, the rate of the controlled point in m/s (the paper's usr_d' = u_h,
Appendix eq. (10)), and whether the participant ends the trial.

Model, per control step (dt from the observation; all parameters in :class:`OperatorParams`, their
distributions and sources in :mod:`experiment.operators.population`)::

    o_d   = the observation of ``delay`` seconds ago (a FIFO of round(delay/dt) steps; nothing is
            commanded until the first one arrives)
    p̂     ← p̂ + u_h dt + (dt/correction_time)·(p(o_d) − p̂(t − delay))
            the internal estimate of the controlled point: an efference copy of the own command
            (forward model), corrected by the delayed sight of the point (Wolpert, Ghahramani & Jordan
            1995; Miall et al. 1993)
    g     = goal(o_d) + δ                           task strategy (below) + the guidance let stand
    u_vol = sat(gain · (g − p̂), max_speed)          proportional steering, the person's top speed
    u_vis = a(t) · visual_gain · arrow(o_d)          CG-V; a(t) ∈ {0, 1} is a two-state Markov chain,
                                                     heeding the arrow a fraction ``attention`` of the
                                                     time, one heed+ignore cycle per ``attention_period``
    n     = (noise_const + noise_sdn · |u_vol + u_vis|) · ξ(t)
            ξ: a unit-variance, 2-D Ornstein–Uhlenbeck process with time constant noise_tau
            (signal-dependent noise, Harris & Wolpert 1998)
    u_hap = rate_gain · compliance · F(now)          CG-H: the force displaces the hand through the arm's
                                                     compliance (1/stiffness) and the device maps hand
                                                     position to rate; mechanical, so not delayed
    u_h   = sat(u_vol + u_vis + n + u_hap, max_rate) the device's workspace-limited top rate
    δ     ← δ + dt · (guidance_uptake · (u_vis + u_hap) − δ / uptake_return)
            taking or resisting guidance: the share of the motion the guidance caused that the person
            lets stand instead of steering it back to their own aim (0: resist it all, 1: go with it),
            drifting back to their own aim with time constant ``uptake_return``. Without guidance δ = 0.

Strategies (on the delayed observation):

* #1 power grid: aim the controlled point beyond the next (red) switch along the line from the
  estimated robot to the switch, so the robot's path crosses it: ``overshoot`` plus a follow-through of
  ``follow_through`` × the gap the person sees between the robot and the point (at most ``lead_max``).
  The line is re-estimated while the robot is farther than ``freeze_radius`` and frozen closer in. When
  the estimated robot has gone past the aim point along that line (by min(exit_radius, 0.6·overshoot))
  and the switch did not turn green, the person re-approaches it from the other side, on a slightly
  different line (the aim point is the centre plus a fresh N(0, lateral_sd²·I) jitter each pass). A pass
  on which the estimated robot went over the switch (closest approach within ``pass_radius``) is a
  failed pass (:attr:`SimulatedOperator.total_failed_passes`) — the paper's "multiple passes on the
  switch until the real robot finally activated it" (Sec. VI).
* #2 monitoring: the sweep of :mod:`experiment.operators.strategies` — every ``replan_period`` the person
  shifts the centroid so that the stretch of path the robot drives next (``sweep_window`` of the loop,
  a small part) lies over the most tiles not shown visited, predicting the path to move rigidly with
  the centroid; they end the trial when the screen shows every tile visited (the paper: "users think to
  have completed the task while some tiles still need to be visited by the real robot"), or when at most
  ``give_up_count`` are left and no new tile has turned visited for ``patience`` seconds.

What the participant lives through is recorded (:class:`~experiment.operators.experience.Experience`,
:meth:`SimulatedOperator.experience`): the input of the post-session ratings
(:mod:`experiment.operators.ratings`).

Determinism: everything random comes from the ``numpy.random.Generator`` given to the constructor, in a
fixed order, so (params, seed, observation stream) → the same commands. :meth:`SimulatedOperator.reset`
clears the state but does not rewind the generator (give a fresh generator to replay).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from experiment.operators.experience import Experience, ExperienceRecorder
from experiment.operators.strategies import ahead_fraction, best_shift, nearest_drag, shift_grid
from experiment.protocol import lookup_scenario

__all__ = ["Command", "Observation", "OperatorParams", "SimulatedOperator", "shown_task"]


@dataclass(frozen=True, slots=True)
class Observation:
    """What a participant perceives at one control step (built by the trial loop).

    ``next_switch`` (#1) is the position of the next (red) switch, ``None`` when all are on;
    ``switches_on`` (S,) bool the switches shown green. ``tile_centres`` (K, 2) and ``tiles_visited``
    (K,) bool (#2) are the tiles and those *shown* visited (by the estimated robot). ``arrow`` (CG-V) is
    the visual guidance as drawn (m on the floor); ``force`` (CG-H) the haptic force in N on the hand.
    ``time_left`` the seconds left of the time limit as the participant knows it (``None``: not given;
    the operator then takes the scenario's limit from the paper's instructions). Arrays must not be
    changed after the observation is made (the operator keeps them for its reaction delay).
    """

    t: float
    dt: float
    estimated_pose: np.ndarray  # (3,) x, y, θ
    controlled_point: np.ndarray  # (2,)
    path_samples: np.ndarray  # (M, 2)
    next_switch: np.ndarray | None = None
    tile_centres: np.ndarray | None = None
    tiles_visited: np.ndarray | None = None
    arrow: np.ndarray | None = None
    force: np.ndarray | None = None
    switches_on: np.ndarray | None = None
    time_left: float | None = None

    @classmethod
    def build(
        cls,
        t: float,
        dt: float,
        estimated_pose: np.ndarray,
        controlled_point: np.ndarray,
        path_samples: np.ndarray,
        display: object | None = None,
        arrow: np.ndarray | None = None,
        force: np.ndarray | None = None,
        time_left: float | None = None,
        shown: tuple | None = None,
    ) -> Observation:
        """An observation from a scenario ``display()`` (``PowerGridDisplay`` or ``MonitoringDisplay``);
        ``shown``: ``shown_task(display)`` when the caller has it already (the display did not change)."""
        next_switch, tiles, visited, on = shown_task(display) if shown is None else shown
        return cls(
            float(t),
            float(dt),
            np.asarray(estimated_pose, dtype=float),
            np.asarray(controlled_point, dtype=float),
            np.asarray(path_samples, dtype=float),
            next_switch,
            tiles,
            visited,
            arrow,
            force,
            on,
            None if time_left is None else float(time_left),
        )


def shown_task(display: object | None) -> tuple[np.ndarray | None, ...]:
    """The task part of an :class:`Observation` from a scenario ``display()``: ``(next_switch, tile_centres,
    tiles_visited, switches_on)``, None where the scenario has none (all None without a display)."""
    if display is None:
        return None, None, None, None
    if hasattr(display, "next_position"):
        return display.next_position, None, None, getattr(display, "activated", None)
    if hasattr(display, "tile_centres"):
        return None, display.tile_centres, display.visited, None
    raise TypeError(f"not a scenario display: {type(display).__name__}")


@dataclass(frozen=True, slots=True)
class Command:
    """The operator's output: ``u_h`` (2,) rate of the controlled point in m/s; ``ended`` ends the trial."""

    u_h: np.ndarray
    ended: bool = False


@dataclass(frozen=True)
class OperatorParams:
    """One simulated participant. Defaults: a typical person (the medians of the population) and the
    device constants. Distributions and sources: :data:`experiment.operators.population.PARAM_SPECS`."""

    # person: timing and steering
    delay: float = 0.25  # s, visuomotor reaction delay
    gain: float = 2.0  # 1/s, position error → rate
    max_speed: float = 0.4  # m/s, fastest rate the person chooses to command
    correction_time: float = 1.0  # s, time constant of the visual correction of the internal estimate
    # person: motor noise
    noise_const: float = 0.01  # m/s
    noise_sdn: float = 0.1  # SD per unit command (coefficient of variation)
    noise_tau: float = 0.25  # s, OU correlation time
    # person: feedback
    compliance: float = 1.0 / 350.0  # m/N, inverse hand endpoint stiffness
    attention: float = 0.75  # fraction of time the arrow is heeded
    attention_period: float = 5.0  # s, mean heed+ignore cycle
    visual_gain: float = 0.7  # rate per unit of arrow when heeded
    guidance_uptake: float = 0.5  # share of the guidance-caused motion let stand (take 1 … resist 0)
    # person: scenario #1 strategy
    overshoot: float = 0.3  # m, aim beyond the switch
    lateral_sd: float = 0.08  # m, sideways re-aim after a failed pass
    # person: scenario #2 strategy
    replan_period: float = 0.5  # s
    sweep_window: float = 0.35  # fraction of the loop ahead of the robot the person places over tiles
    patience: float = 20.0  # s
    give_up_count: int = 2  # tiles
    # device (not drawn per person)
    max_rate: float = 0.5  # m/s, workspace-limited maximum rate of the controlled point
    rate_gain: float = 6.0  # 1/s, device position → rate (≈ max_rate over a ~8 cm half-workspace)
    # perception thresholds of the model (not drawn)
    pass_radius: float = 0.15  # m, "the robot went over the switch"
    exit_radius: float = 0.3  # m, "… and gone past it" by this much (capped at 0.6·overshoot)
    freeze_radius: float = 0.5  # m, approach line frozen closer than this
    hit_radius: float = 0.2  # m, #2: "the path goes over this tile"
    # strategy constants of the model (not drawn)
    follow_through: float = 1.0  # #1: aim this fraction of the visible robot→point gap past the switch
    lead_max: float = 1.5  # m, #1: … at most this far
    uptake_return: float = 3.0  # s, guidance let stand drifts back to the own aim with this time constant
    sweep_lead: float = 0.15  # #2: the loop fraction just ahead of the robot, reached before a correction acts
    shift_radius: float = 1.05  # m, #2: the largest centroid shift considered a small correction
    shift_step: float = 0.15  # m, #2: grid of the shifts considered
    shift_cost: float = 1.5  # tiles per m, #2: a smaller shift is preferred

    def __post_init__(self) -> None:
        positive = (
            "delay", "gain", "max_speed", "correction_time", "noise_tau", "attention_period", "visual_gain", "max_rate",
            "rate_gain", "replan_period", "sweep_window", "patience", "pass_radius", "exit_radius", "freeze_radius",
            "hit_radius", "lead_max", "uptake_return", "shift_radius", "shift_step",
        )  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and math.isfinite(v)):
                raise ValueError(f"operator parameter {name}: expected a finite number > 0, got {v!r}")
        nonneg = ("noise_const", "noise_sdn", "compliance", "overshoot", "lateral_sd", "follow_through", "sweep_lead",
                  "shift_cost")
        for name in nonneg:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"operator parameter {name}: expected a finite number ≥ 0, got {v!r}")
        for name in ("attention", "guidance_uptake"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"operator parameter {name}: expected a value in [0, 1], got {v!r}")
        if not self.sweep_lead + self.sweep_window <= 1.0:
            raise ValueError(f"operator parameters sweep_lead + sweep_window: expected ≤ 1 (a fraction of the loop), "
                             f"got {self.sweep_lead!r} + {self.sweep_window!r}")
        if self.give_up_count < 0:
            raise ValueError(f"operator parameter give_up_count: expected ≥ 0, got {self.give_up_count!r}")


_BLOCK = 512  # random numbers drawn per block


class SimulatedOperator:
    """A participant model for one scenario; call :meth:`act` once per control step.

    ``scenario`` is ``"power_grid"`` (#1) or ``"monitoring"`` (#2) (or an alias).
    """

    def __init__(self, params: OperatorParams, scenario: str, rng: np.random.Generator) -> None:
        self.params = params
        info = lookup_scenario(scenario)
        self.scenario = info.kind
        self._paper_time_limit = float(info.paper_time_limit_s)
        self.rng = rng
        self._shifts = shift_grid(params.shift_radius, params.shift_step)
        self.reset()

    # ------------------------------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start a new trial (clears the delay line, the noise, the strategy; keeps the generator)."""
        p = self.params
        self._n: int | None = None  # delay in steps, set from the first observation's dt
        self._buf: deque[tuple[Observation, float, float]] = deque()  # (obs, internal estimate then)
        self._pint: list[float] | None = None  # internal estimate of the controlled point now
        self._dt = 0.0
        self._ou = [0.0, 0.0]
        self._ou_a = 0.0
        self._ou_b = 0.0
        self._normals: list[float] = []
        self._ni = 0
        self._unif: list[float] = []
        self._ui = 0
        self._counted: tuple[tuple[np.ndarray, int], ...] = ()  # the last shown arrays' counts (_shown_count)
        self._attending: bool | None = None
        self._ended = False
        self._offset = [0.0, 0.0]  # δ: guidance-caused motion let stand
        self.goal: tuple[float, float] | None = None
        self.steps = 0
        self._rec = ExperienceRecorder(self.scenario, self._paper_time_limit)
        self._greens = 0  # switches seen turning green (when the display gives no colours)
        self._sw_seen: object = _UNSEEN
        # #1
        self._sw: tuple[float, float] | None = None
        self._dir = (1.0, 0.0)
        self._lat = (0.0, 0.0)  # aim offset from the switch centre (m, world frame)
        self._min_d = math.inf  # closest approach of the estimated robot to the switch, this pass
        self.passes = 0  # passes made over the current switch that did not activate it
        self.total_failed_passes = 0
        self._exit_r = min(p.exit_radius, 0.6 * p.overshoot)  # "gone past": beyond the aim point by this
        # #2
        self._next_replan = -math.inf
        self._nvis = -1
        self._t_progress = 0.0
        self.covering = 0  # tiles the chosen shift puts under the attended stretch (0: a drag)

    @property
    def delay_steps(self) -> int | None:
        """The reaction delay in control steps (known after the first observation)."""
        return self._n

    @property
    def attending(self) -> bool | None:
        return self._attending

    @property
    def guidance_offset(self) -> tuple[float, float]:
        """δ: the guidance-caused motion the person currently lets stand (m)."""
        return (self._offset[0], self._offset[1])

    def experience(self) -> Experience:
        """The trial so far as the participant lived it (the input of the ratings)."""
        return self._rec.summary(self.total_failed_passes)

    def _setup(self, dt: float) -> None:
        p = self.params
        if not dt > 0:
            raise ValueError(f"observation dt: expected > 0 s, got {dt!r}")
        self._dt = float(dt)
        self._n = max(0, int(round(p.delay / dt)))
        a = math.exp(-dt / p.noise_tau)
        self._ou_a = a
        self._ou_b = math.sqrt(max(0.0, 1.0 - a * a))
        # The OU noise starts in its stationary distribution; the attention chain in its stationary state.
        self._ou = [self._normal(), self._normal()]
        self._attending = self._uniform() < p.attention

    def _normal(self) -> float:
        if self._ni >= len(self._normals):
            self._normals = self.rng.standard_normal(_BLOCK).tolist()
            self._ni = 0
        x = self._normals[self._ni]
        self._ni += 1
        return x

    def _uniform(self) -> float:
        if self._ui >= len(self._unif):
            self._unif = self.rng.random(_BLOCK).tolist()
            self._ui = 0
        x = self._unif[self._ui]
        self._ui += 1
        return x

    def _shown_count(self, shown: np.ndarray) -> int:
        """How many of ``shown`` (tiles shown visited, switches shown on) are True. An observation's arrays
        never change (:class:`Observation`) and a display is shared by the steps it does not change in, so
        the counts of the last two arrays seen (the current and the delayed observation's) are kept."""
        for arr, n in self._counted:
            if arr is shown:
                return n
        n = int(np.count_nonzero(shown))
        self._counted = ((shown, n), *self._counted[:1])
        return n

    def _see_progress(self, obs: Observation) -> None:
        """The task's progress as the screen shows it now (for the experience)."""
        if obs.tiles_visited is not None:
            self._rec.progress(self._shown_count(obs.tiles_visited), int(obs.tiles_visited.shape[0]))
        elif obs.switches_on is not None:
            self._rec.progress(self._shown_count(obs.switches_on), int(obs.switches_on.shape[0]))
        elif self.scenario == "power_grid":
            sw = obs.next_switch
            key = None if sw is None else (float(sw[0]), float(sw[1]))
            if self._sw_seen is not _UNSEEN and key != self._sw_seen:
                self._greens += 1
            self._sw_seen = key
            self._rec.progress(self._greens, self._greens + (0 if sw is None else 1))

    # -------------------------------------------------------------------------------------------- act
    def act(self, obs: Observation) -> Command:
        """The command for this control step, given this step's observation."""
        p = self.params
        if self._n is None:
            self._setup(obs.dt)
        dt = self._dt
        self.steps += 1
        self._rec.see(obs.t, obs.dt, obs.time_left)
        self._see_progress(obs)
        if self._ended:
            return Command(np.zeros(2), True)
        if self._pint is None:
            cp0 = obs.controlled_point  # the point is on the screen before the trial starts
            self._pint = [float(cp0[0]), float(cp0[1])]
        pint = self._pint
        buf = self._buf
        buf.append((obs, pint[0], pint[1]))
        ux = uy = 0.0  # voluntary
        gx = gy = 0.0  # the heeded arrow's part
        if len(buf) > self._n:
            od, px_then, py_then = buf.popleft()
            # delayed visual correction of the internal estimate of the controlled point
            cp = od.controlled_point
            kc = dt / p.correction_time
            pint[0] += kc * (float(cp[0]) - px_then)
            pint[1] += kc * (float(cp[1]) - py_then)
            goal = self._goal_power_grid(od) if self.scenario == "power_grid" else self._goal_monitoring(od)
            self.goal = goal
            if self._ended:
                self._rec.ended_by_self = True
                return Command(np.zeros(2), True)
            if goal is not None:
                ux = p.gain * (goal[0] + self._offset[0] - pint[0])
                uy = p.gain * (goal[1] + self._offset[1] - pint[1])
                m = math.hypot(ux, uy)
                if m > p.max_speed:
                    s = p.max_speed / m
                    ux *= s
                    uy *= s
            if od.arrow is not None:
                gx, gy = self._heed_arrow(od.arrow, ux, uy, dt)
        return self._execute(obs, ux, uy, gx, gy, dt)

    def _heed_arrow(self, arrow: np.ndarray, ux: float, uy: float, dt: float) -> tuple[float, float]:
        """CG-V: the two-state attention chain (stationary P(heed) = attention); the heeded arrow's rate."""
        p = self.params
        if self._attending:
            on = p.attention * p.attention_period
            if p.attention < 1.0 and self._uniform() < dt / max(on, dt):
                self._attending = False
        else:
            off = (1.0 - p.attention) * p.attention_period
            if self._uniform() < dt / max(off, dt):
                self._attending = True
        ax, ay = float(arrow[0]), float(arrow[1])
        self._rec.arrow(ax, ay, bool(self._attending), ux, uy, dt)
        if self._attending:
            return p.visual_gain * ax, p.visual_gain * ay
        return 0.0, 0.0

    def _execute(self, obs: Observation, ux: float, uy: float, gx: float, gy: float, dt: float) -> Command:
        """Motor noise, the force on the hand, the device's limit; the guidance let stand; the efference copy."""
        p = self.params
        vx, vy = ux + gx, uy + gy
        ou = self._ou
        a, b = self._ou_a, self._ou_b
        ou[0] = a * ou[0] + b * self._normal()
        ou[1] = a * ou[1] + b * self._normal()
        sd = p.noise_const + p.noise_sdn * math.hypot(vx, vy)
        vx += sd * ou[0]
        vy += sd * ou[1]
        hx = hy = 0.0
        force = obs.force
        if force is not None:
            fx, fy = float(force[0]), float(force[1])
            kc = p.rate_gain * p.compliance
            hx, hy = kc * fx, kc * fy
            vx += hx
            vy += hy
            self._rec.force(fx, fy, ux, uy, dt)
        m = math.hypot(vx, vy)
        if m > p.max_rate:
            s = p.max_rate / m
            vx *= s
            vy *= s
        if gx or gy or hx or hy or self._offset[0] or self._offset[1]:
            y, r = p.guidance_uptake, dt / p.uptake_return
            self._offset[0] += y * (gx + hx) * dt - r * self._offset[0]
            self._offset[1] += y * (gy + hy) * dt - r * self._offset[1]
        # efference copy: the internal estimate moves with the command
        pint = self._pint
        pint[0] += vx * dt
        pint[1] += vy * dt
        return Command(np.array((vx, vy)), False)

    # ------------------------------------------------------------------------------------ #1 strategy
    def _goal_power_grid(self, od: Observation) -> tuple[float, float] | None:
        p = self.params
        sw = od.next_switch
        if sw is None:
            self._sw = None
            return None
        sx, sy = float(sw[0]), float(sw[1])
        est = od.estimated_pose
        rx, ry = float(est[0]), float(est[1])
        if self._sw is None or self._sw[0] != sx or self._sw[1] != sy:
            # a new switch is red: approach it along the line from the robot
            self._sw = (sx, sy)
            self._lat = (0.0, 0.0)
            self._min_d = math.inf
            self.passes = 0
            dx, dy = sx - rx, sy - ry
            dist = math.hypot(dx, dy)
            if dist > 1e-9:
                self._dir = (dx / dist, dy / dist)
            else:
                cp = od.controlled_point
                dx, dy = sx - float(cp[0]), sy - float(cp[1])
                dist = math.hypot(dx, dy)
                if dist > 1e-9:
                    self._dir = (dx / dist, dy / dist)
        # the aim point: the switch centre plus this pass's jitter
        ax, ay = sx + self._lat[0], sy + self._lat[1]
        dx, dy = ax - rx, ay - ry
        dist = math.hypot(dx, dy)
        if dist > p.freeze_radius:
            self._dir = (dx / dist, dy / dist)
        else:
            d_sw = math.hypot(sx - rx, sy - ry)  # "is the robot over the switch?" — the switch as drawn
            if d_sw < self._min_d:
                self._min_d = d_sw
            ux, uy = self._dir
            if -(dx * ux + dy * uy) > self._exit_r:
                # the robot has gone past the aim point along the approach line
                if self._min_d <= p.pass_radius:
                    # it went over the switch and the switch did not turn green: a failed pass
                    self.passes += 1
                    self.total_failed_passes += 1
                # make another pass from the other side, on a slightly different line: a fresh aim
                # jitter N(0, lateral_sd²·I) around the centre (world frame)
                self._lat = (p.lateral_sd * self._normal(), p.lateral_sd * self._normal())
                ax, ay = sx + self._lat[0], sy + self._lat[1]
                self._dir = (-ux, -uy)
                self._min_d = math.inf
        ux, uy = self._dir
        # follow-through: the robot trails the point along the path, so the point is led past the switch
        # by about the gap between them that the person sees (the robot then crosses the switch)
        cp = od.controlled_point
        lead = p.follow_through * min(math.hypot(float(cp[0]) - rx, float(cp[1]) - ry), p.lead_max)
        return (ax + (p.overshoot + lead) * ux, ay + (p.overshoot + lead) * uy)

    # ------------------------------------------------------------------------------------ #2 strategy
    def _goal_monitoring(self, od: Observation) -> tuple[float, float] | None:
        p = self.params
        visited = od.tiles_visited
        if visited is None or od.tile_centres is None:
            return None
        td = od.t
        nvis = self._shown_count(visited)
        if nvis > self._nvis:
            self._nvis = nvis
            self._t_progress = td
        left = visited.shape[0] - nvis
        if left == 0 or (left <= p.give_up_count and td - self._t_progress >= p.patience):
            self._ended = True
            return None
        if td >= self._next_replan:
            self._next_replan = td + p.replan_period
            self.goal = self._sweep(od)
        return self.goal

    def _sweep(self, od: Observation) -> tuple[float, float]:
        """The goal of one look: the centroid shifted so the attended stretch covers unvisited tiles."""
        p = self.params
        path = od.path_samples
        ahead = ahead_fraction(path, od.estimated_pose)
        stretch = path[(ahead >= p.sweep_lead) & (ahead <= p.sweep_lead + p.sweep_window)]
        if stretch.shape[0] == 0:
            stretch = path
        tiles = od.tile_centres[~od.tiles_visited]
        shift, self.covering = best_shift(stretch, tiles, self._shifts, p.hit_radius, p.shift_cost)
        if self.covering == 0:
            shift = nearest_drag(stretch, tiles)
        cp = od.controlled_point
        return (float(cp[0]) + float(shift[0]), float(cp[1]) + float(shift[1]))


_UNSEEN = object()  # no switch seen yet
