# @package _global_
# Thesis scale, for a GPU machine: 1280x720 cameras, the thesis's sampling ranges.
run:
  profile: full
sim:
  workers: 8
  renderer: auto        # EGL on a GPU machine
  intrinsics: {width: 1280, height: 720, fx: 920.0, fy: 920.0, cx: 639.5, cy: 359.5, distortion: []}
  splits: {train: 40000, val: 2000, test: 4000}
  camera:
    radius: [2.0, 8.0]
    lookat_offset: 2.0
    min_joints_in_view: 4
  sequences:
    count: 12
    frames: 500
pose:
  model:
    backbone: resnet50  # the thesis model at 256x192 (with lateral skips; skips: false is the thesis's exact head)
    pretrained_weights: null  # the detector's backbone is a ResNet34 here: another depth
    input_size: [256, 192]
    deconv_channels: 256
  train:
    epochs: 140
    batch_size: 64
    workers: 8
detector:
  model:
    family: fcos_resnet34
    input_size: [512, 896]
    fpn_channels: 256
    head_convs: 4
  train:
    epochs: 60
    batch_size: 16
    workers: 8
