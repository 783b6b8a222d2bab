"""report_dict (the JSON the study report uses) and the ``navstudy anova`` command."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.anova import AnovaRM

from analysis import cli
from analysis.errors import AnalysisError
from analysis.stats.summary import report_dict, rm_report
from experiment.app.cli import main as run  # the command as a user runs it

REQUIRED = {
    "dv",
    "within",
    "subject",
    "transform",
    "n_subjects",
    "dropped_subjects",
    "descriptives",
    "sphericity",
    "anova",
    "posthoc",
    "friedman",
    "apa",
}


def study(seed: int = 3, n: int = 10) -> pd.DataFrame:
    """Normalised completion times of n participants × the paper's conditions, rows shuffled."""
    rng = np.random.default_rng(seed)
    effect = {"N": 0.0, "CG-N": -0.03, "CG-V": -0.09, "CG-H": -0.11}
    rows = [
        (f"P{i + 1:02d}", c, float(np.clip(0.6 + e + rng.normal(0, 0.06 + 0.02 * i), 0.02, 0.98)))
        for i in range(n)
        for c, e in effect.items()
    ]
    df = pd.DataFrame(rows, columns=["participant", "condition", "time_norm"])
    return df.sample(frac=1.0, random_state=seed).reset_index(drop=True)


KW = {"dv": "time_norm", "within": "condition", "subject": "participant"}


def test_report_dict_structure_and_json_safety():
    d = report_dict(study(), **KW, transform="arcsine")
    assert set(d) >= REQUIRED
    json.dumps(d, allow_nan=False)
    assert d["levels"] == ["N", "CG-N", "CG-V", "CG-H"]
    assert [r["level"] for r in d["descriptives"]] == d["levels"]
    assert set(d["descriptives"][0]) >= {"level", "n", "mean", "sd", "ci95"}
    assert set(d["sphericity"]) >= {"W", "chi2", "dof", "p"}
    assert set(d["anova"]) >= {"F", "df1", "df2", "p", "np2", "ng2", "gg", "hf", "chosen"}
    assert set(d["anova"]["gg"]) == set(d["anova"]["hf"]) == {"eps", "df1", "df2", "p"}
    assert d["anova"]["chosen"] in {"none", "gg", "hf"}
    assert len(d["posthoc"]) == 6
    assert set(d["posthoc"][0]) >= {"a", "b", "t", "df", "p_unc", "p_bonf", "effect_size", "effect_size_kind"}
    assert set(d["friedman"]) >= {"Q", "df", "p"}
    assert d["transform"] == "arcsine"
    assert d["analysed"] == "arcsine-transformed (arcsin of the square root) data"
    assert d["descriptives_of"] == "untransformed data"


def test_descriptives_untransformed_tests_transformed():
    df = study()
    d = report_dict(df, **KW, transform="arcsine")
    raw_mean = df[df.condition == "CG-V"]["time_norm"].mean()
    assert d["descriptives"][2]["mean"] == pytest.approx(raw_mean)
    t = df.assign(time_norm=np.arcsin(np.sqrt(df["time_norm"])))
    sm = AnovaRM(t, "time_norm", "participant", within=["condition"]).fit().anova_table
    assert d["anova"]["F"] == pytest.approx(float(sm["F Value"].iloc[0]), rel=1e-10)
    untransformed = report_dict(df, **KW)
    assert untransformed["anova"]["F"] != pytest.approx(d["anova"]["F"])


def test_incomplete_subjects_are_dropped_and_named():
    df = study()
    df = df[~((df.participant == "P04") & (df.condition == "CG-H"))]
    df.loc[(df.participant == "P07") & (df.condition == "N"), "time_norm"] = np.nan
    d = report_dict(df, **KW)
    assert d["n_subjects"] == 8
    assert d["dropped_subjects"] == sorted(d["dropped_subjects"], key=lambda s: df.participant.tolist().index(s))
    assert set(d["dropped_subjects"]) == {"P04", "P07"}
    assert any(n.startswith("dropped 2 incomplete subject(s): ") and "P04 (no value for CG-H)" in n for n in d["notes"])


def test_categorical_order_reaches_the_report():
    df = study()
    df["condition"] = pd.Categorical(df["condition"], categories=["CG-H", "CG-V", "CG-N", "N"])
    d = report_dict(df, **KW)
    assert d["levels"] == ["CG-H", "CG-V", "CG-N", "N"]
    assert [(p["a"], p["b"]) for p in d["posthoc"]][:3] == [("CG-H", "CG-V"), ("CG-H", "CG-N"), ("CG-H", "N")]


def test_two_levels_give_trivial_sphericity_not_nan():
    df = study()
    d = report_dict(df[df.condition.isin(["N", "CG-H"])], **KW)
    assert d["sphericity"] | {"apa": None} == {"W": 1.0, "chi2": 0.0, "dof": 0, "p": 1.0, "apa": None}
    assert d["anova"]["gg"]["eps"] == d["anova"]["hf"]["eps"] == 1.0
    assert d["anova"]["chosen"] == "none"
    assert len(d["posthoc"]) == 1


def test_zero_variance_level_gets_a_note_and_nulls():
    df = study().copy()
    df.loc[df.condition == "CG-H", "time_norm"] = 0.5
    d = report_dict(df, **KW, transform="arcsine")
    json.dumps(d, allow_nan=False)
    assert d["normality"][3] == {"level": "CG-H", "n": 10, "W": None, "p": None}
    assert (
        "level 'CG-H' has zero variance: all 10 arcsine-transformed values of 'time_norm' are 0.785398; "
        "Shapiro–Wilk is undefined for it (reported as null)"
    ) in d["notes"]


def test_mauchly_undefined_is_null_with_a_note():
    df = study(n=3)
    d = report_dict(df, **KW)
    assert d["sphericity"] == {"W": None, "chi2": None, "dof": 5, "p": None, "apa": None}
    assert d["anova"]["chosen"] == "gg"
    assert (
        "Mauchly's test needs at least as many subjects as levels (3 subjects, 4 levels): reported as null"
        in (d["notes"])
    )


def test_rm_report_rejects_bad_options():
    with pytest.raises(AnalysisError) as exc:
        rm_report(study(), **KW, transform="logit")
    assert str(exc.value) == "unknown transform 'logit'; choose one of: none, arcsine, sqrt"


# -- the command ------------------------------------------------------------------------------------


@pytest.fixture
def csv_file(tmp_path):
    path = tmp_path / "times.csv"
    study().to_csv(path, index=False)
    return path


def test_command_prints_tables_and_writes_json(csv_file, tmp_path, capsys):
    out = tmp_path / "res.json"
    argv = [
        "anova",
        str(csv_file),
        "--dv",
        "time_norm",
        "--within",
        "condition",
        "--subject",
        "participant",
        "--transform",
        "arcsine",
        "--json",
        str(out),
    ]
    assert run(argv) == 0
    text = capsys.readouterr().out
    payload = json.loads(out.read_text(encoding="utf-8"))
    assert payload == report_dict(pd.read_csv(csv_file, dtype={"participant": str}), **KW, transform="arcsine")
    assert f"APA: {payload['apa']}" in text
    assert "Descriptives (untransformed)" in text
    assert "Shapiro–Wilk (arcsine-transformed (arcsin of the square root) data)" in text
    assert text.index("  N  ") < text.index("  CG-N  ") < text.index("  CG-V  ") < text.index("  CG-H  ")


def test_command_through_the_navstudy_dispatcher(csv_file, capsys):
    from experiment.app.cli import main

    code = main(
        [
            "anova",
            str(csv_file),
            "--dv",
            "time_norm",
            "--within",
            "condition",
            "--subject",
            "participant",
            "--correction",
            "hf",
            "--levels",
            "CG-H,CG-V,CG-N,N",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "Huynh–Feldt *" in text
    assert "levels in order: CG-H, CG-V, CG-N, N" in text


@pytest.mark.parametrize(
    ("edit", "extra", "expected"),
    [
        (
            None,
            ["--dv", "time"],
            "{path}, line 1 (header): no column 'time' (given as --dv); the columns are: "
            "'participant', 'condition', 'time_norm'",
        ),
        ("nonnumeric", [], "{path}, line 5, column 'time_norm': 'slow' is not a number"),
        (
            "duplicate",
            [],
            "{path}, line 42, column 'condition': subject '{s}' has level '{c}' a second time "
            "(first at line 2); give one value of 'time_norm' per subject and level (for example "
            "the mean of repeated trials)",
        ),
        (
            "range",
            ["--transform", "arcsine"],
            "{path}, line 3, column 'time_norm': 1.5 is outside [0, 1]; the "
            "arcsine transform is for proportions (for example time ÷ time "
            "limit)",
        ),
        (None, ["--levels", "N,CG-N,CG-V"], "column 'condition' has level(s) 'CG-H' that the given order leaves out"),
        (None, ["--levels", "N,,CG-V"], "--levels 'N,,CG-V': an empty level name (write the levels as A,B,C)"),
    ],
)
def test_command_user_errors_exit_2_with_one_line(tmp_path, capsys, edit, extra, expected):
    df = study()
    path = tmp_path / "in.csv"
    if edit == "nonnumeric":
        df["time_norm"] = df["time_norm"].astype(object)
        df.loc[3, "time_norm"] = "slow"
    elif edit == "duplicate":
        df = pd.concat([df, df.iloc[[0]]], ignore_index=True)
    elif edit == "range":
        df.loc[1, "time_norm"] = 1.5
    df.to_csv(path, index=False)
    argv = ["anova", str(path), "--dv", "time_norm", "--within", "condition", "--subject", "participant", *extra]
    if "--dv" in extra:
        argv = ["anova", str(path), "--within", "condition", "--subject", "participant", *extra]
    assert run(argv) == 2
    captured = capsys.readouterr()
    msg = expected.format(path=path, s=df.iloc[0]["participant"], c=df.iloc[0]["condition"])
    assert captured.err == f"navstudy anova: error: {msg}\n"
    assert captured.out == ""


def test_command_choices_match_the_library():
    from analysis.stats.rm_anova import CORRECTIONS
    from analysis.stats.transforms import TRANSFORMS

    assert tuple(TRANSFORMS) == cli.TRANSFORM_CHOICES
    assert cli.CORRECTION_CHOICES == CORRECTIONS


def test_registering_the_command_does_not_import_the_statistics_stack():
    import subprocess
    import sys

    code = "import sys, analysis.cli; print(sorted({'pandas', 'scipy', 'pingouin'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_command_unwritable_json(csv_file, tmp_path, capsys):
    bad = tmp_path / "missing-dir" / "out.json"
    argv = [
        "anova",
        str(csv_file),
        "--dv",
        "time_norm",
        "--within",
        "condition",
        "--subject",
        "participant",
        "--json",
        str(bad),
    ]
    assert run(argv) == 2
    assert capsys.readouterr().err == f"navstudy anova: error: cannot write {bad}: No such file or directory\n"
