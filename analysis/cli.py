"""The analysis commands: ``navstudy anova`` (the repeated-measures tests of one column of a tidy CSV
file) and ``navstudy report`` (the study report of a data folder, :mod:`analysis.report.build`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from analysis.errors import AnalysisError

# The choices of --transform and --correction (the same as analysis.stats.transforms.TRANSFORMS and
# analysis.stats.rm_anova.CORRECTIONS; a test keeps them equal). Spelled out here so that registering the
# command does not import pandas, scipy and pingouin: every ``navstudy`` command builds this parser.
TRANSFORM_CHOICES = ("none", "arcsine", "sqrt")
CORRECTION_CHOICES = ("auto", "none", "gg", "hf")

ANOVA_HELP = "one-way repeated-measures ANOVA (+ post hoc, Friedman) of a long-format CSV"
REPORT_HELP = "statistics report of a data folder: HTML with figures, results.json, tidy CSVs, LaTeX"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the analysis sub-commands to the ``navstudy`` parser."""
    p = sub.add_parser(
        "anova",
        help=ANOVA_HELP,
        description=(
            "One-way repeated-measures ANOVA of one column of a long-format CSV file (one row per subject "
            "and level): descriptives, Shapiro–Wilk, Mauchly, Greenhouse–Geisser and Huynh–Feldt "
            "corrections, Bonferroni-adjusted paired t-tests, Friedman and Wilcoxon tests. Subjects "
            "without a value for every level are dropped (and named)."
        ),
    )
    p.add_argument("file", metavar="FILE.csv", help="long-format CSV file, first line = column names")
    p.add_argument("--dv", required=True, metavar="COL", help="column of the dependent variable")
    p.add_argument("--within", required=True, metavar="COL", help="column of the within-subject factor")
    p.add_argument("--subject", required=True, metavar="COL", help="column of the subject identifier")
    p.add_argument(
        "--transform",
        choices=list(TRANSFORM_CHOICES),
        default="none",
        help="transform applied before the tests: arcsine = arcsin(√x) for proportions in [0, 1], "
        "sqrt for non-negative values (default: none)",
    )
    p.add_argument(
        "--correction",
        choices=list(CORRECTION_CHOICES),
        default="auto",
        help="sphericity correction to report: auto = Greenhouse–Geisser when Mauchly's p < .05 (default)",
    )
    p.add_argument(
        "--levels",
        metavar="A,B,...",
        help="order of the levels, comma-separated (default: N,CG-N,CG-V,CG-H when those are the levels, "
        "else order of first appearance)",
    )
    p.add_argument("--json", metavar="OUT", help="also write the results to this JSON file (a new file)")
    p.add_argument("--force", action="store_true", help="replace the --json file if it exists")
    p.set_defaults(func=run_anova)

    r = sub.add_parser(
        "report",
        help=REPORT_HELP,
        description=(
            "Read every complete trial log of a data folder (the latest complete attempt per participant, "
            "scenario and condition), recompute the trial metrics from the logged messages, read the "
            "questionnaires from the registry, and write the study report: report.html (self-contained, "
            "figures embedded), results.json, trials.csv, questionnaire.csv, problems.csv, results.tex and "
            "the figures as PNG and SVG. Per scenario: normalised completion time (arcsine), mean "
            "λ_min(P⁻¹), tile difference (#2), perceived effectiveness (square root), preferences."
        ),
    )
    r.add_argument("data", metavar="DATA", help="the data folder (with registry.sqlite and trials/)")
    r.add_argument("--out", metavar="DIR", help="where to write the report (default: DATA/report)")
    r.add_argument("--force", action="store_true", help="replace a report already in the output folder")
    r.set_defaults(func=run_report)


def run_anova(args: argparse.Namespace) -> int:
    """Run ``navstudy anova``; user mistakes are printed to stderr with exit status 2."""
    from analysis.stats.render import render
    from analysis.stats.summary import rm_report
    from analysis.stats.tables import read_long_csv

    try:
        levels = _parse_levels(args.levels)
        if args.json:
            _check_new_file(Path(args.json), Path(args.file), force=args.force)
        data = read_long_csv(args.file, dv=args.dv, within=args.within, subject=args.subject)
        rep = rm_report(
            data,
            dv=args.dv,
            within=args.within,
            subject=args.subject,
            transform=args.transform,
            correction=args.correction,
            levels=levels,
        )
        if args.json:
            _write_json(Path(args.json), rep.to_dict())
    except AnalysisError as exc:
        print(f"navstudy anova: error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(render(rep))
    if args.json:
        print(f"\nwrote {args.json}")
    return 0


def run_report(args: argparse.Namespace) -> int:
    """Run ``navstudy report``; a folder that is not a data folder or has no trials: stderr, exit 2."""
    from analysis.report.build import build_report

    try:
        result = build_report(args.data, args.out, replace=args.force)
    except AnalysisError as exc:
        print(f"navstudy report: error: {exc}", file=sys.stderr)
        return 2
    for line in result.summary_lines():
        print(line)
    if result.excluded:
        print(f"not analysed ({len(result.excluded)}):")
        for line in result.excluded:
            print(f"  {line}")
    for line in result.caveats:
        print(f"note: {line}")
    print(f"report: {result.html}")
    print(
        f"also: {result.results_json.name}, {result.trials_csv.name}, {result.questionnaire_csv.name}, "
        f"{result.problems_csv.name}, {result.tex.name} and {len(result.figures)} figure files in {result.out_dir}"
    )
    return 0


def _parse_levels(text: str | None) -> list[str] | None:
    if text is None:
        return None
    levels = [part.strip() for part in text.split(",")]
    if any(not lvl for lvl in levels):
        raise AnalysisError(f"--levels {text!r}: an empty level name (write the levels as A,B,C)")
    return levels


def _check_new_file(path: Path, source: Path, *, force: bool) -> None:
    """An output file must not be the input, nor replace a file unless ``force``."""
    if path.exists() and source.exists() and path.resolve() == source.resolve():
        raise AnalysisError(f"--json {path} is the input file itself: give another file name")
    if path.is_dir():
        raise AnalysisError(f"--json {path} is a folder: give a file name")
    if path.exists() and not force:
        raise AnalysisError(f"--json {path} exists: it is not replaced unless you give --force")


def _write_json(path: Path, payload: dict) -> None:
    text = json.dumps(payload, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise AnalysisError(f"cannot write {path}: {exc.strerror or exc}") from exc
