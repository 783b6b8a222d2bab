"""Multiple comparisons: the pairs of levels compared and the Bonferroni adjustment of their p-values
(shared by the paired t-tests of :mod:`analysis.stats.posthoc` and the Wilcoxon pairs of
:mod:`analysis.stats.nonparametric`)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np


def bonferroni(p: Sequence[float]) -> np.ndarray:
    """Bonferroni-adjusted p-values: min(1, m · p) with m = the number of p-values (NaN stays NaN)."""
    arr = np.asarray(p, dtype=float)
    return np.minimum(arr * arr.size, 1.0)


def pairs(levels: Sequence[str]) -> list[tuple[str, str]]:
    """All pairs (a, b) of levels, a before b in the given order."""
    return list(itertools.combinations(levels, 2))
