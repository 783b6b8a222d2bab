"""Hostile CSV files for ``navstudy anova`` and ``navstudy questionnaire --from-csv``: each is refused with
one message naming the file, the line (or row) and the column and what was expected — or, where the tests
can go on (an incomplete subject, a cell read as missing), the subject is dropped and said so. Nothing is
stored in the registry from a refused questionnaire file."""

from __future__ import annotations

import random

import pytest
from hostilekit import accepted, refused

LEVELS = ("N", "CG-N", "CG-V", "CG-H")
_rng = random.Random(1)
ROWS = [(f"S{s}", c, f"{0.2 + i * 0.1 + _rng.random() * 0.2:.3f}") for s in range(1, 6) for i, c in enumerate(LEVELS)]
GOOD = "subject,condition,score\n" + "".join(",".join(r) + "\n" for r in ROWS)
ARGS = ["--dv", "score", "--within", "condition", "--subject", "subject"]


def _cell(text: str, line: int, value: str) -> str:
    """``text`` with the score of CSV line ``line`` (the header is line 1) replaced."""
    lines = text.splitlines(keepends=True)
    s, c, _ = lines[line - 1].rstrip("\n").split(",")
    lines[line - 1] = f"{s},{c},{value}\n"
    return "".join(lines)


ANOVA_REFUSED = [
    ("empty", "", ["the file is empty (expected a header line)"]),
    ("header-only", "subject,condition,score\n", ["no data rows after the header"]),
    ("text-in-a-number", _cell(GOOD, 3, "high"), [", line 3, column 'score': 'high' is not a number"]),
    ("inf", _cell(GOOD, 3, "inf"), [", line 3, column 'score': 'inf' is not a finite number"]),
    ("overflow", _cell(GOOD, 3, "1e400"), [", line 3, column 'score': '1e400' is not a finite number"]),
    ("semicolons", GOOD.replace(",", ";"), ["no column 'score' (given as --dv)", "looks semicolon- or tab-separated"]),
    ("ragged-row", GOOD.replace("S2,N,", "S2,N,9,"), [", line 6: 4 fields, but the header has 3"]),
    ("unclosed-quote", GOOD + 'S9,"N,1\n', [", line 22: 2 fields, but the header has 3"]),
    ("same-level-twice", GOOD + "S1,N,0.3\n", ["subject 'S1' has level 'N' a second time (first at line 2)"]),
    ("binary", bytes(range(256)) * 4, ["not UTF-8 text"]),
    ("huge-field", "subject,condition,score\nS1,N," + "1" * 200_000 + "\n", ["not valid CSV (field larger than"]),
    ("too-few-subjects", "subject,condition,score\n" + "".join(",".join(r) + "\n" for r in ROWS[:8]),
     ["only 2 complete subject(s); the tests need at least 3"]),
    ("one-level", "subject,condition,score\n" + "".join(f"S{i},N,{i}\n" for i in range(5)),
     ["column 'condition' has only 1 level ('N')"]),
    ("no-variance", "subject,condition,score\n" + "".join(f"S{s},{c},1.0\n" for s in range(5) for c in LEVELS),
     ["all 20 values of 'score' are equal (1): there is no variance to test"]),
    ("missing-column", GOOD.replace("score", "points"), ["no column 'score' (given as --dv); the columns are"]),
]


@pytest.mark.parametrize(("content", "needles"), [c[1:] for c in ANOVA_REFUSED], ids=[c[0] for c in ANOVA_REFUSED])
def test_anova_refuses_a_bad_csv(cli, tmp_path, content, needles):
    path = tmp_path / "data.csv"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    refused(cli("anova", path, *ARGS), *needles)


def test_anova_refuses_an_arcsine_of_values_outside_0_1(cli, tmp_path):
    path = tmp_path / "data.csv"
    path.write_text(_cell(GOOD, 2, "1.5"))
    refused(cli("anova", path, *ARGS, "--transform", "arcsine"),
            f"{path}, line 2, column 'score': 1.5 is outside [0, 1]; the arcsine transform is for proportions")


@pytest.mark.parametrize(("value", "dropped"), [("nan", "S1"), ("", "S1"), ("NA", "S1")])
def test_a_missing_value_drops_that_subject_and_says_so(cli, tmp_path, value, dropped):
    path = tmp_path / "data.csv"
    path.write_text(_cell(GOOD, 3, value))
    out = accepted(cli("anova", path, *ARGS))
    assert "4 complete subjects, 1 incomplete dropped" in out and dropped in out


@pytest.mark.parametrize("what", ["missing", "a-folder"])
def test_anova_of_no_file_is_refused(cli, tmp_path, what):
    path = tmp_path / "nosuch.csv" if what == "missing" else tmp_path
    refused(cli("anova", path, *ARGS), f"cannot read {path}")


# ----------------------------------------------------------------------------------- questionnaire CSV

QROWS = [("P01", s, c, str(3 + i), "1" if c == "CG-H" else "0")
         for s in ("power_grid", "infrastructure_monitoring") for i, c in enumerate(LEVELS)]
QGOOD = "participant,scenario,condition,rating,preferred\n" + "".join(",".join(r) + "\n" for r in QROWS)
FIRST = "P01,power_grid,N,3,0"

QUESTIONNAIRE_REFUSED = [
    ("rating-above-scale", QGOOD.replace(FIRST, "P01,power_grid,N,11,0"),
     ["row 2, column 'rating': '11' is not valid; expected a whole number from 0 to 10"]),
    ("rating-negative", QGOOD.replace(FIRST, "P01,power_grid,N,-1,0"), ["row 2, column 'rating': '-1' is not valid"]),
    ("rating-nan", QGOOD.replace(FIRST, "P01,power_grid,N,nan,0"), ["row 2, column 'rating': 'nan' is not valid"]),
    ("rating-fraction", QGOOD.replace(FIRST, "P01,power_grid,N,3.5,0"), ["row 2, column 'rating': '3.5' is not valid"]),
    ("two-preferred", QGOOD.replace(FIRST, "P01,power_grid,N,3,1"),
     ["P01, power_grid: 2 rows marked preferred (rows 2, 5); expected exactly one"]),
    ("preferred-not-a-flag", QGOOD.replace(FIRST, "P01,power_grid,N,3,maybe"),
     ["row 2, column 'preferred': 'maybe' is not valid"]),
    ("unknown-participant", QGOOD.replace("P01", "P77"), ["unknown participant 'P77'"]),
    ("participant-is-a-path", QGOOD.replace("P01", "../../etc"),
     ["row 2, column 'participant': pseudonym '../../etc' is not valid"]),
    ("unknown-condition", QGOOD.replace(FIRST, "P01,power_grid,XX,3,0"),
     ["row 2, column 'condition': 'XX' is not a condition of the study"]),
    ("unknown-scenario", QGOOD.replace(FIRST, "P01,mars,N,3,0"),
     ["row 2, column 'scenario': 'mars' is not a scenario of the study"]),
    ("missing-column", QGOOD.replace(",preferred", "").replace(",0\n", "\n").replace(",1\n", "\n"),
     ["missing column(s) preferred"]),
    ("missing-rating", "".join(QGOOD.splitlines(keepends=True)[:-1]),
     ["P01, infrastructure_monitoring: no rating for condition CG-H"]),
    ("rated-twice", QGOOD + FIRST + "\n", ["row 10: a second rating for P01, power_grid, N (the first is on row 2)"]),
    ("row-too-long", QGOOD.replace(FIRST, FIRST + ",extra,more"), ["row 2: 7 fields, but the header has 5"]),
    ("row-too-short", QGOOD.replace(FIRST, "P01,power_grid"), ["row 2: 2 fields, but the header has 5"]),
    ("empty", "", ["is empty; expected a header row"]),
    ("binary", bytes(range(256)), ["cannot be read as UTF-8 text"]),
]


@pytest.fixture
def registry_with_p01(cli, tmp_path):
    data = tmp_path / "DATA"
    assert cli("participants", "add", "--data", data).code == 0
    return data


@pytest.mark.parametrize(("content", "needles"), [c[1:] for c in QUESTIONNAIRE_REFUSED],
                         ids=[c[0] for c in QUESTIONNAIRE_REFUSED])
def test_questionnaire_refuses_a_bad_csv_and_stores_nothing(cli, registry_with_p01, tmp_path, content, needles):
    path = tmp_path / "answers.csv"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    before = (registry_with_p01 / "registry.sqlite").read_bytes()
    refused(cli("questionnaire", "--data", registry_with_p01, "--from-csv", path), str(path), *needles)
    assert (registry_with_p01 / "registry.sqlite").read_bytes() == before


def test_questionnaire_answers_are_not_replaced_unasked(cli, registry_with_p01, tmp_path):
    path = tmp_path / "answers.csv"
    path.write_text(QGOOD)
    accepted(cli("questionnaire", "--data", registry_with_p01, "--from-csv", path), "imported the questionnaire of P01")
    refused(cli("questionnaire", "--data", registry_with_p01, "--from-csv", path),
            "P01 already answered the questionnaire; use --replace")
