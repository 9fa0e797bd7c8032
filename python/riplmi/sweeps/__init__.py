"""Robustness sweeps: the spec and its samplers, the local and Ray engines, the Parquet dataset,
robustness maps."""
