# @package _global_
# Tiny: the whole DAG in minutes on 2 CPU cores; proves every stage runs and learns something.
run:
  profile: ci
sim:
  intrinsics: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5, distortion: []}
  splits: {train: 48, val: 12, test: 12}
  humans:
    count: [0, 1]
  sequences:
    count: 1
    frames: 30
