"""Post-session questionnaires from the registry → a tidy ratings table and the preference counts.

Read through :class:`participants.registry.Registry` (``questionnaires()``: the current, not superseded
answers of every participant). Withdrawn participants are left out, as their trials are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from analysis.report.trial_table import condition_order, scenario_order

RATING_COLUMNS = ["participant", "scenario", "condition", "rating", "simulated"]


@dataclass
class Questionnaires:
    """``ratings``: one row per participant × scenario × condition (columns :data:`RATING_COLUMNS`);
    ``preferred``: participant, scenario, condition (one row per answer); ``notes``: what was left out."""

    ratings: pd.DataFrame
    preferred: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    simulated_participants: list[str] = field(default_factory=list)

    def preference_counts(self, conditions: list[str] | None = None) -> dict[str, dict[str, int]]:
        """{scenario: {condition: count}}: every condition listed (0 when nobody preferred it)."""
        levels = set(conditions or []) | set(self.preferred["condition"]) | set(self.ratings["condition"])
        order = condition_order(levels)
        scenarios = scenario_order(set(self.preferred["scenario"]) | set(self.ratings["scenario"]))
        out: dict[str, dict[str, int]] = {}
        for s in scenarios:
            sub = self.preferred[self.preferred["scenario"] == s]["condition"].value_counts()
            out[s] = {c: int(sub.get(c, 0)) for c in order}
        return out


def empty() -> Questionnaires:
    return Questionnaires(
        pd.DataFrame(columns=RATING_COLUMNS),
        pd.DataFrame(columns=["participant", "scenario", "condition", "simulated"]),
    )


def read_questionnaires(data_dir: str | Path) -> Questionnaires:
    """The current questionnaire answers of ``DATA/registry.sqlite`` (empty tables, with a note, when
    there is no registry or it cannot be read)."""
    data_dir = Path(data_dir)
    if not (data_dir / "registry.sqlite").exists():
        q = empty()
        q.notes.append(f"no registry at {data_dir / 'registry.sqlite'}: no questionnaire data")
        return q
    from participants.errors import ParticipantsError
    from participants.registry import Registry

    try:
        reg = Registry(data_dir, read_only=True)
        people = {p.pseudonym: p for p in reg.participants()}
        records = reg.questionnaires()
    except (ParticipantsError, OSError) as exc:
        q = empty()
        q.notes.append(f"questionnaires not read: {exc}")
        return q
    ratings, preferred, notes = [], [], []
    withdrawn = sorted({r.pseudonym for r in records if people.get(r.pseudonym) and people[r.pseudonym].withdrawn})
    if withdrawn:
        notes.append(f"questionnaires of withdrawn participant(s) left out: {', '.join(withdrawn)}")
    simulated = set()
    for rec in records:
        if rec.pseudonym in withdrawn:
            continue
        sim = bool(rec.simulated or (people.get(rec.pseudonym) and people[rec.pseudonym].simulated))
        if sim:
            simulated.add(rec.pseudonym)
        for scenario, per in rec.answers.ratings.items():
            for condition, rating in per.items():
                ratings.append((rec.pseudonym, scenario, condition, float(rating), sim))
        for scenario, condition in rec.answers.preferred.items():
            preferred.append((rec.pseudonym, scenario, condition, sim))
    return Questionnaires(
        pd.DataFrame(ratings, columns=RATING_COLUMNS),
        pd.DataFrame(preferred, columns=["participant", "scenario", "condition", "simulated"]),
        notes,
        sorted(simulated),
    )
