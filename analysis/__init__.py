"""navstudy.analysis: logs -> tidy tables -> repeated-measures statistics -> figures -> report.

Nothing here imports the controller: from ``experiment`` the analysis imports only ``experiment.log``
(the trial files and their metrics) and the protocol loader. Two subpackages, one way round:

* :mod:`analysis.stats` — the repeated-measures statistics of one dependent variable (tables,
  transforms, descriptives, multiple comparisons, rm_anova, posthoc, nonparametric, apa, the summary
  ``report_dict``, its text rendering); layered, see its docstring;
* :mod:`analysis.report` — the study report of a data folder (trial table, questionnaires, figures,
  the page's words, HTML and LaTeX from jinja2 templates, ``build_report``), built on the statistics.

At the top: :mod:`analysis.cli` (the ``navstudy anova`` and ``navstudy report`` commands) and
:mod:`analysis.errors` (:class:`~analysis.errors.AnalysisError`, the errors a user can fix). The layers,
checked by import-linter: cli → report → stats → errors; report never imported by stats.
"""
