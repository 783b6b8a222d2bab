"""The power-curve figure: a row of panels per scenario, a panel per measure, the Monte-Carlo points at the
simulated N with their band, the target line and a legend naming them."""

import numpy as np
import pandas as pd

from analysis.report.power_figure import pairs_figure, power_figure
from analysis.report.power_results import simulation_document

METRICS = {"power_grid": ["completion_time_normalized", "lambda_min_info_mean"],
           "infrastructure_monitoring": ["completion_time_normalized", "lambda_min_info_mean", "tile_difference"]}


def _doc(target=0.8):
    rng = np.random.default_rng(0)
    rows = [[j, s, m, t, a, b, float(rng.uniform()), 0.1, n] for s, ms in METRICS.items() for m in ms
            for n in (6, 10) for j in range(10) for t, a, b in (("anova", "", ""), ("ttest", "N", "CG-H"))]
    res = pd.DataFrame(rows, columns=["study", "scenario", "metric", "test", "a", "b", "p", "effect", "n"])
    return simulation_document(res, [], sizes=[6, 10], alpha=0.05, target=target, band="beta",
                               source={"pool": {"size": 20, "seed": 1}, "studies": 10, "band": "beta"})


def test_one_row_per_scenario_one_panel_per_measure_with_target_and_legend():
    doc = _doc(target=0.9)
    fig = power_figure(doc)
    rows = fig.subfigs
    assert [r._suptitle.get_text() for r in rows] == ["Scenario #1 — power grid activation",
                                                      "Scenario #2 — infrastructure monitoring"]
    shown = [[ax.get_title() for ax in r.get_axes() if ax.get_visible()] for r in rows]
    assert shown == [["Normalised completion time", r"Mean $\lambda_{\min}(\mathbf{P}^{-1})$"],
                     ["Normalised completion time", r"Mean $\lambda_{\min}(\mathbf{P}^{-1})$", "Tile difference"]]
    ax = rows[0].get_axes()[1]
    assert list(ax.get_xticks()) == [6, 10]
    assert any(list(line.get_ydata()) == [0.9, 0.9] for line in ax.get_lines())  # the target line
    curve = next(e for e in doc["effects"] if (e["scenario"], e["metric"], e["test"]) ==
                 ("power_grid", "lambda_min_info_mean", "anova"))["monte_carlo"]["curve"]
    points = next(line for line in ax.get_lines() if line.get_label() == "rm-ANOVA (simulated studies)")
    assert list(points.get_ydata()) == [p["power"] for p in curve]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["rm-ANOVA (simulated studies)", "95 % Monte-Carlo band (Clopper–Pearson)", "target power 0.9"]
    pair_labels = [t.get_text() for t in pairs_figure(doc).legends[0].get_texts()]
    assert pair_labels == ["N vs CG-H", "target power 0.9"]
