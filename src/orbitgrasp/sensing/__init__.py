"""Sensing: what the servicer learns from its sensors (measurement models, estimators)."""
