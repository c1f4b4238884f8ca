"""Kinematic-chain tracking: pose descriptors, similarity, assignment, motion prediction (thesis 4.2)."""
