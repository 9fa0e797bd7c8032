"""Shared plumbing below every stage: argument checks and limits, output directories and
atomic writes, the BLAS thread pin."""
