"""What each page is sent: pure functions from the loop's data to small JSON-ready dicts.

The participant's view is built from the :class:`~experiment.operators.model.Observation` only — what a
participant perceives — plus the trial's static layout (markers, switch positions and order, the view's
bounds). It never holds the real robot, λ_min or the condition's name: its keys are exactly
:data:`PARTICIPANT_KEYS` (and ``arrow`` only when the observation has one, i.e. in CG-V, eq. (5)).
The experimenter's view adds the real robot, λ_min(P⁻¹), the force of CG-H, the condition and the plan.
Numbers are rounded to the millimetre (positions) or the milliradian (headings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from experiment.operators.model import Observation
from experiment.protocol import Protocol

PARTICIPANT_KEYS = frozenset({"t", "time_left", "time_limit", "task", "bounds", "markers", "robot", "path",
                              "point", "switches", "tiles", "arrow", "can_finish"})
_MARGIN = 1.0  # m around the markers, switches and tiles (the path may bulge beyond them)


@dataclass(frozen=True)
class TrialHeader:
    """A trial's static facts: the layout everyone sees, and (experimenter only) condition and plan."""

    scenario: str  # "power_grid" | "infrastructure_monitoring"
    condition: str  # experimenter only
    time_limit: float
    markers: tuple[tuple[float, float], ...]
    switches: tuple[tuple[float, float], ...] = ()  # #1, in the protocol's order of positions
    switch_order: tuple[int, ...] = ()  # #1, activation order (indices into switches)
    tiles: tuple[tuple[float, float], ...] = ()  # #2
    plan: str = ""  # experimenter only, e.g. "P03 · scenario 1 of 2 · trial 2 of 4 · attempt 1"
    bounds: tuple[float, float, float, float] = field(default=(-3.0, -3.0, 3.0, 3.0))  # x0, y0, x1, y1

    @classmethod
    def from_protocol(cls, protocol: Protocol, condition: str, plan: str = "") -> TrialHeader:
        """The header of a trial of ``protocol`` under ``condition``."""
        task = protocol.task
        markers = tuple((float(x), float(y)) for x, y in np.asarray(protocol.controller.sensor.markers))
        switches: tuple = ()
        order: tuple = ()
        tiles: tuple = ()
        if protocol.scenario == "power_grid":
            switches = tuple((float(x), float(y)) for x, y in task.switch_positions)
            order = tuple(int(i) for i in task.activation_order)
        else:
            tiles = tuple((float(x), float(y)) for x, y in task.centres())
        pts = np.array(markers + switches + tiles, dtype=float).reshape(-1, 2)
        lo, hi = pts.min(axis=0) - _MARGIN, pts.max(axis=0) + _MARGIN
        return cls(protocol.scenario, str(condition), float(protocol.time_limit), markers, switches, order, tiles,
                   plan, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))


def _xy(p) -> list[float]:
    return [round(float(p[0]), 3), round(float(p[1]), 3)]


def _pose(q) -> list[float]:
    return [round(float(q[0]), 3), round(float(q[1]), 3), round(float(q[2]), 3)]


def switch_states(header: TrialHeader, next_switch: np.ndarray | None) -> list[str]:
    """Per switch: "done" (green), "next" (red) or "off" (grey), from the next switch the participant is
    shown — the switches turn on in ``switch_order``, so those before the next one are done."""
    n = len(header.switches)
    if n == 0:
        return []
    if next_switch is None:
        return ["done"] * n
    pos = np.asarray(header.switches, dtype=float)
    nxt = int(np.argmin(np.hypot(*(pos - np.asarray(next_switch, dtype=float)).T)))
    order = list(header.switch_order) or list(range(n))
    k = order.index(nxt)
    states = ["off"] * n
    for i in order[:k]:
        states[i] = "done"
    states[nxt] = "next"
    return states


def participant_view(header: TrialHeader, obs: Observation) -> dict:
    """What the participant's page draws at this step (module docstring)."""
    view: dict = {
        "t": round(obs.t, 3),
        "time_left": round(max(header.time_limit - obs.t, 0.0), 3),
        "time_limit": header.time_limit,
        "task": "switches" if header.switches else "tiles",
        "bounds": list(header.bounds),
        "markers": [_xy(m) for m in header.markers],
        "robot": _pose(obs.estimated_pose),
        "path": [_xy(p) for p in obs.path_samples],
        "point": _xy(obs.controlled_point),
        "can_finish": not header.switches,  # #2: the participant ends the trial
    }
    if header.switches:
        view["switches"] = [[x, y, s] for (x, y), s in zip(header.switches, switch_states(header, obs.next_switch),
                                                          strict=True)]
    if obs.tile_centres is not None:
        vis = obs.tiles_visited if obs.tiles_visited is not None else np.zeros(len(obs.tile_centres), dtype=bool)
        view["tiles"] = [[*_xy(c), int(bool(v))] for c, v in zip(obs.tile_centres, vis, strict=True)]
    if obs.arrow is not None:
        view["arrow"] = _xy(obs.arrow)  # CG-V: the guidance of eq. (5), m (already scaled for display)
    return view


def experimenter_view(header: TrialHeader, obs: Observation, true_pose: np.ndarray, lambda_min: float,
                      real_tiles: np.ndarray | None = None) -> dict:
    """The participant's view plus what only the experimenter sees (module docstring)."""
    view = participant_view(header, obs)
    view.update({
        "condition": header.condition,
        "plan": header.plan,
        "scenario": header.scenario,
        "true_robot": _pose(true_pose),
        "lambda_min": round(float(lambda_min), 4) if math.isfinite(lambda_min) else None,
    })
    if obs.force is not None:
        view["force"] = _xy(obs.force)
    if real_tiles is not None:
        view["real_tiles"] = [int(bool(v)) for v in real_tiles]
    return view
