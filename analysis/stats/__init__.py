"""Repeated-measures statistics of one dependent variable (one within factor, one subject column).

Layers, lowest first; a module imports only from the layers below it (checked by import-linter):

1. :mod:`~analysis.stats.tables` — CSV loading and validation of tidy tables, level order, complete-case pivot;
2. :mod:`~analysis.stats.transforms` (none / arcsine / square root), :mod:`~analysis.stats.descriptives`
   (n, mean, SD, 95 % t-interval, Shapiro–Wilk), :mod:`~analysis.stats.multiple` (pairs of levels,
   Bonferroni);
3. :mod:`~analysis.stats.rm_anova` (Mauchly, the ANOVA, Greenhouse–Geisser and Huynh–Feldt),
   :mod:`~analysis.stats.posthoc` (paired t-tests, Cohen's d_z), :mod:`~analysis.stats.nonparametric`
   (Friedman, Wilcoxon pairs);
4. :mod:`~analysis.stats.apa` — APA-style result lines;
5. :mod:`~analysis.stats.summary` — all of the above as one result / JSON-ready dict (``report_dict``);
6. :mod:`~analysis.stats.render` — that result as text (the ``navstudy anova`` command's output).

Nothing here imports :mod:`analysis.report` (the study report builds on these, never the reverse).
"""
