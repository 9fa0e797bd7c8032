"""The validation suite: the scenario matrix, delay margins, the report of a run."""
