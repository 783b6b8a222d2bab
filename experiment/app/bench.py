"""``navstudy bench``: the speed of the controller and of a simulated trial, as numbers and JSON.

Measured at the protocol defaults (``protocols/power_grid.toml``) on one core:
* ``step_us_*`` — one full control step (:func:`experiment.world.plant.advance`): EKF predict + update,
  the five tasks, the Gramian with its analytic gradient, the feedback; condition CG-H;
* ``gradient_us_median`` — ∇ log‖G‖_μ, analytic; ``gradient_fd_us_median`` — the same by central
  differences (2 × 2N Gramian evaluations, the naive way); their ratio and relative difference;
* ``operator_act_us_*`` — one step of the simulated operator (its device's ``read``) during that trial;
* ``realtime_factor`` — simulated seconds per wall second of a closed-loop trial with a simulated
  operator, no recording; ``realtime_factor_recorded`` — the same writing its MCAP file (each the best of
  two runs, alternated); ``recorded_over_unrecorded`` their ratio.
* the live device loop (device thread period, paced-loop jitter, watchdog): :mod:`experiment.app.bench_live`.
Times are wall-clock (time.perf_counter_ns), after a warm-up (numba compilation is not counted).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from experiment.control.conditions import CONDITIONS
from experiment.control.controller import Controller
from experiment.protocol import load_protocol
from experiment.world.configure import controller_config, plant_config
from experiment.world.plant import advance, initial_state


def _timed(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


class _TimedDevice:
    """Wraps a device and records how long each ``read`` (the simulated operator's step) takes."""

    def __init__(self, device) -> None:
        self.device = device
        self.read_us: list[float] = []

    def read(self, obs):
        t0 = time.perf_counter_ns()
        command = self.device.read(obs)
        self.read_us.append((time.perf_counter_ns() - t0) / 1e3)
        return command

    def __getattr__(self, attr):  # name, paced, render_force, close … are the wrapped device's
        return getattr(self.device, attr)


def _step_and_gradient(steps: int, gradient_repeats: int) -> dict:
    """The control step (``plant.advance``) and the gradient, analytic and by central differences."""
    protocol = load_protocol("power_grid")
    ctrl = Controller(controller_config(protocol))
    plant = plant_config(protocol)
    cond = CONDITIONS["CG-H"]
    rng = np.random.default_rng(0)
    state = initial_state(ctrl, plant)
    for _ in range(200):  # warm-up: compile, and leave the initial transient
        advance(ctrl, plant, state, np.zeros(2), cond, rng)
    X = state.ctrl.control_points.copy()
    b_now = ctrl.rows(state.ctrl.s)[0]
    P_inv = np.linalg.inv(state.ekf.P)

    def one_step() -> None:  # the operator moves the point on a slow circle: the path stays in the arena
        a = 0.3 * state.t
        advance(ctrl, plant, state, np.array([0.1 * np.cos(a), 0.1 * np.sin(a)]), cond, rng)

    def finite_differences() -> np.ndarray:
        h, flat, g = 1e-6, X.reshape(-1), np.empty(X.size)
        for i in range(X.size):
            e = np.zeros(X.size)
            e[i] = h
            plus = ctrl.log_schatten_and_gradient((flat + e).reshape(X.shape), b_now, P_inv)[0]
            minus = ctrl.log_schatten_and_gradient((flat - e).reshape(X.shape), b_now, P_inv)[0]
            g[i] = (plus - minus) / (2 * h)
        return g

    step = _timed(one_step, steps)
    analytic = _timed(lambda: ctrl.log_schatten_and_gradient(X, b_now, P_inv), gradient_repeats)
    fd_times = _timed(finite_differences, max(10, gradient_repeats // 10))
    g_analytic, g_fd = ctrl.log_schatten_and_gradient(X, b_now, P_inv)[1], finite_differences()
    return {
        "step_us_median": float(np.median(step)),
        "step_us_p99": float(np.percentile(step, 99)),
        "gradient_us_median": float(np.median(analytic)),
        "gradient_fd_us_median": float(np.median(fd_times)),
        "gradient_speedup": float(np.median(fd_times) / np.median(analytic)),
        "gradient_rel_error": float(np.linalg.norm(g_analytic - g_fd) / np.linalg.norm(g_fd)),
        "samples": int(ctrl.config.n_samples),
        "control_points": int(ctrl.config.n_control),
        "control_hz": float(1.0 / plant.dt),
    }


def _trial_numbers() -> dict:
    """A closed-loop trial at the defaults (power_grid, CG-H, seed 1, the simulated operator): the
    operator's step time, then the trial unrecorded and recorded, alternately twice, the best of each
    (the same plain device in both, so the ratio compares recording and nothing else)."""
    from experiment.devices import SimulatedDevice
    from experiment.operators.population import sample_operator_params
    from experiment.trial import run_trial

    protocol = load_protocol("power_grid")

    def device():
        return SimulatedDevice(sample_operator_params(1), "power_grid", 1)

    timed = _TimedDevice(device())
    run_trial(protocol, "CG-H", 1, timed)
    plain, recorded = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(2):
            plain.append(run_trial(protocol, "CG-H", 1, device()).realtime_factor)
            rec = run_trial(protocol, "CG-H", 1, device(), out=Path(tmp) / f"bench{i}.mcap", fsync=False)
            recorded.append(rec.realtime_factor)
        size, minutes = rec.path.stat().st_size, rec.outcome["duration_s"] / 60.0
    operator_us = np.asarray(timed.read_us)
    return {
        "operator_act_us_median": float(np.median(operator_us)),
        "operator_act_us_p99": float(np.percentile(operator_us, 99)),
        "realtime_factor": float(max(plain)),
        "realtime_factor_recorded": float(max(recorded)),
        "log_mb_per_minute": size / 1e6 / minutes,
        "recorded_over_unrecorded": float(max(plain) / max(recorded)),
    }


def run_benchmark(steps: int = 3000, gradient_repeats: int = 300, live_seconds: float = 10.0,
                  scale: bool = False) -> dict:
    """Run every measurement; returns the JSON-ready dict (microseconds unless named otherwise).
    ``live_seconds``: length of the paced trial of :mod:`experiment.app.bench_live`; ``scale``: also the
    measurements of :mod:`experiment.app.bench_scale` (metrics-only trials, cold start, Dask speed-up)."""
    from experiment.app.bench_live import live_benchmark

    return {
        **_step_and_gradient(steps, gradient_repeats),
        **_trial_numbers(),
        **live_benchmark(live_seconds),
        **(scale_benchmark() if scale else {}),
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }


def scale_benchmark() -> dict:
    """The keys of issue #15 that take a minute or more (``navstudy bench --scale``)."""
    from experiment.app.bench_scale import cold_start_s, dask_speedup_2_workers, metrics_only_realtime_factor

    cold = cold_start_s()
    return {"metrics_only_realtime_factor": metrics_only_realtime_factor()["metrics_only_realtime_factor"],
            "cold_start_s": cold["cold_start_s"], "cold_start_no_cache_s": cold["cold_start_no_cache_s"],
            "dask_speedup_2_workers": dask_speedup_2_workers()["dask_speedup_2_workers"]}


def _seconds(value: float | None) -> str:
    return "n/a (needs a source checkout)" if value is None else f"{value:.1f} s"


def _scale_rows(result: dict) -> list[tuple[str, str, str]]:
    if "cold_start_s" not in result:
        return []
    return [("metrics-only trial, real-time factor", f"{result['metrics_only_realtime_factor']:.0f} ×", "target ≥ 500"),
            ("first trial after a fresh install (the wheel)", _seconds(result["cold_start_s"]), "target ≤ 10 s"),
            ("first trial, empty numba cache (compiling)", _seconds(result["cold_start_no_cache_s"]), ""),
            ("Dask speed-up, 2 workers over 1", f"{result['dask_speedup_2_workers']:.2f} ×", "target ≥ 1.8")]


def format_benchmark(result: dict) -> str:
    from experiment.app.bench_live import live_rows

    rows = [
        ("control step, median", f"{result['step_us_median']:.1f} µs", "target ≤ 200 µs (1 kHz loop, 5× margin)"),
        ("control step, p99", f"{result['step_us_p99']:.1f} µs", ""),
        ("gradient, analytic", f"{result['gradient_us_median']:.1f} µs", ""),
        ("gradient, central differences", f"{result['gradient_fd_us_median']:.1f} µs", ""),
        ("gradient speed-up", f"{result['gradient_speedup']:.1f} ×", "target ≥ 20"),
        ("gradient relative error", f"{result['gradient_rel_error']:.2e}", ""),
        ("simulated operator step, median", f"{result['operator_act_us_median']:.1f} µs", ""),
        ("simulated operator step, p99", f"{result['operator_act_us_p99']:.1f} µs", ""),
        ("real-time factor (no log)", f"{result['realtime_factor']:.0f} ×", "simulated s per wall s, one core"),
        ("real-time factor (with MCAP)", f"{result['realtime_factor_recorded']:.0f} ×", ""),
        ("recorded ÷ unrecorded trial time", f"{result['recorded_over_unrecorded']:.2f} ×", "target ≤ 1.25"),
        ("log size", f"{result['log_mb_per_minute']:.2f} MB/min", "target ≤ 1.5"),
        ("samples × control points", f"{result['samples']} × {result['control_points']}", ""),
        *live_rows(result),
        *_scale_rows(result),
        ("machine", f"{result['cores']} cores, {result['machine']}, Python {result['python']}", ""),
    ]
    w = max(len(r[0]) for r in rows)
    v = max(len(r[1]) for r in rows)
    return "\n".join(f"{a:<{w}}  {b:>{v}}  {c}".rstrip() for a, b, c in rows)
