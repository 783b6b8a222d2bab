"""The study report of a data folder (``navstudy report DATA``), built on :mod:`analysis.stats`.

* :mod:`~analysis.report.trial_table` — every trial's metrics recomputed from the logged messages;
* :mod:`~analysis.report.questionnaires` — ratings and preferred conditions from the registry;
* :mod:`~analysis.report.figures` — the paper's figures;
* :mod:`~analysis.report.build` — :func:`~analysis.report.build.build_report`, writing every file.

(Imported one module at a time: this package's ``__init__`` imports nothing, so the ``navstudy``
commands that need only the trial table do not load matplotlib.)
"""
