"""The trial file: the MCAP contract (topics, schemas, payloads), the writer with salvage, the reader and
the metrics. The only part of ``experiment`` that ``analysis`` imports."""
