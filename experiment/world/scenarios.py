"""The two task scenarios of the study (Cognetti et al., RA-L 2020, Sec. V) as pure rules.

Scenario #1, *power grid activation* (``"power_grid"``): switches must be activated in a given order. A
switch activates only when the **real** robot passes over its centre: the segment travelled by the real
robot during the step (previous → current true position) comes within ``activation_radius`` of the
centre of the *next* switch in the order. Passing over a later switch does nothing, and so does the
*estimated* robot passing over the next one — but that last event is what frustrates participants (they
see the robot go over the switch and it does not turn green), so it is counted: one "pass without
activation" per entry of the estimated robot into the activation disc of the next switch that ends
(the estimated robot leaves the disc, or the trial ends) without that switch having been activated.
Done when the last switch is on (or at the time limit).

Scenario #2, *infrastructure monitoring* (``"monitoring"``): a grid of tiles. A tile counts as visited by
the real robot and, separately, by the estimated robot, when *that* robot's step segment comes within
``visit_radius`` of its centre; each tile counts once per robot. The participant sees only the tiles
visited by the estimated robot. Done at the time limit or when the participant ends the trial
(:meth:`MonitoringState.end`).

Everything here is a deterministic function of the positions fed to ``step``; nothing knows about the
controller, the EKF or the operator. Segment–point distances are those of :func:`segment_point_distance`
(compiled with numba); a step computes them, with the same arithmetic, for the next switch only and for the
tiles not yet visited only, in one compiled call for both robots, so it costs a few microseconds.

Crossing a centre between two samples counts (the whole segment is tested, not its end points). The
reported event time is interpolated along the segment between the previous and the current step time,
and the event position is the point of the segment closest to the centre. ``display()`` returns
*copies* (read-only arrays): a simulated operator with a reaction delay keeps old displays in a queue,
and they must not change under it. The copy is made when the display changes (a switch comes on, a tile
is shown visited): until then ``display()`` returns the same object.

The parameters (switches, order, radii; the tile grid) are the protocol's sections, validated there:
:class:`experiment.protocol.PowerGridConfig` (``[power_grid]``) and
:class:`experiment.protocol.MonitoringConfig` (``[infrastructure_monitoring]``) — the one definition of the
switch and tile geometry, which the log's metrics and the analysis read from the protocol text of a trial
file too. The time limit is the protocol's ``[protocol] time_limit_s`` (default: the paper's 90 s and 400 s).

:data:`SCENARIO_CLASSES` is the registry: scenario name → its names (:class:`experiment.protocol.ScenarioKind`),
the model of its protocol section, its state (the rules) and its display. :func:`make_state` builds the
state of a protocol; nothing needs to test which scenario it has.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np
from numba import njit
from pydantic import ValidationError

from experiment.protocol import (
    SCENARIOS,
    MonitoringConfig,
    PowerGridConfig,
    ScenarioKind,
    canonical_scenario,
    describe_errors,
    lookup_scenario,
)

if TYPE_CHECKING:
    from experiment.protocol import Protocol

__all__ = [
    "SCENARIO_CLASSES",
    "MonitoringConfig",
    "MonitoringDisplay",
    "MonitoringState",
    "PowerGridConfig",
    "PowerGridDisplay",
    "PowerGridState",
    "ScenarioClass",
    "ScenarioState",
    "TaskEvent",
    "canonical_scenario",
    "make_scenario",
    "make_state",
    "scenario_class",
    "segment_point_distance",
    "tile_grid",
]

EventKind = Literal["switch_activated", "tile_visited"]
Actor = Literal["real", "estimated"]


# --------------------------------------------------------------------------------------------- geometry


@njit(cache=True)
def _closest(x0: float, y0: float, dx: float, dy: float, l2: float, px: float, py: float) -> tuple[float, float]:
    """Distance from (px, py) to the segment (x0, y0) + tau·(dx, dy), l2 = dx² + dy², and that tau."""
    rx, ry = px - x0, py - y0
    t = 0.0
    if l2 > 0.0:
        t = min(max((rx * dx + ry * dy) / l2, 0.0), 1.0)
    ex, ey = rx - t * dx, ry - t * dy
    return np.sqrt(ex * ex + ey * ey), t


@njit(cache=True)
def _segment_point_distance(p0: np.ndarray, p1: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    l2 = dx * dx + dy * dy
    n = pts.shape[0]
    dist = np.empty(n)
    tau = np.zeros(n)
    for k in range(n):
        dist[k], tau[k] = _closest(p0[0], p0[1], dx, dy, l2, pts[k, 0], pts[k, 1])
    return dist, tau


@njit(cache=True)
def _point_segment(x0: float, y0: float, x1: float, y1: float, px: float, py: float) -> tuple[float, float]:
    """:func:`segment_point_distance` for one point, from plain numbers (the same arithmetic)."""
    dx, dy = x1 - x0, y1 - y0
    return _closest(x0, y0, dx, dy, dx * dx + dy * dy, px, py)


@njit(cache=True)
def _new_visits(x0: float, y0: float, x1: float, y1: float, pts: np.ndarray, radius: float, visited: np.ndarray,
                idx: np.ndarray, tau: np.ndarray) -> int:
    """How many points not yet ``visited`` are within ``radius`` of the segment; their indices (ascending)
    and segment parameters (:func:`segment_point_distance`'s) go to the front of ``idx`` and ``tau``."""
    dx, dy = x1 - x0, y1 - y0
    l2 = dx * dx + dy * dy
    n = 0
    for k in range(pts.shape[0]):
        if not visited[k]:
            d, t = _closest(x0, y0, dx, dy, l2, pts[k, 0], pts[k, 1])
            if d <= radius:
                idx[n], tau[n] = k, t
                n += 1
    return n


@njit(cache=True)
def _tile_visits(rx0: float, ry0: float, rx1: float, ry1: float, ex0: float, ey0: float, ex1: float, ey1: float,
                 pts: np.ndarray, radius: float, visited: np.ndarray, idx: np.ndarray,
                 tau: np.ndarray) -> tuple[int, int]:
    """:func:`_new_visits` of the real (r) and the estimated (e) robot's step segment against their own
    visited tiles (``visited[0]``, ``[1]``), into the rows 0 and 1 of idx and tau."""
    n_real = _new_visits(rx0, ry0, rx1, ry1, pts, radius, visited[0], idx[0], tau[0])
    n_est = _new_visits(ex0, ey0, ex1, ey1, pts, radius, visited[1], idx[1], tau[1])
    return n_real, n_est


def segment_point_distance(p0: np.ndarray, p1: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each of ``points`` (K, 2) to the segment p0→p1, and the segment parameter.

    Returns ``(dist, tau)``, both shape (K,): ``tau`` ∈ [0, 1] locates the closest point
    ``p0 + tau·(p1 − p0)``. A zero-length segment is a point (``tau = 0``). Compiled with numba; the
    scenarios' steps use the same arithmetic on plain numbers and on the tiles not yet visited only.
    """
    p0 = np.ascontiguousarray(np.asarray(p0, dtype=float)[:2])
    p1 = np.ascontiguousarray(np.asarray(p1, dtype=float)[:2])
    pts = np.ascontiguousarray(points, dtype=float)
    return _segment_point_distance(p0, p1, pts)


def tile_grid(
    nx: int | None = None,
    ny: int | None = None,
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """Tile centres, shape (nx·ny, 2): ``nx`` × ``ny`` centres spanning the given ranges inclusive; what is not
    given takes the protocol's default (:class:`experiment.protocol.MonitoringConfig`: the paper's 10 × 10).

    Row-major with x fastest: tile ``k`` is column ``k % nx``, row ``k // nx``. ``ValueError`` (a pydantic
    ``ValidationError``) for a grid the protocol would refuse.
    """
    given = {"tiles_x": nx, "tiles_y": ny, "x_range": x_range, "y_range": y_range}
    return MonitoringConfig(**{k: v for k, v in given.items() if v is not None}).centres()


def _xy(p: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """(x, y) of a position given as (x, y, ...) — an array (the loop's poses) or any sequence."""
    if type(p) is np.ndarray and p.ndim == 1 and p.shape[0] >= 2:
        return float(p[0]), float(p[1])
    a = np.asarray(p, dtype=float).ravel()
    if a.size < 2:
        raise ValueError(f"a position needs at least (x, y), got {p!r}")
    return float(a[0]), float(a[1])


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, slots=True)
class TaskEvent:
    """Something that happened in a scenario during one step.

    ``kind`` is ``"switch_activated"`` or ``"tile_visited"``; ``index`` the switch/tile index (into the
    configured positions / tile centres); ``by`` is ``"real"`` or ``"estimated"``; ``t`` the time of the
    pass (interpolated within the step); ``x, y`` the point of the travelled segment closest to the centre.
    """

    kind: EventKind
    index: int
    by: Actor
    t: float
    x: float
    y: float


# ------------------------------------------------------------------------------------------ scenario #1

@dataclass(frozen=True)
class PowerGridDisplay:
    """What the participant sees in #1: all switches, which are on (green), and the next one (red)."""

    positions: np.ndarray  # (S, 2)
    activated: np.ndarray  # (S,) bool
    next_index: int | None  # switch index of the next one to activate, None when all are on
    next_position: np.ndarray | None  # (2,)


def _time_limit(value: float | None) -> float | None:
    if value is not None and not value > 0:
        raise ValueError(f"time_limit: expected > 0 s or None, got {value!r}")
    return None if value is None else float(value)


class PowerGridState:
    """Rules of scenario #1 for one trial (``config``: the protocol's ``[power_grid]``; ``time_limit``: its
    ``[protocol] time_limit_s``, None for none). Feed it every step with :meth:`step`."""

    info: ClassVar[ScenarioKind] = SCENARIOS["power_grid"]
    scenario: ClassVar[str] = info.kind
    #: The participant cannot end #1: the last switch or the time limit does.
    operator_may_end: ClassVar[bool] = False

    def __init__(self, config: PowerGridConfig | None = None,
                 time_limit: float | None = info.paper_time_limit_s) -> None:
        self.config = config or PowerGridConfig()
        self.time_limit = _time_limit(time_limit)
        self.positions = self.config.switch_positions
        self._centres = [(float(x), float(y)) for x, y in self.positions]
        self.order = self.config.activation_order
        self.radius = float(self.config.activation_radius)
        self.reset()

    def reset(self) -> None:
        n = self.positions.shape[0]
        self._k = 0  # position in the activation order
        self.activated = np.zeros(n, dtype=bool)
        self.activation_times: list[float] = []
        self.activation_events: list[TaskEvent] = []
        self.estimated_passes_without_activation = 0
        self.missed_pass_times: list[float] = []  # when each such pass ended
        self._est_inside: int | None = None  # the switch whose disc the estimated robot is in
        self._pass_switch: int | None = None
        self._t_prev: float | None = None
        self._t_last: float | None = None
        self._display: PowerGridDisplay | None = None  # the last display, until a switch comes on

    # -- queries
    @property
    def next_index(self) -> int | None:
        return self.order[self._k] if self._k < len(self.order) else None

    @property
    def completed(self) -> bool:
        return self._k >= len(self.order)

    @property
    def timed_out(self) -> bool:
        lim = self.time_limit
        return lim is not None and self._t_last is not None and self._t_last >= lim and not self.completed

    @property
    def done(self) -> bool:
        """All switches on, or the time limit reached."""
        return self.completed or self.timed_out

    @property
    def completion_time(self) -> float | None:
        return self.activation_times[-1] if self.completed else None

    def display(self) -> PowerGridDisplay:
        """What the participant sees now (read-only copies; the same object until a switch comes on)."""
        if self._display is None:
            nxt = self.next_index
            self._display = PowerGridDisplay(
                positions=self.positions,
                activated=_readonly(self.activated),
                next_index=nxt,
                next_position=None if nxt is None else _readonly(self.positions[nxt]),
            )
        return self._display

    # -- the rule
    def step(
        self,
        t: float,
        true_prev: np.ndarray,
        true_now: np.ndarray,
        est_prev: np.ndarray,
        est_now: np.ndarray,
    ) -> list[TaskEvent]:
        """Apply one step: the real robot moved true_prev→true_now, the estimate est_prev→est_now."""
        return self.step_xy(t, _xy(true_prev), _xy(true_now), _xy(est_prev), _xy(est_now))

    def step_xy(self, t: float, true_prev: Sequence[float], true_now: Sequence[float], est_prev: Sequence[float],
                est_now: Sequence[float]) -> list[TaskEvent]:
        """:meth:`step` with the positions as plain floats (x, y, ...) (what the trial loop has at hand)."""
        t = float(t)
        t0 = t if self._t_last is None else self._t_last
        self._t_last = t
        events: list[TaskEvent] = []
        ax, ay, bx, by = true_prev[0], true_prev[1], true_now[0], true_now[1]
        # The real robot: activate the next switch; the rest of the segment may then reach the following
        # one (only with very long steps), so keep testing from the activation point on.
        start = 0.0
        while not self.completed:
            idx = self.order[self._k]
            sx, sy = self._centres[idx]
            dist, tau = _point_segment(ax + start * (bx - ax), ay + start * (by - ay), bx, by, sx, sy)
            if dist > self.radius:
                break
            frac = start + tau * (1.0 - start)
            te = t0 + frac * (t - t0)
            ev = TaskEvent("switch_activated", int(idx), "real", te, ax + frac * (bx - ax), ay + frac * (by - ay))
            events.append(ev)
            self.activation_events.append(ev)
            self.activation_times.append(te)
            self.activated[idx] = True
            self._display = None
            self._k += 1
            start = frac
            if start >= 1.0:
                break
        # The estimated robot: count passes over the next switch that end without activating it.
        if self._pass_switch is not None and self.activated[self._pass_switch]:
            self._pass_switch = None  # the switch came on during the pass: not a frustrating one
        nxt = self.next_index
        inside = False
        if nxt is not None:
            dist, _ = _point_segment(est_prev[0], est_prev[1], est_now[0], est_now[1], *self._centres[nxt])
            inside = bool(dist <= self.radius)
        if self._est_inside is not None and (not inside or self._est_inside != nxt):
            self._close_pass(t)  # left the disc (or the next switch changed under it)
            self._est_inside = None
        if inside and self._est_inside is None:
            self._pass_switch = nxt
            self._est_inside = nxt
        return events

    def _close_pass(self, t: float) -> None:
        if self._pass_switch is not None and not self.activated[self._pass_switch]:
            self.estimated_passes_without_activation += 1
            self.missed_pass_times.append(t)
        self._pass_switch = None

    def end(self, t: float) -> None:
        """The participant cannot end #1 (:attr:`operator_may_end` is False): nothing happens."""

    def finish(self) -> None:
        """Close an estimated pass still open at the end of the trial (call once, at the end)."""
        if self._est_inside is not None and self._t_last is not None:
            self._close_pass(self._t_last)
            self._est_inside = None

    def outcome(self) -> dict[str, int]:
        """The scenario's entries of the trial outcome (``/trial/outcome``)."""
        return {
            "switches_activated": int(self.activated.sum()),
            "estimated_passes_without_activation": int(self.estimated_passes_without_activation),
        }

    def summary(self) -> dict:
        lim = self.time_limit
        ct = self.completion_time
        if ct is not None and lim:
            norm = ct / lim
        elif lim:
            norm = 1.0
        else:
            norm = None
        return {
            "scenario": self.scenario,
            "n_switches": int(self.positions.shape[0]),
            "switches_activated": int(self.activated.sum()),
            "completed": self.completed,
            "completion_time": ct,
            "normalized_time": norm,
            "activation_times": list(self.activation_times),
            "estimated_passes_without_activation": int(self.estimated_passes_without_activation),
            "last_time": self._t_last,
        }


# ------------------------------------------------------------------------------------------ scenario #2


@dataclass(frozen=True)
class MonitoringDisplay:
    """What the participant sees in #2: the tiles, and those visited by the *estimated* robot."""

    tile_centres: np.ndarray  # (K, 2)
    visited: np.ndarray  # (K,) bool — estimated visits only


class MonitoringState:
    """Rules of scenario #2 for one trial (``config``: the protocol's ``[infrastructure_monitoring]``;
    ``time_limit``: its ``[protocol] time_limit_s``, None for none)."""

    info: ClassVar[ScenarioKind] = SCENARIOS["infrastructure_monitoring"]
    scenario: ClassVar[str] = info.kind
    #: The participant ends #2 (or the time limit does).
    operator_may_end: ClassVar[bool] = True

    def __init__(self, config: MonitoringConfig | None = None,
                 time_limit: float | None = info.paper_time_limit_s) -> None:
        self.config = config or MonitoringConfig()
        self.time_limit = _time_limit(time_limit)
        self.tile_centres = self.config.centres()
        self._centres = np.ascontiguousarray(self.tile_centres, dtype=np.float64)
        self.radius = float(self.config.visit_radius)
        self.reset()

    def reset(self) -> None:
        k = self.tile_centres.shape[0]
        self._visited = np.zeros((2, k), dtype=bool)  # rows: real, estimated (views below)
        self.visited_real, self.visited_estimated = self._visited[0], self._visited[1]
        self._visited_rows = (self.visited_real, self.visited_estimated)
        self._hits, self._taus = np.empty((2, k), dtype=np.int64), np.empty((2, k))  # _tile_visits' output
        self.visit_time_real = np.full(k, np.nan)
        self.visit_time_estimated = np.full(k, np.nan)
        self.ended_by: str | None = None
        self.end_time: float | None = None
        self._t_last: float | None = None
        self._display: MonitoringDisplay | None = None  # the last display, until a tile turns visited

    @property
    def n_tiles(self) -> int:
        return int(self.tile_centres.shape[0])

    @property
    def done(self) -> bool:
        return self.ended_by is not None

    @property
    def completed(self) -> bool:
        """#2 is never completed by the task itself: the participant (:meth:`end`) or the time limit ends it."""
        return False

    def end(self, t: float) -> None:
        """The participant ends the trial (no effect if it has already ended)."""
        if self.ended_by is None:
            self.ended_by = "participant"
            self.end_time = float(t)

    def display(self) -> MonitoringDisplay:
        """What the participant sees now (a read-only copy; the same object until a tile turns visited)."""
        if self._display is None:
            self._display = MonitoringDisplay(tile_centres=self.tile_centres,
                                              visited=_readonly(self.visited_estimated))
        return self._display

    def _events(self, row: int, by: Actor, n: int, seg: tuple[float, ...], t0: float, t: float) -> list[TaskEvent]:
        """The ``n`` new visits found for robot ``row`` (0 real, 1 estimated) on its segment ``seg``
        (x0, y0, x1, y1)."""
        if n == 0:
            return []
        new, tau = self._hits[row, :n], self._taus[row, :n]
        order = np.argsort(tau, kind="stable")  # in the order they were passed
        new, tau = new[order], tau[order]
        self._visited_rows[row][new] = True
        times = self.visit_time_real if row == 0 else self.visit_time_estimated
        times[new] = t0 + tau * (t - t0)
        x0, y0, x1, y1 = seg
        dx, dy = x1 - x0, y1 - y0
        return [TaskEvent("tile_visited", int(j), by, float(times[j]), x0 + float(tj) * dx, y0 + float(tj) * dy)
                for j, tj in zip(new, tau, strict=True)]

    def step(
        self,
        t: float,
        true_prev: np.ndarray,
        true_now: np.ndarray,
        est_prev: np.ndarray,
        est_now: np.ndarray,
    ) -> list[TaskEvent]:
        """Apply one step (ignored once the trial has ended)."""
        return self.step_xy(t, _xy(true_prev), _xy(true_now), _xy(est_prev), _xy(est_now))

    def step_xy(self, t: float, true_prev: Sequence[float], true_now: Sequence[float], est_prev: Sequence[float],
                est_now: Sequence[float]) -> list[TaskEvent]:
        """:meth:`step` with the positions as plain floats (x, y, ...) (what the trial loop has at hand)."""
        t = float(t)
        if self.done:
            return []
        t0 = t if self._t_last is None else self._t_last
        self._t_last = t
        real = (true_prev[0], true_prev[1], true_now[0], true_now[1])
        est = (est_prev[0], est_prev[1], est_now[0], est_now[1])
        n_real, n_est = _tile_visits(*real, *est, self._centres, self.radius, self._visited, self._hits, self._taus)
        events = self._events(0, "real", n_real, real, t0, t)
        if n_est:
            self._display = None
            events += self._events(1, "estimated", n_est, est, t0, t)
        lim = self.time_limit
        if lim is not None and t >= lim and self.ended_by is None:
            self.ended_by = "time_limit"
            self.end_time = t
        return events

    def finish(self) -> None:
        """Nothing to close in #2 (kept for a uniform interface)."""

    def outcome(self) -> dict[str, int]:
        """The scenario's entries of the trial outcome (``/trial/outcome``)."""
        real, est = int(self.visited_real.sum()), int(self.visited_estimated.sum())
        return {"tiles_real": real, "tiles_estimated": est, "tile_difference": est - real}

    def summary(self) -> dict:
        real = int(self.visited_real.sum())
        est = int(self.visited_estimated.sum())
        lim = self.time_limit
        end = self.end_time if self.end_time is not None else self._t_last
        return {
            "scenario": self.scenario,
            "n_tiles": self.n_tiles,
            "tiles_real": real,
            "tiles_estimated": est,
            "tile_difference": est - real,
            "tiles_both": int((self.visited_real & self.visited_estimated).sum()),
            "tiles_estimated_only": int((self.visited_estimated & ~self.visited_real).sum()),
            "tiles_real_only": int((self.visited_real & ~self.visited_estimated).sum()),
            "ended_by": self.ended_by,
            "completion_time": end,
            "normalized_time": (end / lim) if (end is not None and lim) else None,
            "last_time": self._t_last,
        }


ScenarioState = PowerGridState | MonitoringState


# ------------------------------------------------------------------------------------------ the registry


@dataclass(frozen=True)
class ScenarioClass:
    """One scenario: its names and facts (``info``: the protocol's table), the model of its protocol section
    (``config``), its rules (``state``) and what the participant sees (``display``)."""

    info: ScenarioKind
    state: type[PowerGridState] | type[MonitoringState]
    display: type[PowerGridDisplay] | type[MonitoringDisplay]

    @property
    def config(self) -> type[PowerGridConfig] | type[MonitoringConfig]:
        return self.info.config


#: Scenario name (as in protocols and logs) → its classes.
SCENARIO_CLASSES: dict[str, ScenarioClass] = {
    c.info.name: c
    for c in (ScenarioClass(PowerGridState.info, PowerGridState, PowerGridDisplay),
              ScenarioClass(MonitoringState.info, MonitoringState, MonitoringDisplay))
}


def scenario_class(name: str | int) -> ScenarioClass:
    """The classes of a scenario by any accepted name or alias (``ValueError`` listing them otherwise)."""
    return SCENARIO_CLASSES[lookup_scenario(name).name]


def make_state(protocol: Protocol) -> ScenarioState:
    """The rules of a protocol's scenario for one trial: its section and its time limit."""
    return scenario_class(protocol.scenario).state(protocol.task, protocol.time_limit)


def make_scenario(name: str | int, time_limit: float | None | Literal["paper"] = "paper", **params) -> ScenarioState:
    """A scenario's state by name (any alias) with the keys of its protocol section as ``params``
    (:class:`PowerGridConfig`: ``switches``, ``order``, ``activation_radius``; :class:`MonitoringConfig`:
    ``tiles_x``, ``tiles_y``, ``x_range``, ``y_range``, ``tile_centres``, ``visit_radius``) and a time limit
    (default: the paper's). A bad or unknown key raises ``ValueError`` naming it and what was expected.
    """
    cls = scenario_class(name)
    try:
        config = cls.config.model_validate(params)
    except ValidationError as exc:
        raise ValueError("; ".join(describe_errors(exc, cls.config, cls.info.name))) from None
    return cls.state(config, cls.info.paper_time_limit_s if time_limit == "paper" else time_limit)
