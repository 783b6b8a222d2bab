"""The power curves of a power document (:mod:`analysis.report.power_results`), drawn with matplotlib.

:func:`power_figure`: one row of panels per scenario, one panel per tested measure, power against the
number of participants N: the rm-ANOVA's Monte-Carlo power (points at the simulated N, its 95 %
confidence band shaded), Friedman's (hollow points), the analytic rm-ANOVA curve (dashed: from the pilot's
or the whole pool's effect sizes) and the target power (a grey line, in the legend); a pilot's N is marked.
:func:`pairs_figure`: the same panels for the post hoc pairs (paired t-tests, Bonferroni), one colour per
pair. :func:`save_power_figures` writes both as PNG and SVG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib import rc_context
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from analysis.report import figures
from analysis.report.measures import METRIC_SPECS, scenario_title

_RC = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8.5}
ANOVA_COLOR, FRIEDMAN_COLOR, ANALYTIC_COLOR, TARGET_COLOR = "#0072B2", "#009E73", "#D55E00", "#7a7a7a"
PAIR_COLORS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#000000", "#7a7a7a")
BANDS = {"wilson": "Wilson", "beta": "Clopper–Pearson"}
_FIG_TITLES = {s.name: s.fig_title or s.title for s in METRIC_SPECS}


def _rows(doc: dict) -> list[tuple[str, list[tuple[str, str]]]]:
    """``[(scenario, [(metric, its title), …]), …]`` in the document's order."""
    out: dict[str, dict[str, str]] = {}
    for e in doc["effects"]:
        out.setdefault(e["scenario"], {}).setdefault(e["metric"], _FIG_TITLES.get(e["metric"]) or
                                                     e.get("metric_title") or e["metric"])
    return [(s, list(per.items())) for s, per in out.items()]


def _effect(doc: dict, scenario: str, metric: str, test: str) -> list[dict]:
    return [e for e in doc["effects"] if (e["scenario"], e["metric"], e["test"]) == (scenario, metric, test)]


def _curve(e: dict) -> tuple[list[int], list[float], list[float], list[float]]:
    pts = (e.get("monte_carlo") or {}).get("curve") or []
    return [p["n"] for p in pts], [p["power"] for p in pts], [p["lo"] for p in pts], [p["hi"] for p in pts]


def _analytic(e: dict, top: int) -> tuple[list[int], list[float]]:
    curve = (e.get("analytic") or {}).get("curve") or {}
    pts = sorted((int(n), p) for n, p in curve.items() if p is not None and int(n) <= top)
    return [n for n, _ in pts], [p for _, p in pts]


def _top(doc: dict) -> int:
    return max([*doc["sizes"], int((doc.get("source") or {}).get("n_participants") or 0), 12]) + 2


def _panels(doc: dict, suffix: str = "") -> tuple[Figure, list[tuple[object, str, str]]]:
    """The figure: a row per scenario (its title above the row), a panel per measure, the frame drawn."""
    rows = _rows(doc)
    cols = max([len(m) for _, m in rows] or [1])
    top = _top(doc)
    fig = Figure(figsize=(2.9 * cols, 2.55 * max(1, len(rows)) + 0.45), layout="constrained")
    subs = fig.subfigures(max(1, len(rows)), 1, squeeze=False)[:, 0]
    out = []
    for sub, (scenario, metrics) in zip(subs, rows, strict=False):
        sub.suptitle(scenario_title(scenario) + suffix, fontsize=10, fontweight="bold")
        axes = sub.subplots(1, cols, squeeze=False, sharey=True)[0]
        for i, ax in enumerate(axes):
            if i >= len(metrics):
                ax.set_visible(False)
                continue
            metric, title = metrics[i]
            ax.axhline(doc["target"], color=TARGET_COLOR, lw=0.9, zorder=0)
            ax.set_ylim(0, 1.02)
            sim = sorted({int(n) for n in doc["sizes"]}) if doc["kind"] == "simulation" else []
            ax.set_xlim(*((sim[0] - 1.5, sim[-1] + 1.5) if sim else (2, top + 1)))
            if sim:
                ax.set_xticks(sim)
            ax.set_title(title)
            ax.set_xlabel("participants N")
            if i == 0:
                ax.set_ylabel("power")
            ax.grid(alpha=0.25, lw=0.5)
            out.append((ax, scenario, metric))
    return fig, out


def _legend(fig: Figure, extra: list[tuple[object, str]]) -> None:
    handles: dict[str, object] = {}
    for ax in fig.get_axes():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    for h, lab in extra:
        handles.setdefault(lab, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncols=min(5, len(handles)),
                   frameon=False)


def power_figure(doc: dict) -> Figure:
    """The rm-ANOVA (and Friedman) power per scenario × measure (module docstring)."""
    band = BANDS.get((doc.get("source") or {}).get("band"), "Wilson")
    with rc_context(_RC):
        fig, panels = _panels(doc)
        top = _top(doc)
        has_band = False
        for ax, s, m in panels:
            for e in _effect(doc, s, m, "anova"):
                n, p, lo, hi = _curve(e)
                if n:
                    has_band = True
                    ax.fill_between(n, lo, hi, color=ANOVA_COLOR, alpha=0.18, lw=0)
                    ax.plot(n, p, "o-", color=ANOVA_COLOR, ms=3.5, lw=1.2, label="rm-ANOVA (simulated studies)")
                an, ap = _analytic(e, top)
                if an:
                    label = "rm-ANOVA (analytic, pool's effect)" if doc["kind"] == "simulation" else \
                        "rm-ANOVA (analytic, pilot's effect)"
                    ax.plot(an, ap, "--", color=ANALYTIC_COLOR, lw=1, label=label)
            for e in _effect(doc, s, m, "friedman"):
                n, p, _, _ = _curve(e)
                if n:
                    ax.plot(n, p, "o:", mfc="none", color=FRIEDMAN_COLOR, ms=3.5, lw=0.9,
                            label="Friedman (simulated studies)")
            pilot_n = (doc.get("source") or {}).get("n_participants")
            if doc["kind"] == "pilot" and pilot_n:
                ax.axvline(pilot_n, color="#7a7a7a", lw=0.8, ls=":", label=f"pilot N = {pilot_n}")
        extra = [(Patch(color=ANOVA_COLOR, alpha=0.18, lw=0), f"95 % Monte-Carlo band ({band})")] if has_band else []
        extra.append((Line2D([], [], color=TARGET_COLOR, lw=0.9), f"target power {doc['target']:g}"))
        _legend(fig, extra)
    return fig


def pairs_figure(doc: dict) -> Figure:
    """The post hoc pairs' power per scenario × measure, one colour per pair (Monte-Carlo points with their
    band when simulated, else the analytic curves)."""
    with rc_context(_RC):
        fig, panels = _panels(doc, " — post hoc pairs (paired t-tests, Bonferroni)")
        top = _top(doc)
        for ax, s, m in panels:
            for i, e in enumerate(_effect(doc, s, m, "ttest")):
                color = PAIR_COLORS[i % len(PAIR_COLORS)]
                label = f"{e['a']} vs {e['b']}"
                n, p, lo, hi = _curve(e)
                if n:
                    ax.fill_between(n, lo, hi, color=color, alpha=0.10, lw=0)
                    ax.plot(n, p, "o-", color=color, ms=2.5, lw=0.9, label=label)
                else:
                    an, ap = _analytic(e, top)
                    ax.plot(an, ap, "-", color=color, lw=0.9, label=label)
        _legend(fig, [(Line2D([], [], color=TARGET_COLOR, lw=0.9), f"target power {doc['target']:g}")])
    return fig


def save_power_figures(doc: dict, out_dir: str | Path, stems: Sequence[str] = ("power_curve", "power_pairs")
                       ) -> list[figures.Saved]:
    """Write :func:`power_figure` and :func:`pairs_figure` as ``stem.png`` and ``stem.svg``."""
    out = [figures.save(power_figure(doc), out_dir, stems[0])]
    if any(e["test"] == "ttest" for e in doc["effects"]):
        out.append(figures.save(pairs_figure(doc), out_dir, stems[1]))
    return out
