"""The shipped study protocols (TOML data files: the two scenarios with the paper's numbers and the study
plan). A package only so the files travel in the wheel; read them with :func:`shipped`."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

NAMES = ("power_grid", "infrastructure_monitoring", "study")


def folder() -> Path:
    """The folder holding the shipped ``*.toml`` files (in a checkout or in an installed wheel)."""
    return Path(str(resources.files(__name__)))


def shipped(name: str) -> Path:
    """The shipped file ``name`` (``power_grid``, ``infrastructure_monitoring``, ``study``; ``.toml`` optional)."""
    stem = name.removesuffix(".toml")
    return folder() / f"{stem}.toml"
