"""Metrics (Table III), figures (Figs. 5 to 7), logs on disk."""
