"""Evaluation: trajectory metrics (evo formats), reconstruction metrics against the true mesh, coverage, reports."""
