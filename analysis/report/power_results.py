"""The power document of a data folder (analytic, from a pilot) or of a simulation (Monte-Carlo):
``power.json``, ``power.csv`` and the terminal table.

``power.json``::

    kind: "pilot" | "simulation"        simulated: bool (any simulated participant in the data)
    generated: ISO time (UTC)
    alpha, target, sizes: [N, ...]       assumptions: [sentence, ...]
    source: {data_dir, n_participants} | {pool: {...}, studies, seed, band}
    effects: [{scenario, metric, metric_title, transform, test: anova|friedman|ttest|wilcoxon, a, b,
               observed: {n, k, partial_eta_sq, cohens_f, eta_sq, f_gpower, mean_corr, epsilon} | {dz} | {},
               analytic: {n_observed, power_at_n, n_for_target, curve: {N: power}} | null,
               monte_carlo: {curve: [{n, studies, significant, undefined, power, lo, hi}],
                             n_for_target, n_sure} | null,
               error?: why it could not be computed}]

For a simulation, ``observed``/``analytic`` are the whole pool's effect sizes taken as the population's
(a cross-check of the Monte-Carlo curve). ``power.csv`` has one row per effect × N.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import pandas as pd

from analysis.errors import AnalysisError
from analysis.report.measures import SUBJECT, WITHIN, MetricSpec, metric_specs, metric_title
from analysis.report.trial_table import condition_order
from analysis.stats import power as pw
from analysis.stats.render import DASH, table

JSON_FILE, CSV_FILE, SCHEMA_FILE = "power.json", "power.csv", "power.schema.json"
POWER_FOLDER = "power"
CSV_COLUMNS = ["scenario", "metric", "test", "a", "b", "n", "power", "lo", "hi", "studies", "significant",
               "undefined", "analytic_power", "partial_eta_sq", "cohens_f", "eta_sq", "f_gpower", "mean_corr",
               "epsilon", "dz"]


def metric_effects(spec: MetricSpec, scenario: str, data: pd.DataFrame, sizes: Sequence[int], *, alpha: float,
                   target: float) -> list[dict]:
    """The ANOVA entry and one entry per pair of one scenario × metric, analytic (``data``: tidy rows)."""
    base = {"scenario": scenario, "metric": spec.name, "metric_title": metric_title(spec.name),
            "transform": spec.transform}
    levels = condition_order(data[WITHIN]) if len(data) else []
    try:
        if data.empty:  # as the report says it
            raise AnalysisError(f"no {'questionnaire ratings' if spec.source == 'questionnaire' else 'trials'} "
                                "for this scenario")
        design = pw.analysed_design(data, dv=spec.name, within=WITHIN, subject=SUBJECT, transform=spec.transform,
                                    levels=levels or None)
        res = pw.analytic_power(design, sizes, alpha=alpha, target=target)
    except AnalysisError as exc:
        from analysis.stats.multiple import pairs

        return [{**base, "test": "anova", "a": "", "b": "", "observed": {}, "analytic": None, "monte_carlo": None,
                 "error": str(exc)}] + [{**base, "test": "ttest", "a": a, "b": b, "observed": {}, "analytic": None,
                                         "monte_carlo": None, "error": str(exc)} for a, b in pairs(levels)]
    n_obs = res["effect"]["n"]
    out = [{**base, "test": "anova", "a": "", "b": "", "observed": res["effect"],
            "analytic": {"n_observed": n_obs, **res["anova"]}, "monte_carlo": None}]
    for p in res["pairs"]:
        analytic = {"n_observed": n_obs, "alpha_pair": res["pair_alpha"],
                    **{k: p[k] for k in ("power_at_n", "n_for_target", "curve")}}
        out.append({**base, "test": "ttest", "a": p["a"], "b": p["b"], "observed": {"dz": p["dz"]},
                    "analytic": analytic, "monte_carlo": None})
    return out


def pilot_power(data_dir: str | Path, sizes: Sequence[int], *, alpha: float = 0.05, target: float = 0.8) -> dict:
    """The analytic power document of a data folder (a pilot, real or simulated)."""
    from analysis.report.results import read_study

    study = read_study(data_dir)
    n_people = int(study.trials[SUBJECT].nunique())
    effects = table_effects(study.trials, study.questionnaires, study.scenarios, curve_sizes(sizes, n_people),
                            alpha=alpha, target=target)
    return {"kind": "pilot", "simulated": study.simulated, "generated": _now(), "alpha": alpha, "target": target,
            "sizes": list(sizes),
            "assumptions": list(pw.ANALYTIC_ASSUMPTIONS),
            "source": {"data_dir": str(data_dir), "n_participants": n_people}, "effects": effects}


def table_effects(trials: pd.DataFrame, questionnaires, scenarios: Sequence[str], sizes: Sequence[int], *,
                  alpha: float, target: float) -> list[dict]:
    """:func:`metric_effects` of every scenario × metric the report tests (``questionnaires``: a
    :class:`analysis.report.questionnaires.Questionnaires`)."""
    from analysis.report.results import metric_data

    effects = []
    for s in scenarios:
        for spec in metric_specs(s, trials):
            data = metric_data(spec, s, trials, questionnaires)
            effects += metric_effects(spec, s, data, sizes, alpha=alpha, target=target)
    return effects


def curve_sizes(sizes: Sequence[int], *more: int) -> list[int]:
    """Every N from 3 to max(40, the sizes asked, ``more``) — a smooth analytic curve."""
    top = max([40, *sizes, *more])
    return list(range(3, top + 1))


def simulation_document(results: pd.DataFrame, pool_effects: list[dict], *, sizes: Sequence[int], alpha: float,
                        target: float, band: str, source: dict, simulated: bool = True) -> dict:
    """The Monte-Carlo power document: ``results`` (one row per study × test, :mod:`experiment.app.studies`)
    and the pool's own analytic effects (:func:`metric_effects` on the whole pool)."""
    mc = pw.monte_carlo_power(results, alpha=alpha, method=band)
    by_key = {(e["scenario"], e["metric"], e["test"], e["a"], e["b"]): e for e in pool_effects}
    effects = []
    for key, curve in mc.groupby(["scenario", "metric", "test", "a", "b"], sort=False):
        scenario, metric, test, a, b = key
        known = by_key.get(key, {})
        points = [{"n": int(r.n), "studies": int(r.studies), "significant": int(r.significant),
                   "undefined": int(r.undefined), "power": float(r.power), "lo": float(r.lo), "hi": float(r.hi)}
                  for r in curve.sort_values("n").itertuples(index=False)]
        reach = pw.smallest_n_reaching(curve, target)
        effects.append({
            "scenario": scenario, "metric": metric, "metric_title": metric_title(metric),
            "transform": known.get("transform", ""), "test": test, "a": a, "b": b,
            "observed": known.get("observed", {}), "analytic": known.get("analytic"),
            "monte_carlo": {"curve": points, "n_for_target": reach["n"], "n_sure": reach["n_sure"]},
        })
    return {"kind": "simulation", "simulated": simulated, "generated": _now(), "alpha": alpha, "target": target,
            "sizes": list(sizes),
            "assumptions": list(pw.MONTE_CARLO_ASSUMPTIONS) + list(pw.ANALYTIC_ASSUMPTIONS[1:]),
            "source": source, "effects": effects}


def csv_rows(doc: dict) -> pd.DataFrame:
    """``power.csv``: one row per effect × N (simulated N for a simulation; the asked sizes and the pilot's N
    for a pilot)."""
    rows = []
    for e in doc["effects"]:
        obs, ana, mc = e.get("observed") or {}, e.get("analytic") or {}, e.get("monte_carlo") or {}
        points = {p["n"]: p for p in mc.get("curve", [])}
        ns = sorted(points) if points else sorted({*doc["sizes"], *([ana["n_observed"]] if ana else [])})
        for n in ns:
            p = points.get(n, {})
            rows.append({"scenario": e["scenario"], "metric": e["metric"], "test": e["test"], "a": e["a"], "b": e["b"],
                         "n": n, **{k: p.get(k) for k in ("power", "lo", "hi", "studies", "significant", "undefined")},
                         "analytic_power": (ana.get("curve") or {}).get(str(n)),
                         **{k: obs.get(k) for k in CSV_COLUMNS[13:]}})
    return pd.DataFrame(rows, columns=CSV_COLUMNS)


def write_power(doc: dict, out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``power.json`` and ``power.csv`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / JSON_FILE).write_text(json.dumps(doc, indent=1, allow_nan=False, default=_plain) + "\n", encoding="utf-8")
    csv_rows(doc).to_csv(out / CSV_FILE, index=False)
    return out / JSON_FILE, out / CSV_FILE


def power_file(data_dir: str | Path) -> Path:
    """Where ``navstudy power DATA`` writes a data folder's power document (and where the report reads it):
    ``DATA/power/power.json``."""
    return Path(data_dir) / POWER_FOLDER / JSON_FILE


@lru_cache(maxsize=1)
def _validator():
    from jsonschema import Draft202012Validator

    schema = json.loads(resources.files("analysis.report").joinpath(SCHEMA_FILE).read_text(encoding="utf-8"))
    return Draft202012Validator(schema)


def check_power(doc: object, path: str | Path) -> dict:
    """``doc`` if it is a power document (:data:`SCHEMA_FILE`), else :class:`AnalysisError` in one line naming
    ``path``, where in the document and what is wrong."""
    error = min(_validator().iter_errors(doc), key=lambda e: (len(e.absolute_path), str(e.absolute_path)),
                default=None)
    if error is not None:
        where = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in error.absolute_path) or "the top level"
        what = " ".join(error.message.split())
        raise AnalysisError(f"{path}: not a power document of navstudy power: {where.lstrip('.')}: "
                            f"{_short(what, 160)}; run `navstudy power` again")
    return doc  # type: ignore[return-value]


def read_power(path: str | Path) -> dict | None:
    """The power document ``path`` (a ``power.json`` file, or a folder holding one), checked
    (:func:`check_power`); None when there is none — for the report's power section."""
    path = Path(path)
    if path.is_dir() or path.name != JSON_FILE:
        path = path / JSON_FILE
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise AnalysisError(f"{path}: not a power document (not UTF-8 text: {exc.reason}); "
                            "run `navstudy power` again") from None
    except ValueError as exc:
        raise AnalysisError(f"{path}: not a power document (not JSON: {exc}); run `navstudy power` again") from None
    except OSError as exc:
        raise AnalysisError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    return check_power(doc, path)


def _now() -> str:
    from datetime import UTC, datetime

    return datetime.now(UTC).isoformat(timespec="seconds")


def _plain(x: object) -> object:
    if hasattr(x, "item"):
        return x.item()
    raise TypeError(f"not JSON: {type(x).__name__}")


def test_label(e: dict) -> str:
    """``rm-ANOVA``, ``Friedman``, ``ttest CG-N–N``."""
    return {"anova": "rm-ANOVA", "friedman": "Friedman"}.get(e["test"], f"{e['test']} {e['a']}–{e['b']}")


def effect_label(e: dict) -> str:
    """``"power_grid / lambda_min_info_mean: ttest CG-N–N"``."""
    return f"{e['scenario']} / {e['metric']}: {test_label(e)}"


@dataclass(frozen=True)
class PowerEntry:
    """One row of the power summary: the effect, its power at each of :func:`summary_sizes` (None: not
    computed), the N reaching the target (None: none of the sizes, or not computed) and why it could not be
    computed (``error``, then only for the ANOVA: one line per metric)."""

    effect: dict
    powers: list[float | None]
    need: int | None
    error: str | None = None

    @property
    def observed(self) -> dict:
        return self.effect.get("observed") or {}


def summary_sizes(doc: dict) -> list[int]:
    """The N of the summary's columns: the simulated sizes, or the asked ones and the pilot's N."""
    pilot_n = (doc.get("source") or {}).get("n_participants")
    if doc["kind"] == "simulation" or not pilot_n:
        return list(doc["sizes"])
    return sorted({*doc["sizes"], int(pilot_n)})


def summary_entries(doc: dict, tests: Sequence[str] = ("anova", "ttest")) -> list[PowerEntry]:
    """The effects of the given ``tests``, in the document's order (Monte-Carlo power for a simulation,
    analytic for a pilot)."""
    sizes = summary_sizes(doc)
    out = []
    for e in doc["effects"]:
        if e["test"] not in tests:
            continue
        if "error" in e:
            if e["test"] == "anova":  # one line for the metric, not one per pair
                out.append(PowerEntry(e, [None] * len(sizes), None, e["error"]))
            continue
        if doc["kind"] == "simulation":
            pts = {p["n"]: (p["power"] if p["undefined"] < p["studies"] else None) for p in e["monte_carlo"]["curve"]}
            need = e["monte_carlo"]["n_for_target"]
        else:
            pts = {n: (e["analytic"]["curve"] or {}).get(str(n)) for n in sizes}
            need = e["analytic"]["n_for_target"]
        out.append(PowerEntry(e, [pts.get(n) for n in sizes], need))
    return out


def summary_rows(doc: dict, tests: Sequence[str] = ("anova", "ttest")) -> tuple[list[str], list[list[str]]]:
    """``(headers, rows)`` of the power summary (:func:`summary_entries`): the effect, the power at each N
    (the pilot's N marked *), the N reaching the target and the observed effect — the terminal table and the
    report's power table."""
    sim = doc["kind"] == "simulation"
    pilot_n = (doc.get("source") or {}).get("n_participants")
    sizes = summary_sizes(doc)
    rows = []
    for entry in summary_entries(doc, tests):
        e = entry.effect
        if entry.error is not None:
            rows.append([f"{e['scenario']} / {e['metric']}", *([DASH] * len(sizes)), DASH,
                         "not computed: " + _short(entry.error)])
            continue
        rows.append([effect_label(e), *[_pct(x) for x in entry.powers], need_text(entry, doc), observed_text(e)])
    head = ["effect", *[f"N={n}" + ("*" if not sim and n == pilot_n else "") for n in sizes],
            f"N for {doc['target']:g}", "observed effect" + (" (pool)" if sim else " (pilot)")]
    return head, rows


def need_text(entry: PowerEntry, doc: dict) -> str:
    """The N for the target as text: the N, ``> largest N`` (simulated, not reached) or a dash."""
    if entry.need is not None:
        return str(entry.need)
    return f"> {max(doc['sizes'])}" if doc["kind"] == "simulation" and entry.error is None else DASH


def terminal_table(doc: dict, tests: Sequence[str] = ("anova", "ttest")) -> str:
    """:func:`summary_rows` as aligned text."""
    return table(*summary_rows(doc, tests))


def observed_text(e: dict) -> str:
    """The observed effect in words: ``η²p 0.21, f 0.52, ρ 0.43`` (an ANOVA) or ``d_z 0.85`` (a pair)."""
    obs = e.get("observed") or {}
    if obs.get("partial_eta_sq") is not None:
        return f"η²p {obs['partial_eta_sq']:.2f}, f {obs['cohens_f']:.2f}, ρ {_pct(obs.get('mean_corr'))}"
    return f"d_z {obs['dz']:.2f}" if obs.get("dz") is not None else ""


def _short(text: str, size: int = 70) -> str:
    return text if len(text) <= size else text[: size - 1] + "…"


def _pct(x: float | None) -> str:
    return DASH if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"
