"""Glue every stage shares: params.yaml -> pydantic, the MLflow run, paths, progress; the `ropose` CLI."""
