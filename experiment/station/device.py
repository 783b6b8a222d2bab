"""The ``web`` input device: the participant's browser (keyboard, mouse, gamepad) as the handle.

It follows the device protocol of :mod:`experiment.devices` (``name``, ``paced``, ``read``,
``render_force``, ``close``). :meth:`WebDevice.read` shows the observation on the participant's page (the
view of :func:`experiment.station.views.participant_view`) and returns the newest browser input mapped to
u_h by :func:`experiment.station.mapping.deflection_to_rate` — the haptic device's mapping (the
protocol's ``[device]`` keys). Input older than
``stale_after`` seconds (a frozen or backgrounded page) counts as no input (u_h = 0). In #2 the
participant's "finish" ends the trial (``Command.ended``) once.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from experiment.devices.mapping import DeviceConfig
from experiment.operators.model import Command, Observation
from experiment.station.mapping import deflection_to_rate, world_frame

SOURCES = ("keyboard", "mouse", "gamepad")


class InputState:
    """The newest deflection from the participant's page (thread-safe; latest only)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._lock = threading.Lock()
        self._clock = clock
        self._d = (0.0, 0.0)
        self._source = ""
        self._at = -math.inf
        self._finish = False
        self.messages = 0

    def update(self, dx: float, dy: float, source: str) -> None:
        """Store a deflection (anything but two finite numbers counts as none)."""
        try:
            dx, dy = float(dx), float(dy)
        except (TypeError, ValueError):
            dx = dy = 0.0
        if not (math.isfinite(dx) and math.isfinite(dy)):
            dx = dy = 0.0
        with self._lock:
            self._d = (dx, dy)
            self._source = source if source in SOURCES else ""
            self._at = self._clock()
            self.messages += 1

    def clear(self) -> None:
        """No input (the page went away)."""
        with self._lock:
            self._d, self._source, self._at = (0.0, 0.0), "", -math.inf

    def request_finish(self) -> None:
        with self._lock:
            self._finish = True

    def take_finish(self) -> bool:
        """Whether the participant asked to end the trial since the last call."""
        with self._lock:
            f, self._finish = self._finish, False
            return f

    def latest(self, stale_after: float) -> tuple[float, float, str, float]:
        """(dx, dy, source, age in s); (0, 0, "", age) when older than ``stale_after``."""
        with self._lock:
            age = self._clock() - self._at
            if age > stale_after:
                return 0.0, 0.0, "", age
            return self._d[0], self._d[1], self._source, age


class WebDevice:
    """The participant's browser as the input device (module docstring)."""

    paced = True

    def __init__(self, inputs: InputState, show: Callable[[Observation], None] | None = None, *,
                 config: DeviceConfig | None = None, stale_after: float = 0.25,
                 status: Callable[[str, str, bool], None] | None = None, name: str = "web") -> None:
        self.name = name
        self.inputs = inputs
        self.config = world_frame(config or DeviceConfig())
        self.stale_after = float(stale_after)
        self._show = show
        self._status = status
        self._finish_allowed = False

    def read(self, obs: Observation) -> Command:
        if self._show is not None:
            self._show(obs)
        dx, dy, source, age = self.inputs.latest(self.stale_after)
        u_h = deflection_to_rate(dx, dy, self.config)
        ended = self.inputs.take_finish() and obs.tile_centres is not None  # only #2 is ended by the person
        if self._status is not None:
            if source:
                self._status(self.name, f"receiving {source} input", True)
            elif math.isfinite(age) and age <= 2.0:
                self._status(self.name, "connected, no input held", True)
            else:
                self._status(self.name, "no input from the participant's page", False)
        return Command(u_h, ended)

    def render_force(self, force: np.ndarray) -> None:
        """A browser cannot push back: the force of CG-H is not rendered (the station shows it to the
        experimenter only)."""

    def close(self) -> None:
        pass
