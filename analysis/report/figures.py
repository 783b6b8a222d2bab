"""The report's figures, after the paper (Sec. V), drawn with matplotlib's object API (Agg; no display).

* :func:`metric_figure` — mean and 95 % CI per condition, the participants' values behind, and the
  significant Bonferroni-adjusted pairs as brackets with their p values (Figs. 6 and 8);
* :func:`lambda_figure` — λ_min(P⁻¹) over time of one participant in the four conditions (Fig. 7);
* :func:`tiles_figure` — the tiles visited by the real and by the estimated robot of one participant in
  scenario #2, per condition, with both trajectories (Fig. 5);
* :func:`preferences_figure` — how many participants preferred each condition, per scenario.

Conditions are always in the order N, CG-N, CG-V, CG-H and always in the same colours
(:data:`CONDITION_COLORS`, Okabe–Ito palette: readable in grey and by colour-blind readers).
:func:`save` writes a figure as PNG and SVG (no timestamp in the SVG, so re-runs give the same file).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import rc_context
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from scipy import stats

from analysis.report.trial_table import TrialSeries, condition_order
from analysis.stats import apa

CONDITION_COLORS: dict[str, str] = {"N": "#7a7a7a", "CG-N": "#0072B2", "CG-V": "#E69F00", "CG-H": "#009E73"}
_EXTRA_COLORS = ("#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000")
TILE_COLORS = {
    "both": "#4a4a4a",
    "real": "#56B4E9",
    "estimated": "#D55E00",
    "neither": "#eeeeee",
}
TILE_LABELS = {
    "both": "visited by both",
    "real": "real robot only",
    "estimated": "estimated robot only (shown as done)",
    "neither": "not visited",
}
ESTIMATE_COLOR = "#C0392B"
DPI = 150
_RC = {"font.size": 9}


def color_of(condition: str, order: Sequence[str] = ()) -> str:
    if condition in CONDITION_COLORS:
        return CONDITION_COLORS[condition]
    extra = [c for c in order if c not in CONDITION_COLORS]
    i = extra.index(condition) if condition in extra else abs(hash(condition))
    return _EXTRA_COLORS[i % len(_EXTRA_COLORS)]


@dataclass(frozen=True)
class Saved:
    """A figure written as PNG and SVG; ``png_data`` is the PNG file's content (for embedding)."""

    png: Path
    svg: Path
    png_data: bytes


def save(fig: Figure, out_dir: str | Path, stem: str) -> Saved:
    """Write ``stem.png`` (150 dpi) and ``stem.svg`` into ``out_dir`` (the PNG is rendered once).

    The layout computed for the PNG is kept for the SVG (the figure's layout engine is then "none"),
    so both files show the same arrangement and the layout is not solved twice.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png, svg = out_dir / f"{stem}.png", out_dir / f"{stem}.svg"
    data = png_bytes(fig)
    png.write_bytes(data)
    fig.set_layout_engine("none")
    with rc_context({"svg.hashsalt": stem}):  # the SVG's element ids from the name, not a random salt
        fig.savefig(svg, metadata={"Date": None, "Creator": None})
    return Saved(png, svg, data)


def png_bytes(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _p_text(p: float) -> str:
    return "p < .001" if p < 0.001 else f"p = {apa.fmt_unit(p, 3)}"


def _descriptives(values: pd.DataFrame, levels: Sequence[str]) -> list[dict]:
    """Mean and 95 % t-interval per level of a wide table (complete rows)."""
    out = []
    for lvl in levels:
        x = values[lvl].to_numpy(dtype=float)
        n = x.size
        mean = float(x.mean()) if n else math.nan
        half = float(stats.t.ppf(0.975, n - 1)) * float(x.std(ddof=1)) / math.sqrt(n) if n > 1 else math.nan
        out.append({"level": lvl, "n": n, "mean": mean, "ci95": [mean - half, mean + half]})
    return out


def metric_figure(
    data: pd.DataFrame,
    *,
    dv: str,
    title: str,
    ylabel: str,
    report: Mapping | None = None,
    alpha: float = 0.05,
    within: str = "condition",
    subject: str = "participant",
) -> Figure:
    """Mean ± 95 % CI per condition of ``dv`` (tidy ``data``), complete participants only.

    With ``report`` (a :func:`analysis.stats.summary.report_dict` of the same data) its descriptives are
    drawn and its post hoc pairs with Bonferroni p < ``alpha`` get a bracket and the p value; without
    (e.g. the ANOVA was undefined) the means and intervals are computed here.
    """
    wide = data.pivot_table(index=subject, columns=within, values=dv, aggfunc="first")
    levels = list(report["levels"]) if report and "levels" in report else condition_order(wide.columns)
    wide = wide.reindex(columns=levels).dropna()
    desc = report["descriptives"] if report and "descriptives" in report else _descriptives(wide, levels)
    fig = Figure(figsize=(4.2, 3.4), layout="constrained")
    ax = fig.add_subplot()
    ax.tick_params(labelsize=9)
    xs = np.arange(len(levels))
    _draw_values(ax, xs, wide, levels)
    _draw_means(ax, xs, desc, levels)
    ax.set_xticks(xs, levels)
    ax.set_xlim(-0.5, len(levels) - 0.5)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", color="#dddddd", lw=0.6)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    _draw_brackets(ax, xs, wide, desc, levels, _significant_pairs(report, levels, alpha))
    return fig


def _draw_values(ax, xs: np.ndarray, wide: pd.DataFrame, levels: Sequence[str]) -> None:
    """The participants' values, faint and jittered to the right of each condition's mean."""
    rng = np.random.default_rng(0)
    for i, lvl in enumerate(levels):
        vals = wide[lvl].to_numpy(dtype=float)
        jitter = rng.uniform(-0.12, 0.12, vals.size)
        ax.scatter(xs[i] + 0.22 + jitter * 0.5, vals, s=10, color=color_of(lvl, levels), alpha=0.35, lw=0, zorder=2)


def _draw_means(ax, xs: np.ndarray, desc: Sequence[Mapping], levels: Sequence[str]) -> None:
    """Each condition's mean and its 95 % interval."""
    for i, d in enumerate(desc):
        lo, hi = d["ci95"]
        mean = d["mean"]
        if mean is None:
            continue
        c = color_of(d["level"], levels)
        if lo is not None and hi is not None and np.isfinite([lo, hi]).all():
            ax.errorbar(xs[i], mean, yerr=[[mean - lo], [hi - mean]], fmt="none", ecolor=c, elinewidth=1.6, capsize=5)
        ax.plot(xs[i], mean, "o", color=c, ms=7, zorder=3)


def _significant_pairs(report: Mapping | None, levels: Sequence[str], alpha: float) -> list[tuple]:
    """(span, i, j, p) of the post hoc pairs with Bonferroni p < alpha, shortest spans first."""
    pairs = []
    for r in (report or {}).get("posthoc", []):
        p = r.get("p_bonf")
        if p is not None and p < alpha and r["a"] in levels and r["b"] in levels:
            i, j = sorted((levels.index(r["a"]), levels.index(r["b"])))
            pairs.append((j - i, i, j, p))
    return sorted(pairs)


def _draw_brackets(ax, xs, wide: pd.DataFrame, desc: Sequence[Mapping], levels: Sequence[str], pairs) -> None:
    """A bracket with its p value above the data for each significant pair, shortest spans lowest."""
    tops = [max((v for v in (d["ci95"][1], d["mean"]) if v is not None), default=np.nan) for d in desc]
    data_top = np.nanmax(np.r_[wide.to_numpy(dtype=float).ravel(), tops]) if wide.size else np.nanmax(tops)
    data_bot = np.nanmin(np.r_[wide.to_numpy(dtype=float).ravel(), [d["ci95"][0] or np.nan for d in desc]])
    span = (data_top - data_bot) if np.isfinite(data_top - data_bot) and data_top > data_bot else 1.0
    step = 0.11 * span
    level_top = [data_top] * len(levels)
    for _, i, j, p in pairs:
        y = max(level_top[i : j + 1]) + step * 0.6
        h = step * 0.25
        ax.plot([xs[i], xs[i], xs[j], xs[j]], [y, y + h, y + h, y], color="#333333", lw=0.9)
        ax.text((xs[i] + xs[j]) / 2, y + h, _p_text(p), ha="center", va="bottom", fontsize=7.5)
        for k in range(i, j + 1):
            level_top[k] = y + h + step * 0.55
    if pairs:
        # the brackets sit above the data: no ticks, grid or axis line up there (a 0–10 scale stays 0–10)
        bottom = ax.get_ylim()[0]
        ticks = [t for t in ax.get_yticks() if bottom <= t <= data_top + 1e-9 * span]
        ax.set_ylim(bottom, max(level_top) + step * 0.1)
        ax.set_yticks(ticks)
        axis_top = max(ticks[-1] if ticks else data_top, data_top)
        ax.spines["left"].set_bounds(bottom, axis_top)
        top = ax.get_ylim()[1]
        ax.yaxis.label.set_y(0.5 * (axis_top - bottom) / (top - bottom))  # centred on the data part


def moving_mean(t: np.ndarray, x: np.ndarray, window_s: float) -> np.ndarray:
    """Centred moving mean of ``x`` over ``window_s`` seconds (shorter at the ends)."""
    if x.size < 3:
        return x.astype(float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    w = max(1, int(round(window_s / dt)) if dt > 0 else 1)
    c = np.concatenate([[0.0], np.cumsum(x, dtype=float)])
    i = np.arange(x.size)
    lo = np.clip(i - w // 2, 0, x.size)
    hi = np.clip(i + w - w // 2, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


#: Trials longer than this are drawn per step (thin) plus a moving mean of SMOOTH_S (thick).
SMOOTH_FROM_S = 60.0
SMOOTH_S = 5.0


def lambda_figure(series: Mapping[str, TrialSeries], *, title: str) -> Figure:
    """λ_min(P⁻¹) over time, one line per condition (``series``: condition → that trial's series).

    Long trials (over :data:`SMOOTH_FROM_S`) oscillate with every loop of the path, and four such bands
    hide each other: then each step is drawn thin and a :data:`SMOOTH_S`-s moving mean on top.
    """
    order = condition_order(series)
    fig = Figure(figsize=(6.4, 3.2), layout="constrained")
    ax = fig.add_subplot()
    longest = max((float(series[c].t_s[-1]) for c in order if series[c].t_s.size), default=0.0)
    smooth = longest > SMOOTH_FROM_S
    for c in order:
        s = series[c]
        col = color_of(c, order)
        if smooth:
            ax.plot(s.t_s, s.lambda_min_info, color=col, lw=0.5, alpha=0.3)
            ax.plot(s.t_s, moving_mean(s.t_s, s.lambda_min_info, SMOOTH_S), color=col, lw=1.8, label=c)
        else:
            ax.plot(s.t_s, s.lambda_min_info, color=col, lw=1.3, label=c)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(r"$\lambda_{\min}(\mathbf{P}^{-1})$")
    values = np.concatenate([series[c].lambda_min_info for c in order]) if order else np.zeros(0)
    values = values[np.isfinite(values) & (values > 0)]
    if values.size and values.max() / values.min() > 100:  # the information grows by orders of magnitude
        ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.grid(color="#e5e5e5", lw=0.6)
    ax.set_axisbelow(True)
    ax.set_xlim(left=0)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    legend_title = f"condition\n(thin: each step,\nthick: {SMOOTH_S:g}-s mean)" if smooth else "condition"
    ax.legend(
        title=legend_title, fontsize=8, title_fontsize=8, frameon=False, loc="center left", bbox_to_anchor=(1, 0.5)
    )
    return fig


def tile_states(series: TrialSeries, n_tiles: int) -> np.ndarray:
    """Per tile: "both", "real", "estimated" or "neither" (indices of the ``tile_visited`` events)."""
    ev = series.events
    real = np.zeros(n_tiles, bool)
    est = np.zeros(n_tiles, bool)
    for who, arr in (("real", real), ("estimated", est)):
        idx = ev.index[ev.mask("tile_visited", who)]
        idx = idx[(idx >= 0) & (idx < n_tiles)]
        arr[idx] = True
    out = np.full(n_tiles, "neither", dtype=object)
    out[real & est] = "both"
    out[real & ~est] = "real"
    out[est & ~real] = "estimated"
    return out


def tile_centres_of(series: Mapping[str, TrialSeries]) -> tuple[np.ndarray | None, str]:
    """The tile centres of the protocol in the logs (:func:`experiment.log.metrics.protocol_layout`, the
    geometry the trials ran with) and their source: ``"protocol_toml"``, or ``"none"`` when no log has them
    (the figure then draws the visit positions)."""
    for s in series.values():
        if s.layout.tiles is not None:
            return s.layout.tiles, "protocol_toml"
    return None, "none"


def tiles_figure(series: Mapping[str, TrialSeries], *, title: str) -> tuple[Figure, str]:
    """Fig. 5: per condition (columns), the tile grid coloured by who visited each tile (top row) and the
    real and estimated trajectories over the grid (bottom row; separate, since a robot that loops for
    minutes covers the tiles with its path).

    Returns the figure and where the tile centres came from.
    """
    order = condition_order(series)
    centres, source = tile_centres_of(series)
    ncols = max(1, len(order))
    fig = Figure(figsize=(2.45 * ncols + 0.3, 5.6), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False, sharex=True, sharey=True)
    pitch = _pitch(centres)
    for k, c in enumerate(order):
        _tile_column(axes[0][k], axes[1][k], series[c], centres, 0.88 * pitch)
        for ax in (axes[0][k], axes[1][k]):
            for spine in ax.spines.values():
                spine.set_edgecolor(color_of(c, order))
                spine.set_linewidth(2.0)
        axes[0][k].set_title(f"{c}\n{_visit_counts(series[c])}", fontsize=8.5)
    pts = [p for s in series.values() for p in (s.truth_xy, s.estimate_xy) if len(p)]
    if centres is not None:
        pts.append(centres)
    allp = np.concatenate(pts) if pts else np.zeros((1, 2))
    lo, hi = allp.min(axis=0) - pitch * 0.6, allp.max(axis=0) + pitch * 0.6
    axes[0][0].set_xlim(lo[0], hi[0])
    axes[0][0].set_ylim(lo[1], hi[1])
    axes[0][0].set_ylabel("tiles\ny (m)", fontsize=7.5)
    axes[1][0].set_ylabel("trajectories\ny (m)", fontsize=7.5)
    fig.legend(handles=_tiles_legend(), loc="outside lower center", ncols=3, fontsize=7.5, frameon=False)
    fig.suptitle(title, fontsize=10)
    return fig, source


def _pitch(centres: np.ndarray | None) -> float:
    """The smallest distance between two tile centres (0.5 m when unknown)."""
    if centres is None or len(centres) < 2:
        return 0.5
    d = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return float(np.min(d))


def _squares(ax, centres: np.ndarray, size: float, facecolors, edgecolors) -> None:
    squares = [Rectangle((x - size / 2, y - size / 2), size, size) for x, y in centres]
    ax.add_collection(PatchCollection(squares, facecolors=facecolors, edgecolors=edgecolors, linewidths=0.4, zorder=1))


def _tile_column(top, bottom, s: TrialSeries, centres: np.ndarray | None, size: float) -> None:
    """One condition: the tiles by who visited them (top) and both trajectories over the grid (bottom)."""
    if centres is not None:
        states = tile_states(s, len(centres))
        edges = ["#c8c8c8" if st == "neither" else "none" for st in states]
        _squares(top, centres, size, [TILE_COLORS[st] for st in states], edges)
        _squares(bottom, centres, size, "none", "#d0d0d0")
    else:  # no grid known: the visit positions themselves
        for who, marker in (("real", "s"), ("estimated", "x")):
            m = s.events.mask("tile_visited", who)
            top.scatter(s.events.x[m], s.events.y[m], marker=marker, s=12, color=TILE_COLORS[who], zorder=2)
    bottom.plot(*s.truth_xy.T, color="black", lw=0.5, alpha=0.7, zorder=3)
    bottom.plot(*s.estimate_xy.T, color=ESTIMATE_COLOR, lw=0.5, alpha=0.7, zorder=3)
    for ax in (top, bottom):
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    bottom.set_xlabel("x (m)", fontsize=7.5)


def _visit_counts(s: TrialSeries) -> str:
    ev = s.events
    n_real = np.unique(ev.index[ev.mask("tile_visited", "real")]).size
    n_est = np.unique(ev.index[ev.mask("tile_visited", "estimated")]).size
    return f"real {n_real}, estimated {n_est} (Δ = {n_est - n_real:+d})"


def _tiles_legend() -> list:
    handles = [Patch(facecolor=TILE_COLORS[k], edgecolor="#c8c8c8", label=TILE_LABELS[k]) for k in TILE_COLORS]
    return handles + [
        Line2D([], [], color="black", lw=1.2, label="real trajectory"),
        Line2D([], [], color=ESTIMATE_COLOR, lw=1.2, label="estimated trajectory (what the participant saw)"),
    ]


def preferences_figure(counts: Mapping[str, Mapping[str, int]], titles: Mapping[str, str] | None = None) -> Figure:
    """Bars: participants who preferred each condition, one panel per scenario."""
    scenarios = list(counts)
    fig = Figure(figsize=(3.3 * max(1, len(scenarios)) + 0.2, 3.0), layout="constrained")
    axes = fig.subplots(1, max(1, len(scenarios)), squeeze=False)[0]
    top = max((v for per in counts.values() for v in per.values()), default=0)
    for ax, s in zip(axes, scenarios, strict=False):
        order = condition_order(counts[s])
        vals = [counts[s][c] for c in order]
        bars = ax.bar(order, vals, color=[color_of(c, order) for c in order], width=0.65)
        ax.bar_label(bars, fontsize=8, padding=2)
        ax.set_ylim(0, max(1, top) * 1.18 + 0.2)
        ax.yaxis.get_major_locator().set_params(integer=True)
        ax.set_title((titles or {}).get(s, s), fontsize=10)
        ax.set_ylabel("participants preferring it")
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    return fig
