"""navstudy.participants: the design side of a study — who does what, in which order, and what was done.

* :mod:`participants.study` — the study protocol (``protocols/study.toml``) as a frozen dataclass;
* :mod:`participants.counterbalance` — Williams squares / seeded random orders, balance report, seeds;
* :mod:`participants.registry` — the SQLite registry ``DATA/registry.sqlite`` (participants, plans,
  trial attempts, questionnaires): a package, its schema and migrations apart from its queries; only
  navstudy's registries are opened (``PRAGMA application_id`` 0x4E565354), backups before each session;
* :mod:`participants.pseudonyms` — :func:`~participants.pseudonyms.validate_pseudonym`, the one check of a
  pseudonym;
* :mod:`participants.check` — ``navstudy participants check``: integrity, and registry against trial files;
* :mod:`participants.session` — :func:`~participants.session.run_session`, resumable after a crash,
  with the trial runner passed in as a callable;
* :mod:`participants.questionnaire` — terminal, CSV and simulated answers;
* :mod:`participants.export` — tidy CSV tables;
* :mod:`participants.cli` — ``navstudy participants|plan|questionnaire`` and helpers for ``session``.
"""
