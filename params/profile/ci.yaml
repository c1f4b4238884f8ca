# @package _global_
# Tiny: the whole DAG in minutes on 2 CPU cores; proves every stage runs and learns something.
run:
  profile: ci
sim:
  intrinsics: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5, distortion: []}
  # train 300 (was 400): the ci DAG 12 % shorter under the AVX2 cap, every assertion held (docs/experiments.md);
  # val 48, not 16: the detector's score cut is tuned on it
  splits: {train: 300, val: 48, test: 60}
  camera:
    radius: [2.0, 4.0]
  humans:
    count: [0, 2]                 # enough people near the arm for the person network to learn from
    distance: [1.2, 2.5]
  appearance:
    # hair and face off: the ci frames as before hair came (2026-12-24); with hair the 7-epoch ci detector
    # found none of seq_0's robot (test AP50 0.33 as before) and the run test needs some (docs/experiments.md)
    hair: 0.0
    face: false
    mesh_materials: 0.0           # the default's looks and photos off too: the ci frames stay as they were
    shadows: 0.0
  distractors: {count: [0, 0]}
  mounts: {probability: 0.0}
  sequences:
    count: 1
    frames: 30
    walkers: [1, 1]
pose:
  model:
    input_size: [128, 96]
    deconv_channels: 128
  train:                            # sized for a 2-core CPU without bf16 (docs/experiments.md, issue 28)
    epochs: 8
    batch_size: 16
    lr: 0.003
    lr_schedule: cosine
    keep: last                      # val's few crops cannot rank epochs
pose_person:
  model:
    facing_map: false   # the ci people have no face (sim.appearance.face) and 6 epochs learn no front and back
    sides: body         # viewer sides need the facing map
  train:
    epochs: 6
detector:
  model:
    input_size: [160, 224]
    fpn_channels: 64
    score_threshold: 0.2
    flip_test: false                # one view: six test-time views cost the ci DAG ~110 s (issue 28)
    test_scales: []
  train:
    epochs: 7
    batch_size: 8
    lr: 0.003
    lr_schedule: cosine
    warmup_steps: 20
    keep: last
composite:
  backgrounds: {package_photos: 0.0}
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
  curve_epochs: 3                   # the curve to the kept epoch only: epochs 4-5 and their evaluations cost ~22 s
app:
  referee_joints: null              # the ci person network, trained for minutes, calls robots people (docs/app.md)
