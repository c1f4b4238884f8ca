# @package _global_
# What a plain `dvc repro` runs: the whole DAG in about an hour and a half on a 2-core bf16 CPU (see the README).
run:
  profile: default
