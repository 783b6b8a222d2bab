"""The player's scene as a short GIF (matplotlib, Agg, Pillow): :func:`render_gif` of :func:`player_data`'s data.

The participant's view (estimated robot, path, switches / tiles shown visited, controlled point, arrow)
and, with ``real``, the true robot and its trail and the tiles it really visited (orange frames);
λ_min(P⁻¹) under the scene with a cursor. Called by :func:`experiment.replay.player.write_gif`.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["render_gif"]

BLUE, ORANGE, GREEN, RED = (0.1, 0.3, 0.9), (0.9, 0.5, 0.0), (0.1, 0.7, 0.2), (0.85, 0.1, 0.1)
SWITCH_COLOURS = {"0": (0.5, 0.5, 0.5), "1": RED, "2": GREEN}
"""A switch as displayed: '0' not yet, '1' the next one, '2' activated."""


def _triangle(x: float, y: float, th: float, size: float = 0.18) -> list[tuple[float, float]]:
    """The robot drawn as a triangle pointing along its heading θ."""
    c, s = math.cos(th), math.sin(th)
    bx, by = x - 0.6 * size * c, y - 0.6 * size * s
    return [(x + size * c, y + size * s), (bx + 0.5 * size * s, by - 0.5 * size * c),
            (bx - 0.5 * size * s, by + 0.5 * size * c)]


def _first_times(n: int, visits: list[list]) -> np.ndarray:
    """Per tile, the time of its first visit (inf: never)."""
    first = np.full(n, np.inf)
    for i, t in visits:
        first[i] = t
    return first


@dataclass
class _Tiles:
    shown: Any  # PatchCollection: grey, red once shown visited
    really: Any  # PatchCollection: orange frames once really visited
    shown_at: np.ndarray
    really_at: np.ndarray

    def update(self, t: float, real: bool) -> None:
        self.shown.set_facecolors([(0.85, 0.1, 0.1, 1.0) if v else (0.8, 0.8, 0.8, 0.6) for v in self.shown_at <= t])
        self.really.set_edgecolors([(0.9, 0.5, 0.0, 1.0 if v and real else 0.0) for v in self.really_at <= t])


def _tiles(ax, tiles: dict) -> _Tiles:
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    tp = np.asarray(tiles["pos"])
    h = tiles["size"] / 2
    shown = PatchCollection([Rectangle((x - h, y - h), 2 * h, 2 * h) for x, y in tp],
                            facecolors=[(0.8, 0.8, 0.8, 0.6)] * len(tp), edgecolors="none", zorder=1)
    ax.add_collection(shown)
    really = PatchCollection([Rectangle((x - 0.7 * h, y - 0.7 * h), 1.4 * h, 1.4 * h) for x, y in tp],
                             facecolors="none", edgecolors=[(0.9, 0.5, 0.0, 0.0)] * len(tp), linewidths=1.2,
                             zorder=2)
    ax.add_collection(really)
    return _Tiles(shown, really, _first_times(len(tp), tiles["est"]), _first_times(len(tp), tiles["real"]))


def _scene_axes(fig, d: dict):
    """The scene's axes: bounds, grid, title, markers."""
    m = d["meta"]
    ax = fig.add_axes((0.08, 0.30, 0.88, 0.64))
    x0, x1, y0, y1 = d["bounds"]
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(f"{m['pseudonym']} · {m['scenario']} · {m['condition']} · seed {m['seed']}", fontsize=9)
    if d["markers"]:
        mk = np.asarray(d["markers"])
        ax.scatter(mk[:, 0], mk[:, 1], s=30, c="k", zorder=3)
    return ax


def _lambda_axes(fig, d: dict):
    """λ_min(P⁻¹) over time with the switch activations and the end; returns the cursor line."""
    fr, m = d["frames"], d["meta"]
    axl = fig.add_axes((0.12, 0.06, 0.84, 0.17))
    axl.plot(fr["t"], fr["lam"], color=BLUE, lw=1)
    for t, kind, _i, _by in d["events"]:
        if kind == "switch_activated":
            axl.axvline(t, color=GREEN, lw=1)
        elif kind in ("operator_ended", "time_limit"):
            axl.axvline(t, color="k", lw=1)
    axl.set_xlim(0, max(m["time_limit"], fr["t"][-1]))
    axl.set_ylabel("λ_min(P⁻¹)", fontsize=8)
    axl.set_xlabel("time [s]", fontsize=8)
    axl.tick_params(labelsize=7)
    return axl


@dataclass
class _Animation:
    """The artists of one GIF and the data they follow; :meth:`draw` moves them to step ``k``."""

    d: dict
    real: bool
    trail_s: float
    tiles: _Tiles | None
    switches: Any
    path_line: Any
    trail: Any
    est_poly: Any
    tru_poly: Any
    usr_pt: Any
    quiver: Any
    clock: Any
    cursor: Any

    def __post_init__(self) -> None:
        fr = self.d["frames"]
        self.T = fr["t"]
        self.est = np.asarray(fr["est"]).reshape(-1, 3)
        self.tru = np.asarray(fr["tru"]).reshape(-1, 3)
        self.usr = np.asarray(fr["usr"]).reshape(-1, 2)
        self.arrow = None if fr["arrow"] is None else np.asarray(fr["arrow"]).reshape(-1, 2)

    def draw(self, k: int) -> None:
        d, t = self.d, self.T[k]
        j = bisect_right(d["path"]["t"], t) - 1
        if j >= 0:
            pts = np.asarray(d["path"]["pts"][j]).reshape(-1, 2)
            pts = np.vstack([pts, pts[:1]])
            self.path_line.set_data(pts[:, 0], pts[:, 1])
        self.est_poly.set_xy(_triangle(*self.est[k]))
        self.usr_pt.set_data([self.usr[k, 0]], [self.usr[k, 1]])
        if self.quiver is not None:
            self.quiver.set_offsets([self.usr[k]])
            self.quiver.set_UVC([self.arrow[k, 0]], [self.arrow[k, 1]])
        if self.real:
            self.tru_poly.set_xy(_triangle(*self.tru[k]))
            k0 = max(0, bisect_right(self.T, t - self.trail_s) - 1)
            self.trail.set_data(self.tru[k0: k + 1, 0], self.tru[k0: k + 1, 1])
        self.tru_poly.set_visible(self.real)
        if self.tiles is not None:
            self.tiles.update(t, self.real)
        if self.switches is not None:
            js = bisect_right(d["switches"]["t"], t) - 1
            if js >= 0:
                self.switches.set_facecolors([SWITCH_COLOURS[c] for c in d["switches"]["state"][js]])
        self.clock.set_text(f"t = {t:.1f} s / {d['meta']['time_limit']:g} s")
        self.cursor.set_xdata([t, t])


def _animation(fig, d: dict, real: bool, trail_s: float) -> _Animation:
    """Build the figure's artists (in drawing order) for :class:`_Animation`."""
    from matplotlib.patches import Polygon

    ax = _scene_axes(fig, d)
    axl = _lambda_axes(fig, d)
    tiles = _tiles(ax, d["tiles"]) if d["tiles"] else None
    switches = None
    if d["switches"]:
        sp = np.asarray(d["switches"]["pos"])
        switches = ax.scatter(sp[:, 0], sp[:, 1], s=120, marker="s", c="grey", zorder=2)
    (path_line,) = ax.plot([], [], color=BLUE, lw=1.5, zorder=4)
    (trail,) = ax.plot([], [], color=ORANGE, lw=1, alpha=0.6, zorder=4)
    est_poly = Polygon(_triangle(0, 0, 0), closed=True, color=BLUE, zorder=6)
    tru_poly = Polygon(_triangle(0, 0, 0), closed=True, color=ORANGE, alpha=0.8, zorder=5)
    ax.add_patch(est_poly)
    ax.add_patch(tru_poly)
    (usr_pt,) = ax.plot([], [], "o", color=GREEN, ms=6, zorder=7)
    quiver = ax.quiver([0], [0], [0], [0], color=GREEN, angles="xy", scale_units="xy", scale=1,
                       width=0.006, zorder=7) if d["frames"]["arrow"] is not None else None
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.text(0.02, 0.015, "blue: estimated robot and path (shown) · green: controlled point"
            + (" · orange: true robot (not shown)" if real else ""), transform=ax.transAxes, fontsize=7)
    cursor = axl.axvline(0, color=RED, lw=1)
    return _Animation(d, real, trail_s, tiles, switches, path_line, trail, est_poly, tru_poly, usr_pt, quiver,
                      clock, cursor)


def render_gif(d: dict, out: Path, *, frames: int, fps: int = 10, real: bool = True, dpi: int = 72,
               trail_s: float = 30.0) -> Path:
    """Write ``frames`` frames, evenly spaced over the trial's steps, of the player data ``d`` to ``out``.

    ``d`` must hold at least one step. An unwritable ``out`` raises OSError.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.animation import PillowWriter

    picks = np.unique(np.linspace(0, len(d["frames"]["t"]) - 1, frames).round().astype(int))
    fig = plt.figure(figsize=(6, 7.4), dpi=dpi)
    try:
        anim = _animation(fig, d, real, trail_s)
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, str(out), dpi):
            for k in picks:
                anim.draw(int(k))
                writer.grab_frame()
    finally:
        plt.close(fig)
    return out
