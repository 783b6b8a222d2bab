"""Equal values whose mean is not exact in floating point (15 × 4 copies of √3) have no variance: the
ANOVA and the paired t-tests must call that undefined, not test the rounding noise of the mean."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.stats.posthoc import posthoc_ttests
from analysis.stats.rm_anova import rm_anova


def _tidy(wide: np.ndarray) -> pd.DataFrame:
    n, k = wide.shape
    return pd.DataFrame({"subject": np.repeat(np.arange(n), k), "level": np.tile([f"c{j}" for j in range(k)], n),
                         "y": wide.reshape(-1)})


def test_equal_values_with_an_inexact_mean_have_no_anova():
    y = np.full((15, 4), math.sqrt(3.0))
    assert ((y - y.mean()) ** 2).sum() > 0.0  # the rounding noise the old check let through
    with pytest.raises(AnalysisError, match="are equal"):
        rm_anova(_tidy(y), dv="y", within="level", subject="subject")


def test_equal_nonzero_differences_have_no_t_test():
    wide = np.column_stack([np.full(15, math.sqrt(3.0)), np.zeros(15)])  # every difference is √3
    d = wide[:, 0] - wide[:, 1]
    assert d.std(ddof=1) > 0.0  # the rounding noise the old check let through
    table = posthoc_ttests(_tidy(wide), dv="y", within="level", subject="subject")
    assert math.isnan(table.loc[0, "t"]) and math.isnan(table.loc[0, "p_unc"])
