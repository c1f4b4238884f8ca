"""Camera calibration from robot keypoints (thesis 3.4): forward kinematics, PnP, evaluation."""
