"""Compile the numba kernels of a trial ahead of time, into numba's cache beside the sources (issue #15).

``python -m experiment.app.precompile`` runs a short metrics-only trial (2 simulated seconds) of every
scenario under every condition, so exactly the specialisations a real trial uses get compiled (a short
trial reaches every kernel a full one does: every ``@njit(cache=True)`` function has one signature), and
numba saves them as ``__pycache__/*.nbi`` (index) and ``*.nbc`` (code) next to each source file. The wheel's
build step (:mod:`experiment._build`) runs it on the freshly copied sources, so the wheel ships the cache
and the first trial after installing it loads compiled code instead of compiling for about a minute.

numba keys that cache on a SHA-256 of the source file, the argument types, the numba version and the CPU
(its name and features): the same sources, numba and kind of CPU hit the cache; anything else misses and
numba compiles as if there were no cache (never a wrong or stale kernel).

:func:`announce_compilation` prints one line on stderr when a process starts compiling a kernel of this
package (an editable install, another CPU): the wait is then explained.
"""

from __future__ import annotations

import sys
import time
from functools import cache
from pathlib import Path

SHORT_TRIAL_S = 2.0
"""Simulated seconds of each warm-up trial: enough for every kernel (the first control step calls them all)."""

NOTICE = "navstudy: compiling the controller once (about a minute); it is cached for later runs"


def cache_files(root: Path) -> list[Path]:
    """The numba cache files (``.nbi`` indexes and ``.nbc`` compiled code) under ``root``, sorted."""
    return sorted(p for p in root.rglob("__pycache__/*") if p.suffix in (".nbi", ".nbc"))


def compile_trial_kernels(seconds: float = SHORT_TRIAL_S) -> int:
    """Run a ``seconds``-long metrics-only trial of every scenario under every condition; returns how
    many trials ran. Kernels that are not in numba's cache yet are compiled and saved."""
    from experiment.control.conditions import CONDITIONS
    from experiment.devices import SimulatedDevice
    from experiment.operators.population import sample_operator_params
    from experiment.protocol import SCENARIO_NAMES, load_protocol
    from experiment.trial import run_trial

    trials = 0
    for scenario in SCENARIO_NAMES:
        protocol = load_protocol(scenario).with_time_limit(seconds)
        for condition in CONDITIONS:  # the power pool's metrics-only trial (app.pool), without its cache
            device = SimulatedDevice(sample_operator_params(1), protocol.kind.kind, 2, label="simulated")
            run_trial(protocol, condition, 1, device, out=None)
            trials += 1
    return trials


@cache  # one listener per process, however often it is asked for
def announce_compilation() -> None:
    """From now on, the first time this process compiles a kernel of this package, print :data:`NOTICE`
    on stderr (once). Uses numba's event API; loading a kernel from numba's cache is not announced."""
    from numba.core import event

    class _Notice(event.Listener):
        said = False

        def on_start(self, ev: event.Event) -> None:
            module = getattr(getattr(ev.data.get("dispatcher"), "py_func", None), "__module__", "") or ""
            if not self.said and module.startswith("experiment."):
                self.said = True
                print(NOTICE, file=sys.stderr, flush=True)

        def on_end(self, ev: event.Event) -> None:
            pass

    event.register("numba:compile", _Notice())


def main() -> int:
    """Compile, then print what is in the cache of the ``experiment`` package that was imported."""
    import experiment

    t0 = time.perf_counter()
    trials = compile_trial_kernels()
    root = Path(experiment.__file__).resolve().parent
    files = cache_files(root)
    indexes = sum(p.suffix == ".nbi" for p in files)
    print(f"{trials} short trials in {time.perf_counter() - t0:.0f} s; numba cache under {root}: "
          f"{indexes} functions, {len(files) - indexes} compiled specialisations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
