# The ropose DAG. Every stage runs `ropose <stage>`: the same function as the CLI.
# params.yaml is composed from params/ (Hydra); `dvc exp run -S profile=ci` picks a profile.
stages:
  sim:
    cmd: ropose sim
    deps:
      - ropose/sim
      - ropose/dataset
      - ropose/structures.py
      - ropose/geometry.py
      - stages/sim.py
    params:
      - run.seed
      - sim
    outs:
      # persist: an interrupted run resumes from the frames already written (same settings only)
      - data/sim:
          persist: true
    metrics:
      - reports/sim/metrics.json:
          cache: false

  composite:
    cmd: ropose composite
    deps:
      - data/sim
      - ropose/composite
      - ropose/dataset
      - ropose/draw.py
      - stages/composite.py
    params:
      - run.seed
      - composite
    outs:
      - data/composite:
          persist: true
    metrics:
      - reports/composite/metrics.json:
          cache: false
    plots:
      - reports/composite/sheets:
          cache: false
