"""navstudy.analysis: logs -> tidy tables -> repeated-measures statistics -> figures -> report.

Nothing here imports the controller (``experiment``); the analysis reads tables and MCAP files only.

Repeated-measures statistics of one dependent variable (one within factor, one subject column):

* :mod:`analysis.stats.tables` — CSV loading and validation of tidy tables, level order, complete-case pivot;
* :mod:`analysis.stats.transforms` — none / arcsine (arcsin √x) / square root, with domain checks;
* :mod:`analysis.stats.descriptives` — n, mean, SD, 95 % t-interval; Shapiro–Wilk per level;
* :mod:`analysis.stats.rm_anova` — Mauchly's test, the ANOVA, Greenhouse–Geisser and Huynh–Feldt corrections;
* :mod:`analysis.stats.posthoc` — Bonferroni-adjusted paired t-tests with Cohen's d_z;
* :mod:`analysis.stats.nonparametric` — Friedman's test, Bonferroni-adjusted Wilcoxon pairs;
* :mod:`analysis.stats.apa` — APA-style result lines;
* :mod:`analysis.stats.summary` — all of the above as one result / JSON-ready dict (``report_dict``);
* :mod:`analysis.stats.render`, :mod:`analysis.cli` — the ``navstudy anova`` command.

The study report of a data folder (``navstudy report DATA``):

* :mod:`analysis.logread` — fast reading of the analysed topics of a trial log (falls back to
  ``experiment.log.recording.read_trial`` for anything unusual);
* :mod:`analysis.report.trial_table` — every trial's metrics recomputed from the logged messages, cross-checked
  against ``/trial/outcome``; the latest complete attempt per participant × scenario × condition; the
  files not analysed and why;
* :mod:`analysis.report.questionnaires` — ratings and preferred conditions from the registry;
* :mod:`analysis.report.figures` — the paper's figures (means and CIs with Bonferroni brackets, λ_min(P⁻¹)
  over time, tiles real vs estimated, preferences);
* :mod:`analysis.report.build` — ``build_report``: HTML, results.json, CSVs, LaTeX.

Errors a user can fix are :class:`analysis.errors.AnalysisError`.
"""
