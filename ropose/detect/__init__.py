"""The robot and person pre-detector (thesis 3.3.5): torchvision detection models trained from scratch."""
