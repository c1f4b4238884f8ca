"""The streaming application (`ropose run`): sources, per-frame detection, pose and tracking, outputs."""
