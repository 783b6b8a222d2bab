"""The study report of a data folder (``navstudy report DATA``), built on :mod:`analysis.stats`.

Layers, lowest first (a module imports only from the layers below it; checked by import-linter):

1. :mod:`~analysis.report.trial_table` — every trial's metrics recomputed from the logged messages;
2. :mod:`~analysis.report.questionnaires` (ratings and preferences from the registry),
   :mod:`~analysis.report.measures` (what is tested, what things are called);
3. :mod:`~analysis.report.results` (every test, results.json), :mod:`~analysis.report.figures` (the
   paper's figures, matplotlib);
4. :mod:`~analysis.report.study_figures` — every figure of a study, saved as PNG and SVG;
5. :mod:`~analysis.report.text` — the words and table cells of the page;
6. :mod:`~analysis.report.page` (report.html), :mod:`~analysis.report.latex` (results.tex), both from
   the jinja2 templates in ``templates/`` (package data);
7. :mod:`~analysis.report.build` — :func:`~analysis.report.build.build_report`, writing every file.

This ``__init__`` imports nothing, so a command that needs only the trial table does not load matplotlib.
"""
