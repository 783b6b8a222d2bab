"""A fake Force Dimension SDK (``fake_dhd.c``, package data) built with the C compiler, for tests and bench.

:func:`build_fake_sdk` compiles it into a shared library; :class:`FakeSdk` loads that library (the same
file the ``omega6`` driver then loads: one process, one copy) and reads back what was rendered.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from importlib import resources
from pathlib import Path

from experiment.devices.base import DeviceError

LIBRARY_NAME = "libdhd_fake.so"


def compiler() -> str | None:
    """The C compiler on PATH (cc, gcc or clang), or None."""
    return next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)


def build_fake_sdk(dest: Path) -> Path:
    """Compile the fake libdhd into ``dest`` (a folder); returns the library's path."""
    cc = compiler()
    if cc is None:
        raise DeviceError("no C compiler (cc, gcc, clang) to build the fake Force Dimension SDK")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    src = dest / "fake_dhd.c"
    src.write_bytes(resources.files("experiment.devices").joinpath("fake_dhd.c").read_bytes())
    out = dest / LIBRARY_NAME
    run = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", str(out), str(src), "-lpthread", "-lm"],
                         capture_output=True, text=True)
    if run.returncode != 0:
        raise DeviceError(f"building the fake SDK failed: {run.stderr.strip()}")
    return out


class FakeSdk:
    """The fake's controls (``fake_*`` in fake_dhd.c) on a loaded copy of the library."""

    def __init__(self, path: Path | str):
        self.path = str(path)
        lib = self.lib = ctypes.CDLL(self.path)
        lib.fake_set_position.argtypes = [ctypes.c_double] * 3
        lib.fake_set_buttons.argtypes = [ctypes.c_uint]
        lib.fake_fail_after.argtypes = [ctypes.c_long]
        lib.fake_nan_after.argtypes = [ctypes.c_long]
        lib.fake_last_force.argtypes = [ctypes.POINTER(ctypes.c_double)]
        for name in ("fake_max_norm", "fake_zero_since", "fake_cap"):
            getattr(lib, name).restype = ctypes.c_double
        lib.fake_calls.restype = ctypes.c_long

    def reset(self) -> None:
        self.lib.fake_reset()

    def set_position(self, x: float, y: float, z: float) -> None:
        self.lib.fake_set_position(x, y, z)

    def set_buttons(self, mask: int) -> None:
        self.lib.fake_set_buttons(mask)

    def fail_after(self, reads: int) -> None:
        self.lib.fake_fail_after(reads)

    def nan_after(self, reads: int) -> None:
        self.lib.fake_nan_after(reads)

    def last_force(self) -> tuple[tuple[float, float, float], bool]:
        """(the last force set, N, device frame; whether forces are enabled)."""
        buf = (ctypes.c_double * 3)()
        enabled = self.lib.fake_last_force(buf)
        return (buf[0], buf[1], buf[2]), bool(enabled)

    @property
    def max_norm(self) -> float:
        """The largest force ever asked for, N."""
        return float(self.lib.fake_max_norm())

    @property
    def calls(self) -> int:
        return int(self.lib.fake_calls())

    @property
    def zero_since(self) -> float:
        """time.monotonic() at which the force went from nonzero to zero (-1 while nonzero)."""
        return float(self.lib.fake_zero_since())

    @property
    def cap(self) -> float:
        """The dhdSetMaxForce value (-1 if never set)."""
        return float(self.lib.fake_cap())

    @property
    def is_open(self) -> bool:
        return bool(self.lib.fake_is_open())
