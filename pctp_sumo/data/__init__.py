"""Data pipeline: AV2-layout reader → per-scenario features → on-disk cache → batches."""
