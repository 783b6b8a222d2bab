"""Variance-stabilising transforms applied to the dependent variable before the tests.

* ``"none"``: the values as they are.
* ``"arcsine"``: arcsin(√x), for proportions x in [0, 1] (the paper's normalised completion time =
  time ÷ time limit); result in radians, in [0, π/2].
* ``"sqrt"``: √x, for non-negative values (the paper's 0–10 Likert ratings).

A value outside the domain is an error that names the row and the column; missing values (NaN) stay
missing.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from analysis.stats.tables import row_name

#: The accepted transform names and what the report says about the analysed data.
TRANSFORMS: dict[str, str] = {
    "none": "untransformed",
    "arcsine": "arcsine-transformed (arcsin of the square root)",
    "sqrt": "square-root-transformed",
}


def check_transform(kind: str) -> str:
    """Return ``kind`` if it names a transform, else raise :class:`AnalysisError`."""
    if kind not in TRANSFORMS:
        raise AnalysisError(f"unknown transform {kind!r}; choose one of: {', '.join(TRANSFORMS)}")
    return kind


def transform_values(values: np.ndarray | pd.Series, kind: str) -> np.ndarray:
    """The transformed values (no domain check: see :func:`apply_transform` for the checked version)."""
    x = np.asarray(values, dtype=float)
    check_transform(kind)
    if kind == "arcsine":
        return np.arcsin(np.sqrt(x))
    if kind == "sqrt":
        return np.sqrt(x)
    return x.copy()


def apply_transform(data: pd.DataFrame, dv: str, kind: str) -> pd.DataFrame:
    """A copy of the tidy table ``data`` with column ``dv`` transformed by ``kind``.

    Raises :class:`AnalysisError` naming the first offending row (CSV line for data read by
    :func:`analysis.stats.tables.read_long_csv`) and how many others there are, for a value outside [0, 1]
    (arcsine) or a negative value (sqrt).
    """
    check_transform(kind)
    if dv not in data.columns:
        raise AnalysisError(f"no column {dv!r} to transform")
    out = data.copy()
    out.attrs.update(data.attrs)
    x = pd.to_numeric(data[dv], errors="raise").astype(float)
    if kind == "arcsine":
        bad = ((x < 0) | (x > 1)).to_numpy()
        rule = "is outside [0, 1]; the arcsine transform is for proportions (for example time ÷ time limit)"
    elif kind == "sqrt":
        bad = (x < 0).to_numpy()
        rule = "is negative; the square-root transform needs values ≥ 0"
    else:
        bad = np.zeros(len(x), dtype=bool)
        rule = ""
    if bad.any():
        pos = int(bad.argmax())
        others = int(bad.sum()) - 1
        more = f" (and {others} more row{'s' if others > 1 else ''})" if others else ""
        raise AnalysisError(f"{row_name(data, data.index[pos])}, column {dv!r}: {x.iloc[pos]:g} {rule}{more}")
    out[dv] = transform_values(x, kind)
    return out
