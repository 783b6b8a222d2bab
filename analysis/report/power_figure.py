"""The power curves of a power document (:mod:`analysis.report.power_results`), drawn with matplotlib.

:func:`power_figure`: one panel per scenario × metric, power against the number of participants N: the
rm-ANOVA's Monte-Carlo power (points, its confidence band shaded), Friedman's (hollow points), the
analytic rm-ANOVA curve (dashed: from the pilot's or the whole pool's effect sizes) and the target power
(a grey line); a pilot's N is marked. :func:`pairs_figure`: the same panels for the post hoc pairs
(paired t-tests, Bonferroni), one colour per pair. :func:`save_power_figures` writes both as PNG and SVG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib import rc_context
from matplotlib.figure import Figure

from analysis.report import figures
from analysis.report.measures import scenario_title

_RC = {"font.size": 8}
PAIR_COLORS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#000000", "#7a7a7a")


def _panels(doc: dict) -> list[tuple[str, str, str]]:
    seen: dict[tuple[str, str], str] = {}
    for e in doc["effects"]:
        seen.setdefault((e["scenario"], e["metric"]), e.get("metric_title") or e["metric"])
    return [(s, m, t) for (s, m), t in seen.items()]


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 4)
    return max(1, -(-n // cols)), max(1, cols)


def _effect(doc: dict, scenario: str, metric: str, test: str) -> list[dict]:
    return [e for e in doc["effects"] if (e["scenario"], e["metric"], e["test"]) == (scenario, metric, test)]


def _curve(e: dict) -> tuple[list[int], list[float], list[float], list[float]]:
    pts = (e.get("monte_carlo") or {}).get("curve") or []
    return [p["n"] for p in pts], [p["power"] for p in pts], [p["lo"] for p in pts], [p["hi"] for p in pts]


def _analytic(e: dict, top: int) -> tuple[list[int], list[float]]:
    curve = (e.get("analytic") or {}).get("curve") or {}
    pts = sorted((int(n), p) for n, p in curve.items() if p is not None and int(n) <= top)
    return [n for n, _ in pts], [p for _, p in pts]


def _frame(ax, doc: dict, title: str, top: int) -> None:
    ax.axhline(doc["target"], color="#999999", lw=0.8, zorder=0)
    ax.set_ylim(0, 1.02)
    ax.set_xlim(2, top + 1)
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("participants N")
    ax.set_ylabel("power")
    ax.grid(alpha=0.25, lw=0.5)


def _top(doc: dict) -> int:
    return max([*doc["sizes"], int((doc.get("source") or {}).get("n_participants") or 0), 12]) + 2


def power_figure(doc: dict) -> Figure:
    """The rm-ANOVA (and Friedman) power per scenario × metric (module docstring)."""
    panels = _panels(doc)
    rows, cols = _grid(len(panels))
    top = _top(doc)
    with rc_context(_RC):
        fig = Figure(figsize=(3.1 * cols, 2.5 * rows), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False)
        for ax, (s, m, title) in zip(axes.flat, panels, strict=False):
            _frame(ax, doc, f"{scenario_title(s)}\n{title}", top)
            for e in _effect(doc, s, m, "anova"):
                n, p, lo, hi = _curve(e)
                if n:
                    ax.fill_between(n, lo, hi, color="#0072B2", alpha=0.18, lw=0)
                    ax.plot(n, p, "o-", color="#0072B2", ms=3, lw=1, label="rm-ANOVA (simulated)")
                an, ap = _analytic(e, top)
                if an:
                    label = "rm-ANOVA (analytic, pool)" if doc["kind"] == "simulation" else "rm-ANOVA (analytic)"
                    ax.plot(an, ap, "--", color="#D55E00", lw=1, label=label)
            for e in _effect(doc, s, m, "friedman"):
                n, p, _, _ = _curve(e)
                if n:
                    ax.plot(n, p, "o:", mfc="none", color="#009E73", ms=3, lw=0.8, label="Friedman (simulated)")
            pilot_n = (doc.get("source") or {}).get("n_participants")
            if doc["kind"] == "pilot" and pilot_n:
                ax.axvline(pilot_n, color="#7a7a7a", lw=0.8, ls=":", label=f"pilot N = {pilot_n}")
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        _legend(fig, axes)
    return fig


def pairs_figure(doc: dict) -> Figure:
    """The post hoc pairs' power per scenario × metric, one colour per pair (Monte-Carlo points with their
    band when simulated, else the analytic curves)."""
    panels = _panels(doc)
    rows, cols = _grid(len(panels))
    top = _top(doc)
    with rc_context(_RC):
        fig = Figure(figsize=(3.1 * cols, 2.5 * rows), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False)
        for ax, (s, m, title) in zip(axes.flat, panels, strict=False):
            _frame(ax, doc, f"{scenario_title(s)}\n{title} — post hoc pairs", top)
            for i, e in enumerate(_effect(doc, s, m, "ttest")):
                color = PAIR_COLORS[i % len(PAIR_COLORS)]
                label = f"{e['a']}–{e['b']}"
                n, p, lo, hi = _curve(e)
                if n:
                    ax.fill_between(n, lo, hi, color=color, alpha=0.10, lw=0)
                    ax.plot(n, p, "o-", color=color, ms=2.5, lw=0.9, label=label)
                else:
                    an, ap = _analytic(e, top)
                    ax.plot(an, ap, "-", color=color, lw=0.9, label=label)
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        axes.flat[0].legend(fontsize=6, loc="lower right", frameon=False)
    return fig


def _legend(fig: Figure, axes) -> None:
    handles, labels = {}, []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    if labels:
        fig.legend([handles[lab] for lab in labels], labels, loc="outside lower center", ncols=min(4, len(labels)),
                   frameon=False, fontsize=7)


def save_power_figures(doc: dict, out_dir: str | Path, stems: Sequence[str] = ("power_curve", "power_pairs")
                       ) -> list[figures.Saved]:
    """Write :func:`power_figure` and :func:`pairs_figure` as ``stem.png`` and ``stem.svg``."""
    out = [figures.save(power_figure(doc), out_dir, stems[0])]
    if any(e["test"] == "ttest" for e in doc["effects"]):
        out.append(figures.save(pairs_figure(doc), out_dir, stems[1]))
    return out
