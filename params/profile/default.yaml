# @package _global_
# What a plain `dvc repro` runs: the whole DAG in about an hour on a 2-core CPU.
run:
  profile: default
