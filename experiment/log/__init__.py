"""The trial file — the only part of ``experiment`` that ``analysis`` imports.

* :mod:`~experiment.log.format`: the MCAP contract (topics, schemas, metadata, payload builders, the JSON
  encoding, payload validation with ``jsonschema``, the ``.partial`` file name);
* :mod:`~experiment.log.writer`: ``TrialWriter`` (never overwrites, flushes a chunk every simulated second);
* :mod:`~experiment.log.reader`: the one reader (``read_trial``, ``salvage``, ``read_log``), CRC-checked,
  salvaging cut and damaged files; what it returns is in :mod:`~experiment.log.trial_log`;
* :mod:`~experiment.log.metrics`: a trial's metrics, computed from its messages.
"""
