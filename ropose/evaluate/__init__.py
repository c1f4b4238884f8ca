"""Metrics and plots: keypoints (PCK, pixel errors), later boxes and tracks."""
