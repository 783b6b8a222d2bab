"""``navstudy validate``: simulated populations against the paper's seven tests (Cognetti et al. 2020, Sec. V).

For each population seed: ``--participants`` simulated participants (SIM0001, …; each person's operator
parameters from :func:`experiment.app.demo.person_seed`, their rating attitudes from
:func:`experiment.operators.ratings.rater_seed` of it) run the four conditions of both scenarios with the
shipped protocols, metrics only (no trial files; each trial's seed is
:func:`participants.counterbalance.trial_seed` of attempt 1, the operator's its ``^ 0x5EED``, as the demo
and the power pool do). Each person then rates every condition from their own experience of it
(:func:`experiment.operators.ratings.rate_session`). Every test of the report runs on each seed's data
(:func:`analysis.report.results.analyse_metric`), and :func:`analysis.report.paper.compare` puts the
report's ANOVA beside the paper's published result.

Written to ``--out`` (default ``./validation``): ``validation.md`` (the table: for each of the seven tests
the paper's result and, per seed, this simulation's F, p, direction and verdict; then the condition means
behind it), ``validation.json`` (the same, and every test's report), ``trials.csv`` and ``ratings.csv``
(every seed). Trials run on :class:`experiment.app.engine.Engine` and are cached by content, so a second
run with the same code reads them back.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from experiment.errors import UserError

if TYPE_CHECKING:
    import pandas as pd

CONDITIONS = ("N", "CG-N", "CG-V", "CG-H")
SCENARIOS = ("power_grid", "infrastructure_monitoring")
SUBJECT, WITHIN = "participant", "condition"
TITLES = {
    "1-time": "#1 completion time", "1-lambda": "#1 λ_min(P⁻¹)", "1-rating": "#1 perceived effectiveness",
    "2-time": "#2 completion time", "2-lambda": "#2 λ_min(P⁻¹)", "2-tiles": "#2 tile difference",
    "2-rating": "#2 perceived effectiveness",
}
CONTEXT = {  # condition means shown under the table: (scenario, column, label)
    "power_grid": (("completion_time_normalized", "completion time ÷ limit"),
                   ("completed", "trials finished"),
                   ("failed_passes", "failed passes (seen)"),
                   ("estimated_passes_without_activation", "passes without activation (scenario's count)"),
                   ("estimation_error_mean_m", "estimation error (m)"),
                   ("lambda_min_info_mean", "λ_min(P⁻¹)"),
                   ("rating", "rating")),
    "infrastructure_monitoring": (("completion_time_normalized", "completion time ÷ limit"),
                                  ("completed", "ended by the participant"),
                                  ("tiles_estimated", "tiles shown visited"),
                                  ("tiles_real", "tiles visited by the real robot"),
                                  ("tile_difference", "tile difference"),
                                  ("estimation_error_mean_m", "estimation error (m)"),
                                  ("lambda_min_info_mean", "λ_min(P⁻¹)"),
                                  ("rating", "rating")),
}




def population_tasks(seed: int, n: int, protocols: dict[str, str], build: str,
                     overrides: dict[str, Any] | None = None) -> list[tuple[str, str, str, Any]]:
    """``(pseudonym, scenario, condition, task)`` for every trial of one population (``overrides`` fix operator
    parameters for everyone, e.g. for a sensitivity run; the other draws do not change)."""
    from experiment.app.demo import person_seed
    from experiment.app.pool import ExperiencedTrial
    from experiment.operators.population import sample_operator_params
    from participants.counterbalance import trial_seed

    out = []
    for i in range(1, n + 1):
        who = f"SIM{i:04d}"
        params = sample_operator_params(person_seed(seed, who), **(overrides or {}))
        for scenario, text in protocols.items():
            for condition in CONDITIONS:
                s = trial_seed(seed, who, scenario, condition, 1)
                out.append((who, scenario, condition, ExperiencedTrial(text, condition, s, params, s ^ 0x5EED, build)))
    return out


def population_tables(seed: int, tasks: list, results: list[dict],
                      rater_overrides: dict[str, float] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The trials (outcome + experience) and the ratings of one population (``rater_overrides`` fix attitudes)."""
    import pandas as pd

    from experiment.app.demo import person_seed
    from experiment.operators.experience import Experience
    from experiment.operators.ratings import rate_session, rater_seed, sample_rater_params
    from participants.counterbalance import derive_seed

    rows, lived = [], {}
    for (who, scenario, condition, _), res in zip(tasks, results, strict=True):
        e = Experience.from_dict(res["experience"])
        rows.append({**res["outcome"], SUBJECT: who, "scenario": scenario, WITHIN: condition, "simulated": True,
                     "failed_passes": e.failed_passes, "shown_done": e.shown_done, "finished": e.finished})
        lived.setdefault(who, {}).setdefault(scenario, {})[condition] = e
    ratings = []
    for who, per in lived.items():
        rater = sample_rater_params(rater_seed(person_seed(seed, who)), **(rater_overrides or {}))
        answers, preferred = rate_session(per, rater, np.random.default_rng(derive_seed("ratings", seed, who)))
        for scenario, by_condition in answers.items():
            ratings += [{SUBJECT: who, "scenario": scenario, WITHIN: c, "rating": int(v),
                         "preferred": int(preferred[scenario] == c)} for c, v in by_condition.items()]
    return pd.DataFrame(rows), pd.DataFrame(ratings)


def population_results(trials: pd.DataFrame, ratings: pd.DataFrame) -> dict[str, dict[str, dict]]:
    """``{scenario: {metric: report_dict}}``: every test of the report on one population."""
    from analysis.report.measures import metric_specs
    from analysis.report.results import analyse_metric, metric_data
    from experiment.app.studies import questionnaires_of

    q = questionnaires_of(ratings[[SUBJECT, "scenario", WITHIN, "rating"]])
    out: dict[str, dict[str, dict]] = {}
    for scenario in SCENARIOS:
        out[scenario] = {spec.name: analyse_metric(spec, metric_data(spec, scenario, trials, q))
                         for spec in metric_specs(scenario, trials)}
    return out


def run_validation(engine: Any, seeds: list[int], n: int, log=print, *, operator: dict[str, Any] | None = None,
                   rater: dict[str, float] | None = None) -> dict:
    """Every population: its trials (engine, cached), ratings, tests and the comparison with the paper.
    ``operator`` / ``rater``: parameters fixed for everyone (sensitivity runs)."""
    from analysis.report.paper import compare
    from experiment import build_id
    from experiment.app.engine import Job
    from experiment.app.pool import EXPERIENCED_KIND, experienced_trial
    from experiment.protocol import load_protocol

    protocols = {name: load_protocol(name).text for name in SCENARIOS}
    build = build_id()
    populations = []
    for seed in seeds:
        t0 = time.perf_counter()
        tasks = population_tasks(seed, n, protocols, build, operator)
        jobs = [Job(t.key(), experienced_trial, (t,), f"seed {seed}: {w} {s} {c}") for w, s, c, t in tasks]
        results = engine.run(EXPERIENCED_KIND, jobs, desc=f"seed {seed}: trials")
        trials, ratings = population_tables(seed, tasks, results, rater)
        reports = population_results(trials, ratings)
        comparisons = compare(reports)
        populations.append({"seed": seed, "trials": trials.assign(seed=seed), "ratings": ratings.assign(seed=seed),
                            "reports": reports, "comparisons": comparisons})
        log(f"navstudy validate: seed {seed} done in {time.perf_counter() - t0:.0f} s ("
            + ", ".join(f"{c.test.id}: {c.verdict}" for c in comparisons) + ")")
    return {"participants": n, "seeds": list(seeds), "build": build, "populations": populations}


# --- output ----------------------------------------------------------------------------------------

def _cell(c: Any) -> str:
    if not c.computed:
        return f"not computed ({c.error})"
    return f"{c.study_text()}; {c.direction_text()} — **{c.verdict}**"


def _paper_cell(t: Any) -> str:
    direction = ", ".join(t.direction) if t.direction else "n.s."
    return f"{t.text()}; {direction}"


def markdown(result: dict) -> str:
    """validation.md: the seven tests (paper vs each seed), then the condition means behind them."""
    pops = result["populations"]
    head = ["test", "paper (Sec. V)"] + [f"seed {p['seed']}" for p in pops]
    lines = [f"Simulated populations of {result['participants']} participants, seeds "
             f"{', '.join(map(str, result['seeds']))} (build {result['build']}). Each cell: the report's ANOVA "
             "(its sphericity correction), each difference the paper states held against this population's "
             "condition means (✓ same sign, ✗ not; the order of the means where the paper states none), the "
             "verdict.", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, test in enumerate(c.test for c in pops[0]["comparisons"]):
        cells = [TITLES.get(test.id, test.id), _paper_cell(test)] + [_cell(p["comparisons"][i]) for p in pops]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Condition means (N / CG-N / CG-V / CG-H) per seed:", ""]
    lines += ["| scenario | measure | " + " | ".join(f"seed {p['seed']}" for p in pops) + " |",
              "|" + "---|" * (2 + len(pops))]
    for scenario, measures in CONTEXT.items():
        for column, label in measures:
            cells = [_means(p, scenario, column) for p in pops]
            lines.append(f"| {scenario} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _means(pop: dict, scenario: str, column: str) -> str:
    data = pop["ratings"] if column == "rating" else pop["trials"]
    sub = data[data["scenario"] == scenario]
    if column not in sub or sub[column].isna().all():
        return "—"
    vals = []
    for c in CONDITIONS:
        x = sub.loc[sub[WITHIN] == c, column].astype(float)
        vals.append(f"{x.mean():.3g}" if len(x) else "—")
    return " / ".join(vals)


def write_outputs(out: Path, result: dict) -> list[Path]:
    """validation.md, validation.json, trials.csv, ratings.csv in ``out``."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    pops = result["populations"]
    doc = {"participants": result["participants"], "seeds": result["seeds"], "build": result["build"],
           "populations": [{"seed": p["seed"], "comparisons": [c.to_dict() for c in p["comparisons"]],
                            "reports": p["reports"]} for p in pops]}
    paths = [out / "validation.md", out / "validation.json", out / "trials.csv", out / "ratings.csv"]
    paths[0].write_text(markdown(result), encoding="utf-8")
    paths[1].write_text(json.dumps(doc, indent=1, ensure_ascii=False, default=_json) + "\n", encoding="utf-8")
    pd.concat([p["trials"] for p in pops], ignore_index=True).to_csv(paths[2], index=False)
    pd.concat([p["ratings"] for p in pops], ignore_index=True).to_csv(paths[3], index=False)
    return paths


def _json(x: object) -> object:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON: {type(x).__name__}")


# --- the command -----------------------------------------------------------------------------------

def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected whole numbers separated by commas, e.g. 1,2,3") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: expected at least one seed, each once")
    return seeds


def _participants(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number ≥ 3 (the tests need 3 participants)")
    return n


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="simulated populations against the paper's seven tests",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=_seeds, default=[1, 2, 3], metavar="S,S,…",
                   help="population seeds (default 1,2,3)")
    p.add_argument("--participants", type=_participants, default=10, help="participants per population (default 10)")
    p.add_argument("--out", type=Path, default=Path("validation"), help="output folder (default ./validation)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="tcp://HOST:PORT of a running `dask scheduler` (default: an embedded LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: the cores)")
    p.add_argument("--cache", type=Path, default=None,
                   help="result cache (default $NAVSTUDY_CACHE or ~/.cache/navstudy)")
    p.set_defaults(func=cmd_validate)


def cmd_validate(args: argparse.Namespace) -> int:
    from experiment.app.engine import Engine, EngineConfig

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: expected a whole number ≥ 1")
    n_trials = len(args.seeds) * args.participants * len(CONDITIONS) * len(SCENARIOS)
    print(f"navstudy validate: {len(args.seeds)} population(s) × {args.participants} participants × 8 trials "
          f"= {n_trials} trials → {args.out}", file=sys.stderr)
    with Engine(EngineConfig(scheduler=args.scheduler, workers=args.workers, cache_dir=args.cache)) as engine:
        result = run_validation(engine, args.seeds, args.participants,
                                log=lambda s: print(s, file=sys.stderr, flush=True))
    paths = write_outputs(Path(args.out), result)
    print(markdown(result))
    print("written: " + ", ".join(str(p) for p in paths), file=sys.stderr)
    return 0
