"""The #2 (monitoring) strategy of a simulated participant, as pure functions of what the screen shows.

The paper's participants "tended to position only a small part of the robot path on areas of interest
(e.g., unvisited tiles)", because of "their difficulty in understanding how the path will change when
moving the centroid" (Cognetti et al. 2020, Sec. VI). The model of that, at every look:

1. the part of the path the person attends to: the stretch the estimated robot will drive next, from
   ``lead`` to ``lead + window`` of the loop ahead of it (:func:`ahead_fraction`; ``window`` is a trait —
   a small part of the loop);
2. the person's prediction of how the path moves when the centroid moves: rigidly, with it (the
   simplest mental model, and wrong where the controller reshapes the loop — which is what the paper's
   participants struggled with);
3. the shift of the centroid, among small ones (:func:`shift_grid`), that puts that stretch over the
   most tiles *not yet shown visited*, less ``shift_cost`` tiles per metre moved (:func:`best_shift`);
4. when no small shift reaches an unvisited tile, drag the attended stretch onto the nearest one
   (:func:`nearest_drag`).

The goal is then the centroid plus that shift, re-aimed at every look on what is seen then (the loop is
not rigid, so a one-shot plan would miss). Nothing here sees the real robot, the condition or λ.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["ahead_fraction", "best_shift", "nearest_drag", "robot_on_path", "shift_grid"]


def shift_grid(radius: float, step: float) -> np.ndarray:
    """The centroid shifts a person considers: a square grid of ``step`` within ``radius`` (S, 2), (0, 0)
    first (so a tie keeps the path where it is)."""
    if not (radius > 0 and step > 0):
        raise ValueError(f"shift grid: expected radius > 0 and step > 0, got {radius!r}, {step!r}")
    n = int(math.floor(radius / step + 1e-9))
    g = step * np.arange(-n, n + 1)
    xx, yy = np.meshgrid(g, g)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= radius + 1e-9]
    order = np.argsort(np.hypot(pts[:, 0], pts[:, 1]), kind="stable")
    return pts[order]


def robot_on_path(path: np.ndarray, est: np.ndarray) -> tuple[int, bool]:
    """Index of the path sample nearest the estimated robot, and whether the samples run the way it heads."""
    m = path.shape[0]
    rx, ry, th = float(est[0]), float(est[1]), float(est[2])
    er = path - (rx, ry)
    i_r = int(np.argmin(er[:, 0] * er[:, 0] + er[:, 1] * er[:, 1]))
    tan = path[(i_r + 1) % m] - path[i_r - 1]
    return i_r, bool(tan[0] * math.cos(th) + tan[1] * math.sin(th) >= 0.0)


def ahead_fraction(path: np.ndarray, est: np.ndarray) -> np.ndarray:
    """For each path sample (M,), the fraction of the loop the estimated robot drives before it, in [0, 1)."""
    m = path.shape[0]
    i_r, forward = robot_on_path(path, est)
    k = np.arange(m)
    return ((k - i_r) % m if forward else (i_r - k) % m) / m


@njit(cache=True)
def _offsets_in_reach(stretch: np.ndarray, tiles: np.ndarray, reach2: float, margin: float):
    """tile − stretch sample (Kn, W) in x and y for the tiles within reach (some sample's squared distance
    ≤ ``reach2``), and each such tile's bounding box of those offsets widened by ``margin`` (Kn, 4)."""
    n_k, n_w = tiles.shape[0], stretch.shape[0]
    rx, ry, box = np.empty((n_k, n_w)), np.empty((n_k, n_w)), np.empty((n_k, 4))
    n = 0
    for k in range(n_k):
        near = False
        for w in range(n_w):
            x, y = tiles[k, 0] - stretch[w, 0], tiles[k, 1] - stretch[w, 1]
            rx[n, w], ry[n, w] = x, y
            near = near or x * x + y * y <= reach2
        if near:
            lo_x, hi_x, lo_y, hi_y = rx[n, 0], rx[n, 0], ry[n, 0], ry[n, 0]
            for w in range(1, n_w):
                lo_x, hi_x = min(lo_x, rx[n, w]), max(hi_x, rx[n, w])
                lo_y, hi_y = min(lo_y, ry[n, w]), max(hi_y, ry[n, w])
            box[n, 0], box[n, 1], box[n, 2], box[n, 3] = lo_x - margin, hi_x + margin, lo_y - margin, hi_y + margin
            n += 1
    return rx[:n], ry[:n], box[:n]


@njit(cache=True)
def _cover_counts(stretch: np.ndarray, tiles: np.ndarray, shifts: np.ndarray, reach2: float, hit_radius: float):
    """For each shift, the tiles in reach with some shifted stretch sample within ``hit_radius``: the squared
    gap (tile − sample) − shift, as :func:`best_shift` defines it, against hit_radius², skipping only the
    (shift, tile) pairs whose offsets' bounding box is farther than hit_radius (+ 1e-9 m) from the shift."""
    rx, ry, box = _offsets_in_reach(stretch, tiles, reach2, hit_radius + 1e-9)
    h2 = hit_radius * hit_radius
    count = np.zeros(shifts.shape[0], np.int64)
    for s in range(shifts.shape[0]):
        px, py = shifts[s, 0], shifts[s, 1]
        for k in range(rx.shape[0]):
            if px < box[k, 0] or px > box[k, 1] or py < box[k, 2] or py > box[k, 3]:
                continue
            hits = 0  # counted over all samples (no early exit), so the loop vectorises
            for w in range(rx.shape[1]):
                gx, gy = rx[k, w] - px, ry[k, w] - py
                hits += gx * gx + gy * gy <= h2
            if hits > 0:
                count[s] += 1
    return count


def best_shift(stretch: np.ndarray, tiles: np.ndarray, shifts: np.ndarray, hit_radius: float,
               shift_cost: float) -> tuple[np.ndarray, int]:
    """The shift (2,) of ``shifts`` that puts the most of ``tiles`` (K, 2) within ``hit_radius`` of the
    rigidly shifted ``stretch`` (W, 2), less ``shift_cost`` per metre of shift, and how many tiles it
    covers (0: none is in reach; the zero shift is returned). The first of equal scores wins.

    A tile is covered by shift s when some sample's gap, (tile − sample) − s, has gx² + gy² ≤ hit_radius².
    Only the tiles within reach (max shift + hit radius of the stretch) are scored, and only the (shift,
    tile) pairs that can be within hit_radius are measured (compiled with numba: it runs at every look).
    """
    if stretch.shape[0] == 0 or tiles.shape[0] == 0:
        return np.zeros(2), 0
    norms = np.hypot(shifts[:, 0], shifts[:, 1])
    reach = float(norms.max()) + hit_radius
    count = _cover_counts(np.ascontiguousarray(stretch, dtype=np.float64),
                          np.ascontiguousarray(tiles, dtype=np.float64),
                          np.ascontiguousarray(shifts, dtype=np.float64), reach * reach, float(hit_radius))
    score = count - shift_cost * norms
    k = int(np.argmax(score))
    if count[k] == 0:
        return np.zeros(2), 0
    return shifts[k].astype(float), int(count[k])


def nearest_drag(stretch: np.ndarray, tiles: np.ndarray) -> np.ndarray:
    """The shift (2,) that moves the stretch sample nearest to any of ``tiles`` onto that tile."""
    d = tiles[:, None, :] - stretch[None, :, :]
    d2 = d[..., 0] ** 2 + d[..., 1] ** 2
    a, b = np.unravel_index(int(np.argmin(d2)), d2.shape)
    return (tiles[a] - stretch[b]).astype(float)
