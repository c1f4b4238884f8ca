"""Accuracy measures on arrays (PCK and pixel errors of keypoints; IoU, AP, F1 of boxes): no models inside."""
