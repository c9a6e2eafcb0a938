"""Metrics (Table III), the verdict against the paper, and the log on disk (schema, I/O)."""
