"""Long-format tables for one-way repeated-measures tests: CSV loading, validation, wide pivot.

A *tidy* (long-format) table has one row per subject and level of the within-subject factor, with
three columns that matter: the subject, the level (``within``) and the dependent variable (``dv``).

Rows are named in messages by their CSV line (``read_long_csv`` sets the index to the line number,
index name ``"line"``; the header is line 1) or, for a DataFrame built in Python, by their index label.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError

#: The paper's conditions, in the paper's order (Section IV): the default order when exactly these are
#: the levels.
PAPER_LEVELS: tuple[str, ...] = ("N", "CG-N", "CG-V", "CG-H")

#: Cell contents read as a missing value of the dependent variable (the subject is then incomplete).
MISSING_TOKENS: frozenset[str] = frozenset({"", "NA", "N/A", "NaN", "nan", "null", "NULL"})

#: Fewest complete subjects the tests accept.
MIN_SUBJECTS = 3


def row_name(data: pd.DataFrame, label: Hashable) -> str:
    """How a message names the row ``label`` of ``data``: ``"FILE, line 7"`` or ``"row 7"``."""
    if data.index.name == "line":
        source = data.attrs.get("source")
        return f"{source}, line {label}" if source else f"line {label}"
    return f"row {label}"


def read_long_csv(path: str | Path, *, dv: str, within: str, subject: str) -> pd.DataFrame:
    """Read a long-format CSV file (comma-separated, UTF-8, first line = column names).

    Returns a DataFrame with exactly the columns ``[subject, within, dv]``: subject and level as
    strings (surrounding blanks removed), the dependent variable as float with NaN for an empty or
    ``NA`` cell (that subject is then incomplete and is dropped later, with a note). The index is the
    CSV line number of each row (name ``"line"``) and ``attrs["source"]`` is the path, so that later
    messages can name the line. Other columns are ignored. Blank lines are skipped.

    Raises :class:`AnalysisError` naming the line and the column for: a missing column, a row with the
    wrong number of fields, an empty subject or level, a value of ``dv`` that is not a (finite)
    number, and a subject with the same level twice.
    """
    path = Path(path)
    wanted = {"--dv": dv, "--within": within, "--subject": subject}
    _check_distinct(wanted)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            lines, subjects, levels, values = _read_records(csv.reader(fh), path, wanted)
    except FileNotFoundError as exc:
        raise AnalysisError(f"cannot read {path}: no such file") from exc
    except UnicodeDecodeError as exc:
        raise AnalysisError(f"cannot read {path}: not UTF-8 text ({exc.reason})") from exc
    except OSError as exc:
        raise AnalysisError(f"cannot read {path}: {exc.strerror or exc}") from exc
    if not lines:
        raise AnalysisError(f"{path}: no data rows after the header")
    data = pd.DataFrame(
        {subject: subjects, within: levels, dv: np.asarray(values, dtype=float)},
        index=pd.Index(lines, name="line"),
        columns=[subject, within, dv],
    )
    data.attrs["source"] = str(path)
    _check_duplicates(data, dv=dv, within=within, subject=subject)
    return data


def _read_records(reader, path: Path, wanted: dict[str, str]) -> tuple[list[int], list[str], list[str], list[float]]:
    """(line numbers, subjects, levels, values) of the data rows after the header; blank lines skipped."""
    lines: list[int] = []
    subjects: list[str] = []
    levels: list[str] = []
    values: list[float] = []
    try:
        header = next(reader, None)
        if header is None:
            raise AnalysisError(f"{path}: the file is empty (expected a header line)")
        header = [name.strip() for name in header]
        i_dv, i_w, i_s = _column_indices(header, path, wanted)
        dv, within, subject = wanted["--dv"], wanted["--within"], wanted["--subject"]
        for record in reader:
            line = reader.line_num
            if not record or all(not cell.strip() for cell in record):
                continue
            if len(record) != len(header):
                raise AnalysisError(f"{path}, line {line}: {len(record)} fields, but the header has {len(header)}")
            where = f"{path}, line {line}"
            subjects.append(_label(record[i_s], where, subject))
            levels.append(_label(record[i_w], where, within))
            values.append(_number(record[i_dv], where, dv))
            lines.append(line)
    except csv.Error as exc:
        raise AnalysisError(f"{path}, line {reader.line_num}: not valid CSV ({exc})") from exc
    return lines, subjects, levels, values


def _column_indices(header: list[str], path: Path, wanted: dict[str, str]) -> tuple[int, int, int]:
    """The positions of the --dv, --within and --subject columns in the header (each exactly once)."""
    for option, name in wanted.items():
        count = header.count(name)
        if count == 0:
            hint = ""
            if len(header) == 1 and any(sep in header[0] for sep in ";\t"):
                hint = " (the file looks semicolon- or tab-separated; give comma-separated CSV)"
            raise AnalysisError(
                f"{path}, line 1 (header): no column {name!r} (given as {option}); "
                f"the columns are: {', '.join(repr(h) for h in header)}{hint}"
            )
        if count > 1:
            raise AnalysisError(f"{path}, line 1 (header): column {name!r} appears {count} times")
    return header.index(wanted["--dv"]), header.index(wanted["--within"]), header.index(wanted["--subject"])


def validate_long(data: pd.DataFrame, *, dv: str, within: str, subject: str) -> pd.DataFrame:
    """Check a tidy DataFrame and return a clean copy with the columns ``[subject, within, dv]``.

    Subject and level become strings, ``dv`` becomes float (NaN = missing observation). The index and
    ``attrs`` are kept, so messages keep naming CSV lines for data from :func:`read_long_csv`.
    Raises :class:`AnalysisError` for a missing column, a missing subject or level, a value of ``dv``
    that is not a finite number, or a subject with the same level twice (naming both rows).
    """
    if not isinstance(data, pd.DataFrame):
        raise AnalysisError(f"expected a pandas DataFrame in long format, got {type(data).__name__}")
    wanted = {"dv": dv, "within": within, "subject": subject}
    _check_distinct(wanted)
    for role, name in wanted.items():
        if name not in data.columns:
            cols = ", ".join(repr(c) for c in data.columns)
            raise AnalysisError(f"no column {name!r} (the {role} column) in the data; the columns are: {cols}")
    out = pd.DataFrame(index=data.index.copy())
    out.attrs.update(data.attrs)
    for name in (subject, within):
        col = data[name]
        missing = col.isna()
        if missing.any():
            raise AnalysisError(f"{row_name(data, col.index[missing.argmax()])}, column {name!r}: missing value")
        out[name] = col.map(lambda v: str(v).strip())
        empty = out[name] == ""
        if empty.any():
            raise AnalysisError(f"{row_name(data, col.index[empty.argmax()])}, column {name!r}: empty value")
    out[dv] = _numeric_column(data, dv)
    _check_duplicates(out, dv=dv, within=within, subject=subject)
    return out[[subject, within, dv]]


def order_levels(observed: Sequence[str], levels: Sequence[str] | None = None, *, within: str) -> list[str]:
    """The order of the levels: ``levels`` if given, else N, CG-N, CG-V, CG-H when exactly those are
    the levels, else the order of first appearance in ``observed``.

    ``levels`` must name every observed level exactly once, and nothing else.
    """
    seen = list(dict.fromkeys(str(v) for v in observed))
    if levels is not None:
        given = [str(v).strip() for v in levels]
        dupes = sorted({v for v in given if given.count(v) > 1})
        if dupes:
            raise AnalysisError(f"the level order names {', '.join(map(repr, dupes))} more than once")
        unknown = [v for v in given if v not in seen]
        if unknown:
            raise AnalysisError(
                f"level(s) {', '.join(map(repr, unknown))} of the given order are not in column {within!r} "
                f"(its levels are: {', '.join(map(repr, seen))})"
            )
        absent = [v for v in seen if v not in given]
        if absent:
            raise AnalysisError(
                f"column {within!r} has level(s) {', '.join(map(repr, absent))} that the given order leaves out"
            )
        order = given
    elif set(seen) == set(PAPER_LEVELS) and len(seen) == len(PAPER_LEVELS):
        order = list(PAPER_LEVELS)
    else:
        order = seen
    if len(order) < 2:
        only = f" ({order[0]!r})" if order else ""
        raise AnalysisError(
            f"column {within!r} has only {len(order)} level{only}; a repeated-measures test needs at least 2"
        )
    return order


@dataclass(frozen=True)
class Design:
    """A one-way repeated-measures design ready for the tests.

    ``wide``: complete subjects only, one row per subject (index = subject, in order of first
    appearance), one column per level (in ``levels`` order). ``dropped``: the incomplete subjects and
    the levels each one lacks. ``notes``: human-readable remarks (dropped subjects, ...).
    """

    dv: str
    within: str
    subject: str
    levels: list[str]
    wide: pd.DataFrame
    dropped: dict[str, list[str]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.wide.shape[0])

    @property
    def k(self) -> int:
        return len(self.levels)


def prepare(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str,
    subject: str,
    levels: Sequence[str] | None = None,
    min_subjects: int = MIN_SUBJECTS,
) -> Design:
    """Validate a tidy table, order the levels and pivot to the complete-case wide table.

    The level order is ``levels`` if given, else the category order when ``within`` is a pandas
    Categorical, else :func:`order_levels`'s default.
    A subject that lacks a level, or whose value is missing (NaN) for a level, is dropped entirely
    (listwise deletion, as JASP, SPSS and pingouin do) and named in ``Design.dropped`` and in a note.
    Raises :class:`AnalysisError` when fewer than ``min_subjects`` complete subjects remain.
    """
    tidy = validate_long(data, dv=dv, within=within, subject=subject)
    if levels is None and isinstance(data[within].dtype, pd.CategoricalDtype):
        present = set(tidy[within])
        levels = [str(c) for c in data[within].cat.categories if str(c) in present]
    order = order_levels(tidy[within].tolist(), levels, within=within)
    subjects = list(dict.fromkeys(tidy[subject].tolist()))
    wide = tidy.pivot(index=subject, columns=within, values=dv).reindex(index=subjects, columns=order)
    wide.columns.name = within
    wide.index.name = subject
    incomplete = wide.isna().any(axis=1)
    dropped = {str(s): [lvl for lvl in order if pd.isna(wide.at[s, lvl])] for s in wide.index[incomplete]}
    notes: list[str] = []
    if dropped:
        described = "; ".join(f"{s} (no value for {', '.join(m)})" for s, m in dropped.items())
        notes.append(f"dropped {len(dropped)} incomplete subject(s): {described}")
    complete = wide.loc[~incomplete].astype(float)
    if complete.shape[0] < min_subjects:
        lost = f" after dropping {len(dropped)} incomplete subject(s)" if dropped else ""
        raise AnalysisError(
            f"only {complete.shape[0]} complete subject(s){lost}; the tests need at least {min_subjects} "
            f"subjects with a value of {dv!r} for every level of {within!r} ({', '.join(order)})"
        )
    return Design(dv=dv, within=within, subject=subject, levels=order, wide=complete, dropped=dropped, notes=notes)


def to_long(wide: pd.DataFrame, *, dv: str = "dv", within: str = "within", subject: str = "subject") -> pd.DataFrame:
    """The long-format table of a wide (subjects × levels) table, levels in column order."""
    long = wide.rename_axis(index=subject, columns=within).melt(ignore_index=False, value_name=dv).reset_index()
    return long[[subject, within, dv]]


# -- helpers -----------------------------------------------------------------------------------------


def _check_distinct(wanted: dict[str, str]) -> None:
    names = list(wanted.values())
    if len(set(names)) < len(names):
        roles = ", ".join(f"{k} {v!r}" for k, v in wanted.items())
        raise AnalysisError(
            f"the dependent variable, within factor and subject must be three different columns ({roles})"
        )


def _label(raw: str, where: str, column: str) -> str:
    text = raw.strip()
    if not text:
        raise AnalysisError(f"{where}, column {column!r}: empty value")
    return text


def _number(raw: str, where: str, column: str) -> float:
    text = raw.strip()
    if text in MISSING_TOKENS:
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise AnalysisError(f"{where}, column {column!r}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise AnalysisError(f"{where}, column {column!r}: {text!r} is not a finite number")
    return value


def _numeric_column(data: pd.DataFrame, name: str) -> pd.Series:
    col = data[name]
    if pd.api.types.is_bool_dtype(col):
        raise AnalysisError(f"column {name!r} holds true/false values, not numbers")
    if pd.api.types.is_numeric_dtype(col):
        values = col.astype(float)
    else:
        parsed = []
        for label, raw in col.items():
            if raw is None or (not isinstance(raw, str) and bool(pd.isna(raw))):
                parsed.append(math.nan)
            elif isinstance(raw, bool | np.bool_):
                raise AnalysisError(f"{row_name(data, label)}, column {name!r}: {raw!r} is not a number")
            elif isinstance(raw, int | float | np.integer | np.floating):
                parsed.append(float(raw))
            else:
                parsed.append(_number(str(raw), row_name(data, label), name))
        values = pd.Series(parsed, index=col.index, dtype=float)
    bad = ~np.isfinite(values.to_numpy()) & values.notna().to_numpy()
    if bad.any():
        label = values.index[bad.argmax()]
        raise AnalysisError(f"{row_name(data, label)}, column {name!r}: {values[label]!r} is not a finite number")
    return values


def _check_duplicates(data: pd.DataFrame, *, dv: str, within: str, subject: str) -> None:
    dup = data.duplicated(subset=[subject, within], keep="first").to_numpy()
    if dup.any():
        pos = int(dup.argmax())
        s, lvl = data[subject].iloc[pos], data[within].iloc[pos]
        same = ((data[subject] == s) & (data[within] == lvl)).to_numpy()
        first = int(same.argmax())
        first_name = row_name(data, data.index[first]).rsplit(", ", 1)[-1]
        raise AnalysisError(
            f"{row_name(data, data.index[pos])}, column {within!r}: subject {s!r} has level {lvl!r} a second "
            f"time (first at {first_name}); give one value of {dv!r} per subject and level (for example "
            f"the mean of repeated trials)"
        )
