"""Evaluating trained models on datasets (pose with baselines, detector recall groups) and the report plots."""
