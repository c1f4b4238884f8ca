"""ropose: keypoint-based pose estimation of industrial robot arms and the people beside them.

The library knows nothing of DVC, Hydra or MLflow: pydantic configs and plain data in, results out.
"""

__version__ = "0.1.0"
