"""``navstudy bench``, the live part: the device thread, the paced loop and the watchdog, measured.

Against the fake Omega.6 (:mod:`experiment.devices.fake_sdk`, compiled with the C compiler; without one
these numbers are not measured):

* ``device_period_us_*`` — the device thread's tick period at 1 kHz, during ...
* ``control_jitter_ms_*`` — ... a paced CG-H trial of scenario #1 at 20 Hz with the simulated world
  running and its MCAP file written (jitter: |time between two step starts − 50 ms|);
* ``watchdog_ms_*`` — stall to zero force, over ``stalls`` stalls: a device rendering 2 N whose control
  loop stops; from the loop's last heartbeat (Python's monotonic clock) to the moment the fake SDK was
  handed the zero force (its own ``CLOCK_MONOTONIC``, the same clock).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from experiment.devices.base import DeviceError
from experiment.devices.fake_sdk import FakeSdk, build_fake_sdk, compiler
from experiment.devices.live import open_live_device
from experiment.devices.mapping import DeviceConfig
from experiment.operators.model import Observation
from experiment.protocol import load_protocol, parse_protocol
from experiment.trial import run_trial

LIVE_KEYS = ("device_period_us_median", "device_period_us_p99", "device_period_us_max", "control_jitter_ms_p99",
             "control_jitter_ms_max", "step_latency_ms_p99", "live_overruns", "watchdog_ms_median", "watchdog_ms_max",
             "watchdog_stalls", "device_realtime")


def _paced_trial(lib: Path, sdk: FakeSdk, seconds: float, folder: Path) -> dict:
    proto = load_protocol("power_grid")
    text = proto.text.replace(f"time_limit_s = {proto.time_limit!r}", f"time_limit_s = {float(seconds)!r}", 1)
    sdk.reset()
    sdk.set_position(0.0, 0.03, 0.0)
    dev = open_live_device("omega6", DeviceConfig(), {"library": str(lib)})
    realtime = dev.thread.realtime
    res = run_trial(parse_protocol(text, "bench"), "CG-H", 1, dev, out=folder / "live.mcap")
    t = res.timing
    return {"device_period_us_median": t["device_period_us_median"], "device_period_us_p99": t["device_period_us_p99"],
            "device_period_us_max": t["device_period_us_max"], "control_jitter_ms_p99": t["jitter_ms_p99"],
            "control_jitter_ms_max": t["jitter_ms_max"], "step_latency_ms_p99": t["step_latency_ms_p99"],
            "live_overruns": t["overruns"], "device_realtime": bool(realtime)}


def _one_stall(lib: Path, sdk: FakeSdk, obs: Observation) -> float:
    sdk.reset()
    dev = open_live_device("omega6", DeviceConfig(ramp_in_s=0.0), {"library": str(lib)})
    try:
        end = time.monotonic() + 0.15
        while time.monotonic() < end:  # a control loop at 20 Hz, the force on
            dev.read(obs)
            dev.render_force(np.array([2.0, 0.0]))
            time.sleep(0.05)
        deadline = time.monotonic() + 2.0  # then it stops
        while dev.thread.fault is None and time.monotonic() < deadline:
            time.sleep(0.005)
        while sdk.zero_since < 0 and time.monotonic() < deadline:
            time.sleep(0.001)
        return (sdk.zero_since - dev.thread.fault_beat) * 1e3
    finally:
        dev.close()


def live_benchmark(seconds: float = 10.0, stalls: int = 20) -> dict:
    """The numbers of the module docstring (None each when there is no C compiler for the fake SDK)."""
    if compiler() is None:
        return dict.fromkeys(LIVE_KEYS)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            lib = build_fake_sdk(Path(tmp))
        except (DeviceError, OSError):  # no fake_dhd.c installed, or it does not compile here
            return dict.fromkeys(LIVE_KEYS)
        sdk = FakeSdk(lib)
        out = _paced_trial(lib, sdk, seconds, Path(tmp))
        obs = Observation.build(0.0, 0.05, np.zeros(3), np.zeros(2), np.zeros((4, 2)))
        ms = np.array([_one_stall(lib, sdk, obs) for _ in range(stalls)])
        sdk.reset()
    out.update(watchdog_ms_median=float(np.median(ms)), watchdog_ms_max=float(ms.max()), watchdog_stalls=int(ms.size))
    return out


def live_rows(result: dict) -> list[tuple[str, str, str]]:
    """The live numbers as rows of the bench table."""
    if result.get("device_period_us_p99") is None:
        return [("live device loop", "—", "not measured: the fake Omega.6 could not be built (C compiler?)")]
    rt = "real-time priority" if result["device_realtime"] else "normal priority (no real-time permission)"
    return [
        ("device thread period, median", f"{result['device_period_us_median']:.0f} µs", f"1 kHz, fake Omega.6, {rt}"),
        ("device thread period, p99", f"{result['device_period_us_p99']:.0f} µs", "target ≤ 1500 µs"),
        ("control jitter, p99", f"{result['control_jitter_ms_p99']:.2f} ms", "paced 20 Hz CG-H trial; target ≤ 5 ms"),
        ("control step latency, p99", f"{result['step_latency_ms_p99']:.2f} ms", ""),
        ("watchdog, stall to zero force, max", f"{result['watchdog_ms_max']:.1f} ms",
         f"over {result['watchdog_stalls']} stalls; target ≤ 100 ms"),
    ]
