"""Input devices: the protocol every driver follows, the registry of drivers, and the drivers.

A device gives the trial loop, once per control step, the operator's command (the rate u_h of the
controlled point, and whether the operator ends the trial), and renders the haptic force of CG-H.
``paced`` devices are live (a person at a handle): the loop runs in step with the wall clock for them;
unpaced ones (a simulated operator, a logged input stream) run as fast as the machine can.

Modules: :mod:`~experiment.devices.base` (the protocol, the errors), :mod:`~experiment.devices.registry`
(drivers by name; the ``navstudy.devices`` entry points), :mod:`~experiment.devices.mapping` (handle →
u_h, force → handle: the ``[device]`` protocol keys), :mod:`~experiment.devices.thread` (the device
thread and its watchdog), :mod:`~experiment.devices.live` (a handle driver as the loop's input device),
and the drivers :mod:`~experiment.devices.simulated`, :mod:`~experiment.devices.replay`,
:mod:`~experiment.devices.udp` (with the reference client :mod:`~experiment.devices.udp_client`) and
:mod:`~experiment.devices.omega6`.
"""

from experiment.devices.base import (
    DeviceDataError,
    DeviceError,
    DeviceFaultError,
    HandleDriver,
    HandleState,
    InputDevice,
    InputExhaustedError,
    Probe,
    TrialAborted,
)
from experiment.devices.registry import drivers, unknown_device_message
from experiment.devices.replay import ReplayDevice
from experiment.devices.simulated import SimulatedDevice

__all__ = [
    "DeviceDataError",
    "DeviceError",
    "DeviceFaultError",
    "HandleDriver",
    "HandleState",
    "InputDevice",
    "InputExhaustedError",
    "Probe",
    "ReplayDevice",
    "SimulatedDevice",
    "TrialAborted",
    "drivers",
    "unknown_device_message",
]
