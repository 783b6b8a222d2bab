"""The wheel's ``build_py`` (``[tool.setuptools] cmdclass`` in pyproject.toml): after copying the sources,
compile the numba kernels into the copy so the wheel ships numba's cache (issue #15).

setuptools loads this file on its own (``experiment`` is not imported), so it uses only the standard
library and setuptools. The kernels are compiled by a separate process, ``python -m
experiment.app.precompile`` run on the copied sources (``PYTHONPATH`` = the build folder, ahead of any
installed copy; ``NUMBA_CACHE_DIR`` removed so numba writes ``__pycache__/*.nbi|*.nbc`` beside them), which
then go into the wheel with the sources. numba checks each cache entry against a hash of its source file,
its own version and the CPU, so a wheel installed elsewhere recompiles instead of using a foreign cache.

When that process cannot run (a build-isolated ``pip install .`` has no numba or numpy; an unusual
platform), the wheel is built without the cache and one line says so: the first trial then compiles.
An editable install (``pip install -e .``) copies nothing and compiles nothing here: its first trial
compiles into the checkout's ``__pycache__``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from setuptools.command.build_py import build_py

PACKAGE = "experiment"
CACHE_SUFFIXES = (".nbi", ".nbc")
SKIP = "NAVSTUDY_NO_NUMBA_CACHE"
"""Set (to anything) in the environment to build the wheel without the compiled cache."""


def _compile_env(build_lib: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    # keep whatever the build environment puts on PYTHONPATH (build isolation), with the copy first
    env["PYTHONPATH"] = os.pathsep.join(p for p in (build_lib, os.environ.get("PYTHONPATH", "")) if p)
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # no .pyc of the build's own run slips into the wheel
    return env


def _cache_files(build_lib: str) -> list[str]:
    root = Path(build_lib, PACKAGE)
    return sorted(str(p) for p in root.rglob("__pycache__/*") if p.suffix in CACHE_SUFFIXES)


def _drop_stale(build_lib: str) -> None:
    """A build folder reused from an earlier build may hold a cache of older sources: start clean."""
    for path in _cache_files(build_lib):
        os.remove(path)


class BuildPyWithNumbaCache(build_py):
    """``build_py``, then the numba cache of a short trial of each scenario and condition."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False) or self.dry_run:
            return
        if os.environ.get(SKIP):
            self.announce(f"navstudy: {SKIP} is set; the wheel has no compiled numba cache", level=2)
            return
        _drop_stale(self.build_lib)
        self._compile()

    def _compile(self) -> None:
        print("navstudy: compiling the numba kernels into the wheel (about a minute)", file=sys.stderr, flush=True)
        done = subprocess.run([sys.executable, "-m", "experiment.app.precompile"], cwd=self.build_lib,
                              env=_compile_env(self.build_lib), capture_output=True, text=True)
        if done.returncode != 0:
            reason = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
            print(f"navstudy: the wheel has no compiled numba cache, its first trial will compile ({reason})",
                  file=sys.stderr, flush=True)
            _drop_stale(self.build_lib)
            return
        print(f"navstudy: {done.stdout.strip()}", file=sys.stderr, flush=True)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        """The copied files and the cache files beside them (so ``--record`` lists them too)."""
        return [*super().get_outputs(include_bytecode), *_cache_files(self.build_lib)]
