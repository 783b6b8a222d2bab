"""What the study report measures and what it calls things: the tested metrics of the paper's Section V
(:data:`METRIC_SPECS`), the descriptive secondary measures (:data:`SECONDARY`), the scenario titles, and
the design every test uses (condition within participants, α = :data:`ALPHA`)."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from experiment.log.metrics import scenario_kind

SIMULATED_NOTICE = "SIMULATED PARTICIPANTS — pilot data, not a study result"
WITHIN, SUBJECT = "condition", "participant"
ALPHA = 0.05

SCENARIO_TITLES = {
    "power_grid": "Scenario #1 — power grid activation",
    "infrastructure_monitoring": "Scenario #2 — infrastructure monitoring",
    "monitoring": "Scenario #2 — infrastructure monitoring",
}


@dataclass(frozen=True)
class MetricSpec:
    """A tested metric: its column, the transform applied before the tests, its words."""

    name: str
    transform: str
    title: str
    ylabel: str
    source: str = "trials"  # or "questionnaire"
    fig_title: str = ""  # matplotlib text (mathtext) when it differs from the title
    only: str | None = None  # scenario kind it applies to
    caveat: str = ""  # a sentence a reader needs beside the result


METRIC_SPECS: tuple[MetricSpec, ...] = (
    MetricSpec("completion_time_normalized", "arcsine", "Normalised completion time", "completion time ÷ time limit"),
    MetricSpec(
        "lambda_min_info_mean",
        "none",
        "Mean λ_min(P⁻¹)",
        r"mean $\lambda_{\min}(\mathbf{P}^{-1})$",
        fig_title=r"Mean $\lambda_{\min}(\mathbf{P}^{-1})$",
        caveat="λ_min(P⁻¹) is the filter's own belief and mixes m⁻² with rad⁻²: an overconfident filter (mean NEES "
               "well above 3) reports high information with a large true error, so read it beside the position-only "
               "λ_min, the mean NEES and the true estimation error in the table of secondary measures.",
    ),
    MetricSpec("tile_difference", "none", "Tile difference", "tiles: estimated − real", only="monitoring"),
    MetricSpec("perceived_effectiveness", "sqrt", "Perceived effectiveness", "rating (0–10)", source="questionnaire"),
)
SECONDARY = (
    ("completion_time_s", "completion time (s)"),
    ("estimation_error_mean_m", "mean estimation error (m)"),
    ("path_length_m", "path length (m)"),
    ("operator_effort", "operator effort ∫‖u_h‖dt (m)"),
    ("lambda_min_position_info_mean", "mean λ_min, position only (m⁻²)"),
    ("nees_mean", "mean NEES (3 for a consistent filter)"),
    ("nees_median", "median NEES"),
    ("heading_error_mean_rad", "mean heading error (rad)"),
    ("cap_higher_task_fraction", "share of steps a higher task gave way to the speed cap"),
    ("switches_activated", "switches activated"),
    ("tiles_real", "tiles visited, real robot"),
    ("tiles_estimated", "tiles visited, estimated robot"),
)


def scenario_title(s: str) -> str:
    return SCENARIO_TITLES.get(s, f"Scenario {s}")


def metric_title(name: str) -> str:
    """The title of a tested metric (its column name when it is not one of :data:`METRIC_SPECS`)."""
    return next((spec.title for spec in METRIC_SPECS if spec.name == name), name)


def metric_specs(scenario: str, trials: pd.DataFrame) -> list[MetricSpec]:
    """The metrics reported for a scenario: tile difference for #2 only (or for an unknown scenario
    that has tile counts)."""
    kind = scenario_kind(scenario)
    out = []
    for spec in METRIC_SPECS:
        if spec.only == "monitoring" and kind != "monitoring":
            sub = trials[trials["scenario"] == scenario]
            if kind == "power_grid" or sub[spec.name].isna().all():
                continue
        out.append(spec)
    return out
