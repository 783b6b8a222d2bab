"""The device protocol: what every input device driver provides, and how a device fails.

Two levels, one trial loop:

* :class:`HandleDriver` — a physical (or remote) handle: ``open``, ``close``, its rate ``rate_hz``, its
  ``workspace`` (half-extents about the device origin, m, device frame) and its safe ``force_limit_n``; ``read``
  returns the handle (:class:`HandleState`: position in device coordinates, buttons, the device's
  timestamp), ``render`` applies a force (N, device frame). The Omega.6 (:mod:`~experiment.devices.omega6`),
  the UDP bridge (:mod:`~experiment.devices.udp`) and a lab's own drivers (entry point group
  ``navstudy.devices``) are handle drivers. :class:`~experiment.devices.live.LiveDevice` runs one in a
  device thread at its rate, maps the handle to the rate command u_h (eq. (10)) and the force of eq. (5)
  back onto the handle, with a watchdog.
* :class:`InputDevice` — what the trial loop (:func:`experiment.trial.run_trial`) talks to once per
  control step: ``read(observation) -> Command`` (u_h and "ended"), ``render_force`` (world frame, N),
  ``close``. A :class:`~experiment.devices.live.LiveDevice` is one; so are the ``simulated`` participant
  and the ``replay`` of a logged command stream, which produce u_h directly (no handle) and are not paced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from experiment.errors import UserError
from experiment.operators.model import Command, Observation

FaultKind = Literal["device_fault", "stall"]


@dataclass(frozen=True)
class HandleState:
    """One reading of a handle: ``position`` (x, y, z) in m in the device's frame, ``buttons`` a bit mask
    (bit i = button i pressed), ``device_time`` the device's own clock in s (0.0 if it has none)."""

    position: tuple[float, float, float]
    buttons: int = 0
    device_time: float = 0.0


@dataclass(frozen=True)
class Probe:
    """Whether a driver can open here, and why (SDK found, port free, ...)."""

    available: bool
    detail: str


@runtime_checkable
class HandleDriver(Protocol):
    """A handle with force feedback (or without: then ``render`` ignores the force)."""

    name: str  # the driver's name, as in the registry
    rate_hz: float  # the rate its device thread runs at
    workspace: tuple[float, float, float]  # half-extents about the device origin, m, device frame
    force_limit_n: float  # the largest force it may ever render (the safe continuous limit), N

    def open(self) -> None: ...

    def read(self) -> HandleState | None:
        """The newest handle state, or None when nothing new arrived since the last read (the device
        thread counts how long nothing arrives: a silent device trips the watchdog)."""

    def render(self, force: tuple[float, float, float]) -> None: ...

    def close(self) -> None:
        """Force off (zero force, forces disabled), then release the device. Idempotent."""


class InputDevice(Protocol):
    """What the trial loop needs from an input device."""

    name: str  # logged in /operator/command and the trial metadata
    paced: bool  # True: a live device, the loop keeps to the wall clock

    def read(self, obs: Observation) -> Command: ...

    def render_force(self, force: np.ndarray) -> None: ...

    def close(self) -> None: ...


class DeviceError(UserError):
    """A driver could not do what was asked (no SDK, a busy port, the SDK returned an error, ...)."""


class DeviceFaultError(UserError):
    """The device (``kind`` "device_fault") or the control loop (``kind`` "stall") failed during a trial:
    the force has been zeroed; the trial ends, its file kept and marked with ``kind`` and this message."""

    kind: FaultKind = "device_fault"

    def __init__(self, message: str, *, kind: FaultKind = "device_fault", device: str = ""):
        super().__init__(message)
        self.kind = kind
        self.device = device


class DeviceDataError(DeviceFaultError, ValueError):
    """An input device delivered something that is not a command; the trial stops (its file is kept)."""


class InputExhaustedError(RuntimeError):
    """A logged command stream ran out before the trial ended."""


class TrialAborted(KeyboardInterrupt):
    """The experimenter aborted a paused trial (Ctrl-C, then 'abort'); its file is kept."""
