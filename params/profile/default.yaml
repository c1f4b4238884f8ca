# @package _global_
# What a plain `dvc repro` runs: the whole DAG in about 160 min on a 2-core bf16 CPU (docs/pipeline.md).
run:
  profile: default
