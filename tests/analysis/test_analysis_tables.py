"""CSV loading, validation, level order, incomplete subjects and transforms: exact user-facing messages."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.stats.tables import order_levels, prepare, read_long_csv, validate_long
from analysis.stats.transforms import apply_transform, check_transform, transform_values


def write(tmp_path, text: str, name: str = "data.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


GOOD = """participant,condition,time,rating
P1,N,0.8,3
P1,CG-N,0.7,5
P1,CG-V,0.6,8
P2,N,0.9,2
P2,CG-N,0.75,6
P2,CG-V,0.5,9
P3,N,0.85,4
P3,CG-N,0.7,4
P3,CG-V,0.65,7
"""


def read(path, **kw):
    args = {"dv": "time", "within": "condition", "subject": "participant"} | kw
    return read_long_csv(path, **args)


def message(excinfo) -> str:
    return str(excinfo.value)


def test_read_good_csv_keeps_line_numbers(tmp_path):
    path = write(tmp_path, GOOD)
    df = read(path)
    assert list(df.columns) == ["participant", "condition", "time"]
    assert df.index.name == "line"
    assert df.index.tolist() == list(range(2, 11))
    assert df.attrs["source"] == str(path)
    assert df["time"].dtype == float


def test_missing_column_names_the_header_line_and_the_columns(tmp_path):
    path = write(tmp_path, GOOD)
    with pytest.raises(AnalysisError) as exc:
        read(path, dv="tme")
    assert message(exc) == (
        f"{path}, line 1 (header): no column 'tme' (given as --dv); "
        "the columns are: 'participant', 'condition', 'time', 'rating'"
    )


def test_semicolon_separated_file_gets_a_hint(tmp_path):
    path = write(tmp_path, GOOD.replace(",", ";"))
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == (
        f"{path}, line 1 (header): no column 'time' (given as --dv); the columns are: "
        "'participant;condition;time;rating' (the file looks semicolon- or tab-separated; give comma-separated CSV)"
    )


def test_non_numeric_value_names_line_and_column(tmp_path):
    path = write(tmp_path, GOOD.replace("P2,CG-N,0.75,6", "P2,CG-N,fast,6"))
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == f"{path}, line 6, column 'time': 'fast' is not a number"


def test_infinite_value_is_rejected(tmp_path):
    path = write(tmp_path, GOOD.replace("P3,N,0.85,4", "P3,N,inf,4"))
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == f"{path}, line 8, column 'time': 'inf' is not a finite number"


def test_duplicated_level_names_both_lines_and_the_column(tmp_path):
    path = write(tmp_path, GOOD + "P2,CG-N,0.7,6\n")
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == (
        f"{path}, line 11, column 'condition': subject 'P2' has level 'CG-N' a second time (first at line 6); "
        "give one value of 'time' per subject and level (for example the mean of repeated trials)"
    )


def test_empty_subject_and_wrong_field_count(tmp_path):
    path = write(tmp_path, GOOD.replace("P3,CG-N,0.7,4", ",CG-N,0.7,4"))
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == f"{path}, line 9, column 'participant': empty value"
    path = write(tmp_path, GOOD.replace("P3,CG-N,0.7,4", "P3,CG-N,0.7"))
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == f"{path}, line 9: 3 fields, but the header has 4"


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(AnalysisError) as exc:
        read(tmp_path / "nope.csv")
    assert message(exc) == f"cannot read {tmp_path / 'nope.csv'}: no such file"
    path = write(tmp_path, "")
    with pytest.raises(AnalysisError) as exc:
        read(path)
    assert message(exc) == f"{path}: the file is empty (expected a header line)"


def test_same_column_for_two_roles_is_rejected(tmp_path):
    with pytest.raises(AnalysisError) as exc:
        read(write(tmp_path, GOOD), within="time")
    assert message(exc) == (
        "the dependent variable, within factor and subject must be three different columns "
        "(--dv 'time', --within 'time', --subject 'participant')"
    )


def test_empty_cell_makes_the_subject_incomplete_and_the_note_names_it(tmp_path):
    text = GOOD.replace("P2,CG-V,0.5,9", "P2,CG-V,,9") + "P4,N,0.8,1\nP4,CG-N,0.8,1\nP4,CG-V,0.7,1\n"
    text += "P5,N,0.8,1\n"
    design = prepare(read(write(tmp_path, text)), dv="time", within="condition", subject="participant")
    assert design.n == 3
    assert design.wide.index.tolist() == ["P1", "P3", "P4"]
    assert design.dropped == {"P2": ["CG-V"], "P5": ["CG-N", "CG-V"]}
    assert design.notes == ["dropped 2 incomplete subject(s): P2 (no value for CG-V); P5 (no value for CG-N, CG-V)"]


def test_fewer_than_three_complete_subjects(tmp_path):
    text = GOOD.replace("P2,CG-V,0.5,9", "P2,CG-V,NA,9")
    with pytest.raises(AnalysisError) as exc:
        prepare(read(write(tmp_path, text)), dv="time", within="condition", subject="participant")
    assert message(exc) == (
        "only 2 complete subject(s) after dropping 1 incomplete subject(s); the tests need at least 3 "
        "subjects with a value of 'time' for every level of 'condition' (N, CG-N, CG-V)"
    )


# -- DataFrame input --------------------------------------------------------------------------------


def test_dataframe_messages_name_the_index_row():
    df = pd.DataFrame({"s": ["a", "a", "b", "b"], "w": ["x", "y", "x", "y"], "v": [1.0, "2,5", 3.0, 4.0]})
    with pytest.raises(AnalysisError) as exc:
        validate_long(df, dv="v", within="w", subject="s")
    assert message(exc) == "row 1, column 'v': '2,5' is not a number"
    with pytest.raises(AnalysisError) as exc:
        validate_long(df.assign(v=1.0), dv="value", within="w", subject="s")
    assert message(exc) == "no column 'value' (the dv column) in the data; the columns are: 's', 'w', 'v'"
    dup = pd.DataFrame({"s": ["a", "a", "a"], "w": ["x", "y", "x"], "v": [1.0, 2.0, 3.0]}, index=[10, 11, 12])
    with pytest.raises(AnalysisError) as exc:
        validate_long(dup, dv="v", within="w", subject="s")
    assert message(exc) == (
        "row 12, column 'w': subject 'a' has level 'x' a second time (first at row 10); give one value of "
        "'v' per subject and level (for example the mean of repeated trials)"
    )
    with pytest.raises(AnalysisError) as exc:
        validate_long(df.assign(v=1.0, s=["a", None, "b", "b"]), dv="v", within="w", subject="s")
    assert message(exc) == "row 1, column 's': missing value"


def test_dataframe_with_pandas_missing_markers_and_categorical_order():
    df = pd.DataFrame(
        {
            "s": ["a", "a", "b", "b", "c", "c", "d", "d"],
            "w": pd.Categorical(["x", "y"] * 4, categories=["z", "y", "x"]),
            "v": pd.array(["1", "2", "3", pd.NA, "5", "6", "7", "9"], dtype="string"),
        }
    )
    design = prepare(df, dv="v", within="w", subject="s")
    assert design.levels == ["y", "x"]  # category order, unused category left out
    assert design.dropped == {"b": ["y"]}
    assert design.wide.to_numpy().tolist() == [[2.0, 1.0], [6.0, 5.0], [9.0, 7.0]]


# -- level order ------------------------------------------------------------------------------------


def test_level_order_rules():
    assert order_levels(["CG-H", "N", "CG-V", "CG-N"], within="c") == ["N", "CG-N", "CG-V", "CG-H"]
    assert order_levels(["b", "a", "c", "a"], within="c") == ["b", "a", "c"]  # first appearance
    assert order_levels(["b", "a", "c"], ["c", "a", "b"], within="c") == ["c", "a", "b"]
    assert order_levels(["N", "CG-N", "CG-V"], within="c") == ["N", "CG-N", "CG-V"]


def test_level_order_errors():
    with pytest.raises(AnalysisError) as exc:
        order_levels(["a", "b"], ["a", "b", "z"], within="cond")
    assert message(exc) == "level(s) 'z' of the given order are not in column 'cond' (its levels are: 'a', 'b')"
    with pytest.raises(AnalysisError) as exc:
        order_levels(["a", "b", "c"], ["a", "b"], within="cond")
    assert message(exc) == "column 'cond' has level(s) 'c' that the given order leaves out"
    with pytest.raises(AnalysisError) as exc:
        order_levels(["a", "b"], ["a", "a", "b"], within="cond")
    assert message(exc) == "the level order names 'a' more than once"
    with pytest.raises(AnalysisError) as exc:
        order_levels(["a", "a"], within="cond")
    assert message(exc) == "column 'cond' has only 1 level ('a'); a repeated-measures test needs at least 2"


# -- transforms -------------------------------------------------------------------------------------


def test_transform_values_are_exact():
    x = transform_values([0.0, 0.25, 0.5, 0.75, 1.0], "arcsine")
    np.testing.assert_allclose(x, [0.0, math.pi / 6, math.pi / 4, math.pi / 3, math.pi / 2], rtol=1e-15)
    np.testing.assert_allclose(transform_values([0, 1, 4, 10], "sqrt"), [0, 1, 2, math.sqrt(10)])
    np.testing.assert_array_equal(transform_values([1.5, -2.0], "none"), [1.5, -2.0])


def test_apply_transform_keeps_missing_and_rejects_out_of_domain_with_the_line(tmp_path):
    text = GOOD.replace("P1,CG-N,0.7,5", "P1,CG-N,,5")
    df = read(write(tmp_path, text))
    out = apply_transform(df, "time", "arcsine")
    assert math.isnan(out.loc[3, "time"])
    assert out.loc[2, "time"] == pytest.approx(math.asin(math.sqrt(0.8)))
    assert df.loc[2, "time"] == 0.8  # the input is not modified
    bad = read(write(tmp_path, GOOD.replace("P2,N,0.9,2", "P2,N,1.25,2").replace("P3,N,0.85,4", "P3,N,-0.1,4")))
    with pytest.raises(AnalysisError) as exc:
        apply_transform(bad, "time", "arcsine")
    assert message(exc) == (
        f"{tmp_path / 'data.csv'}, line 5, column 'time': 1.25 is outside [0, 1]; the arcsine transform is for "
        "proportions (for example time ÷ time limit) (and 1 more row)"
    )
    ratings = read(write(tmp_path, GOOD.replace("P3,CG-V,0.65,7", "P3,CG-V,0.65,-1")), dv="rating")
    with pytest.raises(AnalysisError) as exc:
        apply_transform(ratings, "rating", "sqrt")
    assert message(exc) == (
        f"{tmp_path / 'data.csv'}, line 10, column 'rating': -1 is negative; the square-root transform needs values ≥ 0"
    )


def test_unknown_transform():
    with pytest.raises(AnalysisError) as exc:
        check_transform("log")
    assert message(exc) == "unknown transform 'log'; choose one of: none, arcsine, sqrt"
