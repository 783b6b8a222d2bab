"""The registry of input-device drivers: the built-in ones and those a lab adds through an entry point.

Built in: ``simulated`` (a simulated participant) and ``replay`` (a logged command stream) produce the
rate command u_h themselves; ``udp`` (:mod:`~experiment.devices.udp`) and ``omega6``
(:mod:`~experiment.devices.omega6`) are handle drivers, run live by
:class:`~experiment.devices.live.LiveDevice`.

A lab adds a handle driver by naming a class in the ``navstudy.devices`` entry point group of its own
package (``pyproject.toml``)::

    [project.entry-points."navstudy.devices"]
    falcon = "mylab.haptics:FalconDriver"

The class follows :class:`~experiment.devices.base.HandleDriver`; it is constructed with the
``--device-option KEY=VALUE`` pairs as a dict, may define ``probe(options) -> Probe`` (a classmethod:
can it open here?), and its docstring's first line is its summary in ``navstudy devices``. An entry point
with a built-in's name is ignored (and listed as such).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Literal

from experiment.devices.base import DeviceError, HandleDriver, Probe

GROUP = "navstudy.devices"


@dataclass(frozen=True)
class DriverSpec:
    """One driver: ``kind`` "handle" (a HandleDriver class, run live) or "operator" (makes u_h itself)."""

    name: str
    kind: Literal["handle", "operator"]
    summary: str
    origin: str  # "built-in", or the entry point ("mylab.haptics:FalconDriver from mylab 1.0")
    load: Callable[[], Any]  # → the HandleDriver class (handle drivers)
    probe: Callable[[Mapping[str, str]], Probe]
    error: str = ""  # why an entry point could not be loaded ("" when it could)


def _udp():
    from experiment.devices.udp import UdpDriver

    return UdpDriver


def _omega6():
    from experiment.devices.omega6 import Omega6Driver

    return Omega6Driver


def _probe_of(load: Callable[[], Any]) -> Callable[[Mapping[str, str]], Probe]:
    def probe(options: Mapping[str, str]) -> Probe:
        try:
            cls = load()
        except Exception as exc:  # a lab's driver that cannot even be imported
            return Probe(False, f"cannot load it: {type(exc).__name__}: {exc}")
        fn = getattr(cls, "probe", None)
        if not callable(fn):
            return Probe(True, "no check available (the driver has no probe)")
        try:
            return fn(options)
        except Exception as exc:
            return Probe(False, f"its probe failed: {type(exc).__name__}: {exc}")

    return probe


def _always(detail: str) -> Callable[[Mapping[str, str]], Probe]:
    return lambda options: Probe(True, detail)


def builtin_drivers() -> dict[str, DriverSpec]:
    return {
        "simulated": DriverSpec("simulated", "operator", "a simulated participant (experiment.operators)",
                                "built-in", lambda: None, _always("always (no hardware)")),
        "replay": DriverSpec("replay", "operator", "a logged command stream (navstudy replay)", "built-in",
                             lambda: None, _always("for logged files: navstudy replay")),
        "udp": DriverSpec("udp", "handle", "a handle served by another process over UDP (datagrams: sequence "
                          "numbers, heartbeat)", "built-in", _udp, _probe_of(_udp)),
        "omega6": DriverSpec("omega6", "handle", "Force Dimension Omega.6 through the lab's SDK (ctypes, libdhd)",
                             "built-in", _omega6, _probe_of(_omega6)),
    }


def _summary(obj: Any) -> str:
    doc = (getattr(obj, "__doc__", None) or "").strip()
    return doc.splitlines()[0] if doc else ""


def _from_entry_point(ep) -> DriverSpec:
    where = f"{ep.value} from {ep.dist.name} {ep.dist.version}" if ep.dist is not None else ep.value
    try:
        cls = ep.load()
    except Exception as exc:  # listed, with the reason, rather than breaking every command
        msg = f"{type(exc).__name__}: {exc}"
        return DriverSpec(ep.name, "handle", "(cannot be loaded)", where, ep.load, _always(""), error=msg)
    return DriverSpec(ep.name, "handle", _summary(cls), where, lambda: cls, _probe_of(lambda: cls))


def drivers() -> dict[str, DriverSpec]:
    """Every driver: the built-in ones, then the entry points of group ``navstudy.devices``."""
    found = builtin_drivers()
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        if ep.name in found:
            continue
        found[ep.name] = _from_entry_point(ep)
    return found


def shadowed_entry_points() -> list[str]:
    """Entry points ignored because a built-in driver has their name."""
    names = builtin_drivers()
    return [f"{ep.name} ({ep.value})" for ep in entry_points(group=GROUP) if ep.name in names]


def unknown_device_message(name: str, names: list[str] | None = None) -> str:
    """The one message for an unknown --device: the drivers there are."""
    names = list(drivers()) if names is None else names
    return f"unknown device {name!r}; the drivers are: " + ", ".join(names)


def open_handle_driver(name: str, options: Mapping[str, str] | None = None) -> HandleDriver:
    """A handle driver by name, constructed with ``options`` (not yet opened)."""
    found = drivers()
    spec = found.get(name)
    if spec is None:
        raise DeviceError(unknown_device_message(name, list(found)))
    if spec.kind != "handle":
        raise DeviceError(f"device {name!r} is not a handle driver ({spec.summary})")
    if spec.error:
        raise DeviceError(f"device {name!r} ({spec.origin}) cannot be loaded: {spec.error}")
    return spec.load()(dict(options or {}))
