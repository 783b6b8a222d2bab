"""The ``omega6`` driver: the Force Dimension Omega.6 through a thin ``ctypes`` binding of the SDK's ``dhd``.

The lab installs the Force Dimension SDK (navstudy never ships it, and depends on no GPL binding): the
driver loads ``libdhd`` from the ``library`` option, else ``$NAVSTUDY_DHD_LIBRARY``, else wherever
``ctypes.util.find_library("dhd")`` finds it. It uses only the standard SDK (no expert mode):

=============================  ============================================================
dhdOpen / dhdClose             the first device found / release it
dhdGetPosition                 handle position (m, the SDK's frame: x to the user, y right, z up)
dhdGetButtonMask               buttons (bit i = button i)
dhdSetForce                    force (N, same frame), every tick of the device thread (1 kHz)
dhdEnableForce                 forces on after open, off in close
dhdSetGravityCompensation      on: the handle floats where it is left
dhdSetMaxForce                 the SDK's own cap at the safe limit (second line of defence; if present)
dhdGetDeviceCount, dhdGetSystemName, dhdErrorGetLastStr, dhdGetTime
=============================  ============================================================

The C functions take the device ``char ID`` last (a C++ default of -1 in the header); the binding passes
the ID that ``dhdOpen`` returned. Calibrate the device with Force Dimension's tools before a session.
Tests replace the SDK with a small fake library built with the C compiler
(:mod:`experiment.devices.fake_sdk`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from collections.abc import Mapping

from experiment.devices.base import DeviceError, HandleState, Probe

ENV_LIBRARY = "NAVSTUDY_DHD_LIBRARY"
OPTIONS = {"library": f"path of libdhd (default ${ENV_LIBRARY}, else the system's)",
           "rate_hz": "device-thread rate (default 1000)"}
RATE_HZ = 1000.0
WORKSPACE_M = (0.08, 0.08, 0.08)  # ∅ 160 × 110 mm: ±0.08 m bounds every reachable position
FORCE_LIMIT_N = 12.0  # the Omega.6's continuous force; the mapping's force_limit_n (6 N) is the safe one

c_double_p = ctypes.POINTER(ctypes.c_double)
_SIGNATURES = {  # name: (restype, argtypes)
    "dhdOpen": (ctypes.c_int, []),
    "dhdClose": (ctypes.c_int, [ctypes.c_byte]),
    "dhdGetDeviceCount": (ctypes.c_int, []),
    "dhdGetSystemName": (ctypes.c_char_p, [ctypes.c_byte]),
    "dhdErrorGetLastStr": (ctypes.c_char_p, []),
    "dhdGetTime": (ctypes.c_double, []),
    "dhdGetPosition": (ctypes.c_int, [c_double_p, c_double_p, c_double_p, ctypes.c_byte]),
    "dhdGetButtonMask": (ctypes.c_uint, [ctypes.c_byte]),
    "dhdSetForce": (ctypes.c_int, [ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_byte]),
    "dhdEnableForce": (ctypes.c_int, [ctypes.c_ubyte, ctypes.c_byte]),
    "dhdSetGravityCompensation": (ctypes.c_int, [ctypes.c_int, ctypes.c_byte]),
}
_OPTIONAL = {"dhdSetMaxForce": (ctypes.c_int, [ctypes.c_double, ctypes.c_byte])}


def find_library(options: Mapping[str, str] | None = None) -> str | None:
    """Where libdhd is: the ``library`` option, ``$NAVSTUDY_DHD_LIBRARY``, or the system's (None: nowhere)."""
    opts = options or {}
    return opts.get("library") or os.environ.get(ENV_LIBRARY) or ctypes.util.find_library("dhd")


def load_sdk(path: str) -> ctypes.CDLL:
    """libdhd with the signatures above declared; DeviceError if it is not there or lacks a function."""
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        raise DeviceError(f"cannot load the Force Dimension SDK from {path}: {exc}") from None
    for name, (res, args) in {**_SIGNATURES, **_OPTIONAL}.items():
        try:
            fn = getattr(lib, name)
        except AttributeError:
            if name in _OPTIONAL:
                continue
            raise DeviceError(f"{path} has no {name}(): not the Force Dimension SDK's libdhd") from None
        fn.restype, fn.argtypes = res, args
    return lib


class Omega6Driver:
    """The Omega.6 as a :class:`~experiment.devices.base.HandleDriver` (module docstring)."""

    name = "omega6"
    workspace = WORKSPACE_M
    force_limit_n = FORCE_LIMIT_N

    def __init__(self, options: Mapping[str, str] | None = None):
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(OPTIONS))
        if unknown:
            raise DeviceError(f"device 'omega6' has no option {unknown[0]!r}; its options are: {', '.join(OPTIONS)}")
        self.library = find_library(opts)
        self.rate_hz = float(opts.get("rate_hz", RATE_HZ))
        self.safe_limit_n = FORCE_LIMIT_N  # lowered to the mapping's limit by set_safe_limit
        self._lib: ctypes.CDLL | None = None
        self._id = ctypes.c_byte(-1)
        self._xyz = (ctypes.c_double(), ctypes.c_double(), ctypes.c_double())
        self._refs = tuple(ctypes.byref(v) for v in self._xyz)

    @classmethod
    def probe(cls, options: Mapping[str, str] | None = None) -> Probe:
        try:
            drv = cls(options)
            if drv.library is None:
                return Probe(False, f"Force Dimension SDK not found (install it, or set ${ENV_LIBRARY} to libdhd)")
            lib = load_sdk(drv.library)
        except DeviceError as exc:
            return Probe(False, str(exc))
        n = lib.dhdGetDeviceCount()
        if n < 1:
            return Probe(False, f"SDK {drv.library} found, but no device is connected")
        return Probe(True, f"SDK {drv.library}, {n} device(s) connected")

    def _error(self, what: str) -> DeviceError:
        text = self._lib.dhdErrorGetLastStr() if self._lib is not None else None
        return DeviceError(f"{what} failed: {text.decode(errors='replace') if text else 'unknown SDK error'}")

    def open(self) -> None:
        if self.library is None:
            raise DeviceError(f"device 'omega6': Force Dimension SDK not found (set ${ENV_LIBRARY} to libdhd)")
        self._lib = lib = load_sdk(self.library)
        dev = lib.dhdOpen()
        if dev < 0:
            raise self._error("dhdOpen")
        self._id = ctypes.c_byte(dev)
        try:
            if hasattr(lib, "dhdSetMaxForce") and lib.dhdSetMaxForce(self.safe_limit_n, self._id) < 0:
                raise self._error("dhdSetMaxForce")
            if lib.dhdSetForce(0.0, 0.0, 0.0, self._id) < 0:
                raise self._error("dhdSetForce")
            if lib.dhdSetGravityCompensation(1, self._id) < 0:
                raise self._error("dhdSetGravityCompensation")
            if lib.dhdEnableForce(1, self._id) < 0:
                raise self._error("dhdEnableForce")
        except DeviceError:
            self.close()
            raise

    def set_safe_limit(self, limit_n: float) -> None:
        """Cap forces at ``limit_n`` in the SDK as well (call before :meth:`open`)."""
        self.safe_limit_n = min(float(limit_n), FORCE_LIMIT_N)

    def read(self) -> HandleState:
        lib = self._lib
        if lib is None:
            raise DeviceError("not open")
        if lib.dhdGetPosition(*self._refs, self._id) < 0:
            raise self._error("dhdGetPosition")
        x, y, z = self._xyz
        return HandleState((x.value, y.value, z.value), int(lib.dhdGetButtonMask(self._id)), float(lib.dhdGetTime()))

    def render(self, force: tuple[float, float, float]) -> None:
        lib = self._lib
        if lib is None:
            raise DeviceError("not open")
        if lib.dhdSetForce(force[0], force[1], force[2], self._id) < 0:
            raise self._error("dhdSetForce")

    def close(self) -> None:
        """Zero force, forces off, release the device (every step tried even if one fails; idempotent)."""
        lib, self._lib = self._lib, None
        if lib is None:
            return
        lib.dhdSetForce(0.0, 0.0, 0.0, self._id)
        lib.dhdEnableForce(0, self._id)
        lib.dhdClose(self._id)
