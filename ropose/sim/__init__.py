"""Simulated data generation with pybullet: scene, planning (joints, humans, cameras), labels, recorder."""
