"""A simulated participant: sees what a participant sees, commands the rate of the controlled point.

The observation (:class:`Observation`) is what the screen and the device give a participant at one
control step: the estimated robot, the path as displayed, the controlled point (the point s̃ ahead on the
path in #1, the path centroid in #2), the scenario's display (the next switch; the tiles and which are
shown visited — by the *estimated* robot), the arrow in CG-V and the force on the hand in CG-H. The
operator never sees the real robot. The answer (:class:`Command`) is ``u_h``, the rate of the controlled
point in m/s (the paper's usr_d' = u_h, Appendix eq. 10), and whether the participant ends the trial.

Model, per control step (dt from the observation; all parameters in :class:`OperatorParams`, their
distributions and sources in :mod:`experiment.operators.population`)::

    o_d   = the observation of ``delay`` seconds ago (a FIFO of round(delay/dt) steps; nothing is
            commanded until the first one arrives)
    p̂     ← p̂ + u_h dt + (dt/correction_time)·(p(o_d) − p̂(t − delay))
            the internal estimate of the controlled point: an efference copy of the own command
            (forward model), corrected by the delayed sight of the point (Wolpert, Ghahramani & Jordan
            1995; Miall et al. 1993) — the person does not wind up when the controller holds the point
            back for a while (the point s̃ ahead in #1 does not always follow usr_d at once)
    g     = goal(o_d)                               task strategy, below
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

Strategies (on the delayed observation):

* #1 power grid: aim the controlled point beyond the next switch along the line from the estimated
  robot to the switch, so the robot's path crosses it: ``overshoot`` plus a follow-through of
  ``follow_through`` × the gap the person sees between the robot and the point (at most ``lead_max``) —
  the robot trails the point along the path, so a point parked just past the switch makes the robot
  circle the point instead of crossing the switch. The line is re-estimated while the robot is
  farther than ``freeze_radius`` and frozen closer in. When the estimated robot has gone past
  the aim point along that line (by min(exit_radius, 0.6·overshoot)) and the switch is still the next
  one (did not turn green), the person makes another pass from the other side, on a slightly different
  line (the aim point is the centre plus a fresh N(0, lateral_sd²·I) jitter each pass). A pass on
  which the estimated robot went over the switch (closest approach within ``pass_radius``) is counted
  as failed (:attr:`SimulatedOperator.total_failed_passes`) — the repeated passes the paper's
  participants made "until the real robot finally activated it" (Sec. V).
* #2 monitoring: every ``replan_period`` the person looks at the tiles not shown visited and at the
  path. They pick a target: an unvisited tile close to the path, in a cluster of unvisited tiles
  (``cluster_scale``), preferably ``ahead_preferred`` of the loop ahead of the robot along the path
  (cost ``ahead_weight`` per loop fraction away from it: far enough ahead to drag the path there in
  time, near enough not to wait long), and drag the path towards it, closed-loop on what they see:
  goal = centroid + (tile − the path point nearest it), re-aimed at every look (the path is not a rigid
  body — the controller reshapes it). Once the path is over the target (within ``on_path_radius`` of a
  path sample) they hold still and wait for the robot to get there, nudging the path back if it drifts
  off; when the robot is within ``anticipate`` of the loop of the target (the path there no longer
  moves much) they already pick the next one, leaving that target alone for ``pending_time``; when it
  turns visited they pick the next. A target is skipped for a while (tried again when nothing else is
  left) if the path cannot be dragged there in time, or if the robot goes past it without it turning
  visited, or after ``wait_time``. The person ends the trial when every tile is shown visited, or when
  at most ``give_up_count`` are left and no new tile has turned visited for ``patience`` seconds.

Determinism: everything random comes from the ``numpy.random.Generator`` given to the constructor, in a
fixed order, so (params, seed, observation stream) → the same commands. :meth:`SimulatedOperator.reset`
clears the state but does not rewind the generator (give a fresh generator to replay).

Speed: the per-step path is scalar Python on floats plus block-drawn random numbers (~10 µs); the #2
re-planning (a tiles × path-samples distance matrix) runs only every ``replan_period``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from experiment.world.scenarios import canonical_scenario

__all__ = ["Command", "Observation", "OperatorParams", "SimulatedOperator"]


@dataclass(frozen=True, slots=True)
class Observation:
    """What a participant perceives at one control step (built by the trial loop).

    ``next_switch`` (#1) is the position of the next switch to activate, ``None`` when all are on.
    ``tile_centres`` (K, 2) and ``tiles_visited`` (K,) bool (#2) are the tiles and those *shown* visited
    (by the estimated robot). ``arrow`` (CG-V) is the visual guidance in m/s-equivalent units, already
    scaled for display; ``force`` (CG-H) the haptic force in N on the hand. Arrays must not be changed
    after the observation is made (the operator keeps them for its reaction delay).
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
    ) -> Observation:
        """An observation from a scenario ``display()`` (``PowerGridDisplay`` or ``MonitoringDisplay``)."""
        next_switch = tiles = visited = None
        if display is not None:
            if hasattr(display, "next_position"):
                next_switch = display.next_position
            elif hasattr(display, "tile_centres"):
                tiles, visited = display.tile_centres, display.visited
            else:
                raise TypeError(f"not a scenario display: {type(display).__name__}")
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
        )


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
    # person: scenario #1 strategy
    overshoot: float = 0.3  # m, aim beyond the switch
    lateral_sd: float = 0.08  # m, sideways re-aim after a failed pass
    # person: scenario #2 strategy
    replan_period: float = 0.5  # s
    wait_time: float = 20.0  # s
    cluster_scale: float = 0.7  # m
    patience: float = 20.0  # s
    give_up_count: int = 2  # tiles
    # device (not drawn per person)
    max_rate: float = 0.5  # m/s, workspace-limited maximum rate of the controlled point
    rate_gain: float = 6.0  # 1/s, device position → rate (≈ max_rate over a ~8 cm half-workspace)
    # perception thresholds of the model (not drawn)
    pass_radius: float = 0.15  # m, "the robot went over the switch"
    exit_radius: float = 0.3  # m, "… and gone past it" by this much (capped at 0.6·overshoot)
    freeze_radius: float = 0.5  # m, approach line frozen closer than this
    on_path_radius: float = 0.12  # m, "the path goes over this tile" (aimed at its centre)
    # strategy constants of the model (not drawn)
    follow_through: float = 1.0  # #1: aim this fraction of the visible robot→point gap past the switch
    lead_max: float = 1.5  # m, #1: … at most this far
    ahead_preferred: float = 0.25  # #2: preferred target position, fraction of the loop ahead of the robot
    ahead_weight: float = 2.5  # m per loop fraction, #2: cost of a target away from that position
    anticipate: float = 0.08  # #2: fraction of the loop: the robot this close to the target → pick the next
    pending_time: float = 3.0  # s, #2: … and leave the one it is about to pass alone for this long

    def __post_init__(self) -> None:
        positive = (
            "delay", "gain", "max_speed", "correction_time", "noise_tau", "attention_period", "visual_gain", "max_rate",
            "rate_gain", "replan_period", "wait_time", "cluster_scale", "patience", "pass_radius",
            "exit_radius", "freeze_radius", "on_path_radius", "lead_max", "ahead_weight", "anticipate",
            "pending_time",
        )  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and math.isfinite(v)):
                raise ValueError(f"operator parameter {name}: expected a finite number > 0, got {v!r}")
        for name in ("noise_const", "noise_sdn", "compliance", "overshoot", "lateral_sd", "follow_through"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"operator parameter {name}: expected a finite number ≥ 0, got {v!r}")
        for name in ("attention", "ahead_preferred"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"operator parameter {name}: expected a value in [0, 1], got {v!r}")
        if self.give_up_count < 0:
            raise ValueError(f"operator parameter give_up_count: expected ≥ 0, got {self.give_up_count!r}")


_BLOCK = 512  # random numbers drawn per block


class SimulatedOperator:
    """A participant model for one scenario; call :meth:`act` once per control step.

    ``scenario`` is ``"power_grid"`` (#1) or ``"monitoring"`` (#2) (or an alias).
    """

    def __init__(self, params: OperatorParams, scenario: str, rng: np.random.Generator) -> None:
        self.params = params
        self.scenario = canonical_scenario(scenario)
        self.rng = rng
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
        self._normals = np.empty(0)
        self._ni = 0
        self._unif = np.empty(0)
        self._ui = 0
        self._attending: bool | None = None
        self._ended = False
        self.goal: tuple[float, float] | None = None
        self.steps = 0
        # #1
        self._sw: tuple[float, float] | None = None
        self._dir = (1.0, 0.0)
        self._lat = (0.0, 0.0)  # aim offset from the switch centre (m, world frame)
        self._min_d = math.inf  # closest approach of the estimated robot to the switch, this pass
        self.passes = 0  # passes made over the current switch that did not activate it
        self.total_failed_passes = 0
        self._exit_r = min(p.exit_radius, 0.6 * p.overshoot)  # "gone past": beyond the aim point by this
        # #2
        self.phase = "choose"  # "choose" | "drag" | "wait"
        self.target: int | None = None
        self._t_phase = 0.0
        self._drag_timeout = 0.0
        self._ahead_prev = 0.0
        self._next_replan = -math.inf
        self._nvis = -1
        self._t_progress = 0.0
        self._skipped: np.ndarray | None = None
        self._pending: dict[int, float] = {}  # targets the robot is about to pass (#2), and since when
        self._nbr: np.ndarray | None = None  # (K, K) tile neighbourhoods within cluster_scale
        self._nbr_src: np.ndarray | None = None

    @property
    def delay_steps(self) -> int | None:
        """The reaction delay in control steps (known after the first observation)."""
        return self._n

    @property
    def attending(self) -> bool | None:
        return self._attending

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
        if self._ni >= self._normals.size:
            self._normals = self.rng.standard_normal(_BLOCK)
            self._ni = 0
        x = self._normals[self._ni]
        self._ni += 1
        return float(x)

    def _uniform(self) -> float:
        if self._ui >= self._unif.size:
            self._unif = self.rng.random(_BLOCK)
            self._ui = 0
        x = self._unif[self._ui]
        self._ui += 1
        return float(x)

    # -------------------------------------------------------------------------------------------- act
    def act(self, obs: Observation) -> Command:
        """The command for this control step, given this step's observation."""
        p = self.params
        if self._n is None:
            self._setup(obs.dt)
        dt = self._dt
        self.steps += 1
        if self._ended:
            return Command(np.zeros(2), True)
        if self._pint is None:
            cp0 = obs.controlled_point  # the point is on the screen before the trial starts
            self._pint = [float(cp0[0]), float(cp0[1])]
        pint = self._pint
        buf = self._buf
        buf.append((obs, pint[0], pint[1]))
        ux = uy = 0.0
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
                return Command(np.zeros(2), True)
            if goal is not None:
                ux = p.gain * (goal[0] - pint[0])
                uy = p.gain * (goal[1] - pint[1])
                m = math.hypot(ux, uy)
                if m > p.max_speed:
                    s = p.max_speed / m
                    ux *= s
                    uy *= s
            arrow = od.arrow
            if arrow is not None:
                # two-state Markov chain: heed ↔ ignore, stationary P(heed) = attention
                if self._attending:
                    on = p.attention * p.attention_period
                    if p.attention < 1.0 and self._uniform() < dt / max(on, dt):
                        self._attending = False
                else:
                    off = (1.0 - p.attention) * p.attention_period
                    if self._uniform() < dt / max(off, dt):
                        self._attending = True
                if self._attending:
                    ux += p.visual_gain * float(arrow[0])
                    uy += p.visual_gain * float(arrow[1])
        # motor noise: signal-dependent amplitude × unit OU process
        ou = self._ou
        a, b = self._ou_a, self._ou_b
        ou[0] = a * ou[0] + b * self._normal()
        ou[1] = a * ou[1] + b * self._normal()
        sd = p.noise_const + p.noise_sdn * math.hypot(ux, uy)
        ux += sd * ou[0]
        uy += sd * ou[1]
        force = obs.force
        if force is not None:
            kc = p.rate_gain * p.compliance
            ux += kc * float(force[0])
            uy += kc * float(force[1])
        m = math.hypot(ux, uy)
        if m > p.max_rate:
            s = p.max_rate / m
            ux *= s
            uy *= s
        # efference copy: the internal estimate moves with the command
        pint[0] += ux * dt
        pint[1] += uy * dt
        return Command(np.array((ux, uy)), False)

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
        nvis = int(np.count_nonzero(visited))
        n_tiles = visited.shape[0]
        if self._skipped is None or self._skipped.shape[0] != n_tiles:
            self._skipped = np.zeros(n_tiles, dtype=bool)
            self._t_progress = td
        if nvis > self._nvis:
            self._nvis = nvis
            self._t_progress = td
        left = n_tiles - nvis
        if left == 0 or (left <= p.give_up_count and td - self._t_progress >= p.patience):
            self._ended = True
            return None
        if td >= self._next_replan:
            self._next_replan = td + p.replan_period
            self._replan(od, td)
        return self.goal

    @staticmethod
    def _robot_on_path(path: np.ndarray, est: np.ndarray) -> tuple[int, bool]:
        """Index of the path sample nearest the estimated robot, and whether the samples run forward."""
        m = path.shape[0]
        rx, ry, th = float(est[0]), float(est[1]), float(est[2])
        er = path - (rx, ry)
        i_r = int(np.argmin(er[:, 0] * er[:, 0] + er[:, 1] * er[:, 1]))
        tan = path[(i_r + 1) % m] - path[i_r - 1]
        return i_r, bool(tan[0] * math.cos(th) + tan[1] * math.sin(th) >= 0.0)

    @staticmethod
    def _ahead(near: np.ndarray | int, i_r: int, forward: bool, m: int) -> np.ndarray | float:
        """Fraction of the loop from the robot forward to path sample(s) ``near``, in [0, 1)."""
        return ((near - i_r) % m if forward else (i_r - near) % m) / m

    def _replan(self, od: Observation, td: float) -> None:
        p = self.params
        visited = od.tiles_visited
        path = od.path_samples
        cp = od.controlled_point
        cx, cy = float(cp[0]), float(cp[1])
        j = self.target
        if j is not None and visited[j]:
            self.phase = "choose"  # it turned red: next one
        elif self.phase in ("drag", "wait"):
            d = path - od.tile_centres[j]
            d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
            near = int(np.argmin(d2))
            on_path = float(d2[near]) <= p.on_path_radius**2
            if self.phase == "drag":
                if on_path:
                    self._start_wait(od, td, near, cx, cy)  # the path is over it: let the robot get there
                elif td - self._t_phase > self._drag_timeout:
                    self._skipped[j] = True  # could not get the path there
                    self.phase = "choose"
                else:
                    self._aim(od, j, near, cx, cy)  # keep dragging the path point nearest the tile onto it
            else:
                i_r, fwd = self._robot_on_path(path, od.estimated_pose)
                ahead = float(self._ahead(near, i_r, fwd, path.shape[0]))
                if ahead > self._ahead_prev + 0.5 or td - self._t_phase >= p.wait_time:
                    self._skipped[j] = True  # the robot went past it (or took too long): others first
                    self.phase = "choose"
                elif float(d2[near]) > (2.0 * p.on_path_radius) ** 2:
                    self.phase = "choose"  # the path has moved off it: pick again
                else:
                    self._ahead_prev = ahead
                    if not on_path:
                        self._aim(od, j, near, cx, cy)  # the path drifts off it: nudge it back
                    elif ahead < p.anticipate and self._others_left(visited, j):
                        # the robot is about to pass it: the path there hardly moves any more, so look
                        # for the next one already (it stays excluded for a moment)
                        self._pending[j] = td
                        self.phase = "choose"
        if self.phase == "choose":
            self._choose(od, td, cx, cy)

    def _others_left(self, visited: np.ndarray, j: int) -> bool:
        """Whether a candidate other than ``j`` (and the ones about to be passed) is left."""
        cand = ~visited & ~self._skipped
        cand[j] = False
        for k in self._pending:
            cand[k] = False
        return bool(cand.any())

    def _aim(self, od: Observation, j: int, near: int, cx: float, cy: float) -> None:
        """Closed-loop drag: goal = centroid + (tile − the path point nearest it), as seen now."""
        tile, pp = od.tile_centres[j], od.path_samples[near]
        self.goal = (cx + float(tile[0] - pp[0]), cy + float(tile[1] - pp[1]))

    def _start_wait(self, od: Observation, td: float, near: int, cx: float, cy: float) -> None:
        i_r, fwd = self._robot_on_path(od.path_samples, od.estimated_pose)
        self._ahead_prev = float(self._ahead(near, i_r, fwd, od.path_samples.shape[0]))
        self.phase = "wait"
        self._t_phase = td
        self.goal = (cx, cy)

    def _choose(self, od: Observation, td: float, cx: float, cy: float) -> None:
        p = self.params
        visited = od.tiles_visited
        cand = ~visited & ~self._skipped
        for k in [k for k, tk in self._pending.items() if td - tk > p.pending_time or visited[k]]:
            del self._pending[k]
        for k in self._pending:
            cand[k] = False
        if not cand.any():
            self._skipped[:] = False  # everything left was skipped once: try again
            cand = ~visited
        idx = np.flatnonzero(cand)
        tiles = od.tile_centres[idx]
        path = od.path_samples
        m = path.shape[0]
        # tiles × path-samples squared distances → nearest path sample of each candidate tile
        dx = tiles[:, 0:1] - path[None, :, 0]
        dy = tiles[:, 1:2] - path[None, :, 1]
        d2 = dx * dx + dy * dy
        near = np.argmin(d2, axis=1)
        dist = np.sqrt(d2[np.arange(idx.size), near])
        # cluster size of each candidate among the candidates (tile neighbourhoods computed once)
        allt = od.tile_centres
        if self._nbr is None or self._nbr_src is not allt:
            tx = allt[:, 0:1] - allt[None, :, 0]
            ty = allt[:, 1:2] - allt[None, :, 1]
            self._nbr = (tx * tx + ty * ty <= p.cluster_scale**2).astype(np.int32)
            self._nbr_src = allt
        n_near = self._nbr[idx] @ cand
        # where the tile's path point is, as a fraction of the loop ahead of the robot
        i_r, fwd = self._robot_on_path(path, od.estimated_pose)
        ahead = self._ahead(near, i_r, fwd, m)
        off = dist > p.on_path_radius
        if not off.any():
            # every candidate is already under the path: wait for the robot at the next one ahead
            k = int(np.argmin(ahead))
            self.target = int(idx[k])
            self._start_wait(od, td, int(near[k]), cx, cy)
            return
        # close to the path, in a big cluster, part-way ahead of the robot (not at it, not just behind)
        score = dist - p.cluster_scale * np.log1p(n_near) + p.ahead_weight * np.abs(ahead - p.ahead_preferred)
        score[~off] = np.inf
        k = int(np.argmin(score))
        self.target = int(idx[k])
        pp = path[near[k]]
        gx = cx + float(tiles[k, 0] - pp[0])
        gy = cy + float(tiles[k, 1] - pp[1])
        self.goal = (gx, gy)
        self.phase = "drag"
        self._t_phase = td
        self._drag_timeout = 2.0 + 3.0 * math.hypot(gx - cx, gy - cy) / p.max_speed
