# @package _global_
# Tiny: the whole DAG in minutes on 2 CPU cores; proves every stage runs and learns something.
run:
  profile: ci
sim:
  intrinsics: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5, distortion: []}
  splits: {train: 400, val: 16, test: 60}
  camera:
    radius: [2.0, 4.0]
  humans:
    count: [0, 2]                 # enough people near the arm for the person network to learn from
    distance: [1.2, 2.5]
  sequences:
    count: 1
    frames: 30
    walkers: [1, 1]
pose:
  model:
    input_size: [128, 96]
    deconv_channels: 256            # the thesis's width (why not 128 here: docs/experiments.md)
  train:
    epochs: 16
    batch_size: 16
    lr: 0.002
    lr_decay: 0.03
detector:
  model:
    input_size: [192, 256]
    fpn_channels: 64
    score_threshold: 0.2
  train:
    epochs: 14                      # 12 before the ci sim had people near the arm in most frames
    batch_size: 8
    lr: 0.002
    lr_schedule: exponential        # what the ci suite's thresholds were measured with
    lr_decay: 0.05
    warmup_steps: 20
composite:
  clutter:
    split_probability: {train: 0.3}  # what the ci suite's thresholds were measured with
finetune:
  domain:
    sim:
      splits: {}
      sequences: {count: 4, frames: 60}
      camera: {radius: [4.0, 5.5]}
      humans: {count: [0, 0]}       # the ci networks take a humanoid for an arm (reports/finetune/mined.png)
      appearance: {light_ambient: [0.3, 0.5]}
    mining_sequences: 3
