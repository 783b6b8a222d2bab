"""``navstudy power`` and ``navstudy sweep``: how many participants each effect needs.

* ``navstudy power DATA [--target 0.8] [--alpha .05]`` — analytic, from a pilot's data folder (real or
  simulated): per scenario × metric of the report, the observed effect sizes, ρ, ε, the power at the
  pilot's N and the N needed for the target (:mod:`analysis.stats.power`). Written to ``DATA/power/``.
* ``navstudy power --simulate --n 6,8,10,12,16,20 --studies 500 [--pool 200] [--seed S]`` — Monte-Carlo:
  a pool of simulated participants (:mod:`experiment.app.pool`, cached by content), studies of each size
  drawn from it with a fresh Williams plan and analysed with the report's tests
  (:mod:`experiment.app.studies`), the power of every effect with its confidence band.
* ``navstudy sweep --set controller.mu=-10,-50 …`` — the same simulation per protocol variant
  (:mod:`experiment.app.sweep`), giving the pool's effect sizes and the simulated power per variant.

All run on :class:`experiment.app.engine.Engine` (embedded Dask LocalCluster, or ``--scheduler``). Output:
a table on stdout, ``power.json``, ``power.csv`` and ``power_curve.png|svg`` (+ ``power_pairs``) in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from experiment.errors import UserError

DEFAULT_SIZES = "6,8,10,12,16,20"
POWER_HELP = """\
How many participants each effect of the report needs.

  navstudy power DATA              analytic, from a pilot's data folder (real or simulated): per scenario and
                                   metric the observed effect sizes (partial eta², Cohen's f, rho, epsilon), the
                                   power at the pilot's N and the N for --target; written to DATA/power/
  navstudy power --simulate        Monte-Carlo: a pool of simulated participants (cached by content), studies of
                                   each --n drawn from it with a fresh Williams plan, the report's tests on each,
                                   the power of every effect with its confidence band; written to --out (./power)

Output: a table, power.json, power.csv, power_curve.png/svg and power_pairs.png/svg. The work runs on an
embedded Dask LocalCluster of this machine's cores, or on an existing cluster with --scheduler."""
SWEEP_HELP = """\
The simulated power per protocol variant: every combination of the --set values, each with its own pool
(cached by content) and studies. KEY is a scenario protocol key, section.key (controller.mu,
world.marker_distance, ...), for every scenario or SCENARIO:section.key for one; operator.NAME fixes a
simulated participant's parameter. Values are TOML values separated by commas (e.g. -10,-50 or
[1.0, 2.0],[1.5, 2.0]). Output: a table, sweep.json and sweep.csv in --out."""


def sizes_arg(text: str) -> list[int]:
    """``"6,8,10"`` → [6, 8, 10] (each at least 3, sorted, distinct)."""
    try:
        sizes = sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected whole numbers separated by commas, e.g. 6,8,10") from None
    if not sizes or sizes[0] < 3:
        raise argparse.ArgumentTypeError(f"{text!r}: every study size must be at least 3 participants")
    return sizes


def _probability(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = -1.0
    if not 0.0 < x < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number between 0 and 1")
    return x


def _positive(text: str) -> int:
    try:
        x = int(text)
    except ValueError:
        x = 0
    if x < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number ≥ 1")
    return x


def _engine_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("engine")
    g.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="tcp://HOST:PORT of a running `dask scheduler`, or its scheduler file "
                        "(default: an embedded LocalCluster on this machine's cores)")
    g.add_argument("--workers", type=_positive, default=None, help="LocalCluster workers (default: the cores)")
    g.add_argument("--cache", type=Path, default=None,
                   help="the content-addressed result cache (default: $NAVSTUDY_CACHE or ~/.cache/navstudy)")
    g.add_argument("--batch", type=_positive, default=25, help="simulated studies per task (default 25)")


def _simulation_options(p: argparse.ArgumentParser, *, sizes: str, studies: int, pool: int) -> None:
    p.add_argument("--n", type=sizes_arg, default=sizes_arg(sizes), metavar="N,N,…",
                   help=f"study sizes to simulate (default {sizes})")
    p.add_argument("--studies", type=_positive, default=studies, help=f"studies per size (default {studies})")
    p.add_argument("--pool", type=_positive, default=pool,
                   help=f"simulated participants in the pool (default {pool}; 8 trials each, cached)")
    p.add_argument("--seed", type=int, default=None, help="pool and study seed (default: the study protocol's)")
    p.add_argument("--protocol", type=Path, default=None,
                   help="the study protocol (default ./protocols/study.toml, else the shipped one)")
    p.add_argument("--band", choices=("wilson", "beta"), default="wilson",
                   help="Monte-Carlo confidence band: Wilson (default) or Clopper–Pearson (beta)")
    p.add_argument("--wilcoxon", action="store_true",
                   help="also simulate the report's Wilcoxon pairs (their exact p with ties and N ≤ 13 from the "
                        "signed-rank sum's distribution, as scipy's permutation test gives it)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("power", help="statistical power: from a pilot's data, or by simulating studies",
                       description=POWER_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="?", type=Path, help="a data folder (pilot); omit with --simulate")
    p.add_argument("--simulate", action="store_true", help="simulate studies from a pool of simulated participants")
    p.add_argument("--target", type=_probability, default=0.8, help="target power (default 0.8)")
    p.add_argument("--alpha", type=_probability, default=0.05, help="significance level (default .05)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default DATA/power, or ./power)")
    _simulation_options(p, sizes=DEFAULT_SIZES, studies=500, pool=200)
    _engine_options(p)
    p.set_defaults(func=cmd_power)

    s = sub.add_parser("sweep", help="effect sizes and simulated power per protocol variant",
                       description=SWEEP_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("--set", dest="settings", action="append", required=True, metavar="KEY=V1,V2",
                   help="a protocol key (section.key, SCENARIO:section.key) or operator.NAME and its values")
    s.add_argument("--target", type=_probability, default=0.8, help="target power (default 0.8)")
    s.add_argument("--alpha", type=_probability, default=0.05, help="significance level (default .05)")
    s.add_argument("--out", type=Path, default=Path("sweep"), help="output folder (default ./sweep)")
    _simulation_options(s, sizes="10", studies=200, pool=40)
    _engine_options(s)
    s.set_defaults(func=cmd_sweep)


def _engine(args: argparse.Namespace):
    from experiment.app.engine import Engine, EngineConfig

    return Engine(EngineConfig(scheduler=args.scheduler, workers=args.workers, cache_dir=args.cache))


def _study(args: argparse.Namespace):
    from participants.errors import ParticipantsError
    from participants.study import default_protocol_path, load_study

    try:
        return load_study(args.protocol or default_protocol_path())
    except ParticipantsError as exc:
        raise UserError(str(exc)) from None


def _pool_spec(study, size: int, seed: int, scenarios=None, overrides=()):
    from experiment.app.pool import PoolSpec

    texts = scenarios or tuple((s.name, Path(s.protocol).read_text(encoding="utf-8")) for s in study.scenarios)
    q = study.questionnaire
    return PoolSpec(texts, tuple(study.conditions), int(seed), int(size), tuple(overrides), (q.scale_min, q.scale_max))


def simulate(engine, spec, args: argparse.Namespace, log=print) -> dict:
    """Pool → studies → the power document (also the sweep's per-variant step)."""
    from analysis.report.power_results import curve_sizes, simulation_document, table_effects
    from experiment.app.pool import build_pool
    from experiment.app.studies import questionnaires_of, simulate_studies

    if max(args.n) > spec.size:
        raise UserError(f"--n {max(args.n)} is larger than the pool (--pool {spec.size}): a study draws distinct "
                        "participants from the pool; make the pool larger")
    t0 = time.perf_counter()
    pool = build_pool(engine, spec)
    t1 = time.perf_counter()
    log(f"pool: {spec.size} participants × {spec.trials_per_participant} trials — {pool.computed} run, "
        f"{pool.cached} from the cache ({t1 - t0:.1f} s)")
    results = simulate_studies(engine, pool, args.n, args.studies, spec.seed, batch=args.batch,
                               wilcoxon=args.wilcoxon)
    t2 = time.perf_counter()
    log(f"studies: {args.studies} per size × {len(args.n)} sizes analysed with the report's tests ({t2 - t1:.1f} s)")
    scenarios = [s for s, _ in spec.scenarios]
    effects = table_effects(pool.trials, questionnaires_of(pool.ratings), scenarios, curve_sizes(args.n),
                            alpha=args.alpha, target=args.target)
    source = {"pool": {"size": spec.size, "seed": spec.seed, "key": spec.key, "build": spec.build,
                       "operator_overrides": dict(spec.operator_overrides),
                       "protocols": {s: _sha(t) for s, t in spec.scenarios}},
              "studies": args.studies, "seed": spec.seed, "band": args.band, "where": engine.where,
              "tests": ["anova", "friedman", "ttest", *(["wilcoxon"] if args.wilcoxon else [])],
              "seconds": {"pool": round(t1 - t0, 2), "studies": round(t2 - t1, 2)}}
    return simulation_document(results, effects, sizes=args.n, alpha=args.alpha, target=args.target,
                               band=args.band, source=source)


def _sha(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _write(doc: dict, out: Path) -> list[Path]:
    from analysis.report.power_figure import save_power_figures
    from analysis.report.power_results import write_power

    files = list(write_power(doc, out))
    for saved in save_power_figures(doc, out):
        files += [saved.png, saved.svg]
    return files


def _err(*a: object) -> None:
    print(*a, file=sys.stderr)


def cmd_power(args: argparse.Namespace) -> int:
    from analysis.errors import AnalysisError
    from analysis.report.power_results import pilot_power, power_file, terminal_table
    from experiment.app.engine import Interrupted

    if args.simulate == (args.data is not None):
        raise UserError("give either a data folder (analytic power from a pilot) or --simulate, not both"
                        if args.simulate else "give a data folder, or --simulate to simulate studies")
    try:
        if args.simulate:
            study = _study(args)
            spec = _pool_spec(study, args.pool, study.seed if args.seed is None else args.seed)
            with _engine(args) as engine:
                _err(f"navstudy power --simulate: a pool of {spec.size}, {args.studies} studies × N = "
                     f"{', '.join(map(str, args.n))}, on {engine.where}")
                doc = simulate(engine, spec, args, log=_err)
            out = args.out or Path("power")
        else:
            doc = pilot_power(args.data, args.n, alpha=args.alpha, target=args.target)
            out = args.out or power_file(args.data).parent
        files = _write(doc, out)
    except Interrupted as exc:
        _err(f"navstudy power: {exc}")
        return 130
    except AnalysisError as exc:
        raise UserError(str(exc)) from None
    if doc.get("simulated") and doc["kind"] == "pilot":
        print("SIMULATED PARTICIPANTS — pilot data, not a study result")
    print(terminal_table(doc))
    how = (f"Monte-Carlo, {args.studies} studies per N" if args.simulate
           else "analytic, the pilot's effect taken as the true one")
    star = "" if args.simulate else "; * the pilot's N"
    print(f"(power at α = {doc['alpha']:g}; {how}{star}; post hoc pairs Bonferroni-adjusted; Friedman"
          f"{', Wilcoxon pairs' if getattr(args, 'wilcoxon', False) else ''} and the bands in {out / 'power.csv'})")
    _err("wrote " + ", ".join(str(f) for f in files))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from analysis.report.power_results import csv_rows
    from analysis.stats.render import table
    from experiment.app.engine import Interrupted
    from experiment.app.sweep import apply_variant, parse_setting, variants

    settings = [parse_setting(t) for t in args.settings]
    study = _study(args)
    seed = study.seed if args.seed is None else args.seed
    base = _pool_spec(study, args.pool, seed)
    docs, frames = [], []
    try:
        with _engine(args) as engine:
            for v in variants(settings):
                _err(f"navstudy sweep: {v.label} (pool of {args.pool}, {args.studies} studies × N = "
                     f"{', '.join(map(str, args.n))}, on {engine.where})")
                spec = _pool_spec(study, args.pool, seed, apply_variant(base.scenarios, v), v.operator_overrides)
                doc = simulate(engine, spec, args, log=_err)
                docs.append({"variant": v.label, "settings": {s.key: val for s, val in v.assignments}, "power": doc})
                frames.append(csv_rows(doc).assign(variant=v.label))
    except Interrupted as exc:
        _err(f"navstudy sweep: {exc}")
        return 130
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps(docs, indent=1, allow_nan=False, default=str) + "\n",
                                         encoding="utf-8")
    import pandas as pd

    pd.concat(frames, ignore_index=True).to_csv(args.out / "sweep.csv", index=False)
    print(table(*_sweep_rows(docs, args.n)))
    _err(f"wrote {args.out / 'sweep.json'}, {args.out / 'sweep.csv'}")
    return 0


def _sweep_rows(docs: list[dict], sizes: list[int]) -> tuple[list[str], list[list[str]]]:
    """Per variant × scenario × metric: the pool's partial η² and f, the rm-ANOVA's simulated power."""
    head = ["variant", "scenario / metric", "η²p (pool)", "f (pool)", *[f"power N={n}" for n in sizes]]
    rows = []
    for d in docs:
        for e in d["power"]["effects"]:
            if e["test"] != "anova":
                continue
            obs = e.get("observed") or {}
            pts = {p["n"]: p for p in e["monte_carlo"]["curve"]}
            rows.append([d["variant"], f"{e['scenario']} / {e['metric']}", _num(obs.get("partial_eta_sq")),
                         _num(obs.get("cohens_f")),
                         *[f"{pts[n]['power']:.2f} [{pts[n]['lo']:.2f}, {pts[n]['hi']:.2f}]" if n in pts else "—"
                           for n in sizes]])
    return head, rows


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:.3f}"
