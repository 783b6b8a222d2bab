"""Helpers for the device tests: short protocols, a pure-Python handle, a free UDP port, the fake device."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

from experiment.devices.base import HandleState
from experiment.protocol import load_protocol, parse_protocol, protocols_dir

HERE = Path(__file__).resolve().parent


def short(scenario: str, limit: float):
    """The shipped protocol of ``scenario`` with a time limit of ``limit`` s."""
    text = (protocols_dir() / f"{scenario}.toml").read_text(encoding="utf-8")
    full = load_protocol(scenario).time_limit
    return parse_protocol(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {limit!r}"), "short")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PythonHandle:
    """A handle driver in pure Python: stays at ``position``; records every force; can be made to fail."""

    name = "pyhandle"

    def __init__(self, position=(0.0, 0.02, 0.0), rate_hz=1000.0, force_limit_n=12.0):
        self.position = position
        self.rate_hz = rate_hz
        self.workspace = (0.08, 0.08, 0.08)
        self.force_limit_n = force_limit_n
        self.forces: list[tuple[float, float, float]] = []
        self.silent = False
        self.raise_on_read: Exception | None = None
        self.opened = self.closed = False

    def open(self) -> None:
        self.opened = True

    def read(self):
        if self.raise_on_read is not None:
            raise self.raise_on_read
        return None if self.silent else HandleState(tuple(self.position), 0, 0.0)

    def render(self, force) -> None:
        self.forces.append(tuple(force))

    def close(self) -> None:
        self.closed = True


def fake_udp_device(port: int, *args: str) -> subprocess.Popen:
    """The fake device process (fake_udp_device.py) sending to 127.0.0.1:``port``."""
    return subprocess.Popen([sys.executable, str(HERE / "fake_udp_device.py"), str(port), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
