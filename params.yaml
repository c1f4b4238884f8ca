# Composed from params/ by `ropose compose` (or `dvc exp run`); edit params/, not this file.
run:
  profile: default
  seed: 0
  device: auto
  cache_gb: 8.0
  threads: auto
mlflow:
  experiment: ropose
sim:
  robot: ur10
  renderer: tiny
  workers: 2
  intrinsics:
    width: 640
    height: 480
    fx: 525.0
    fy: 525.0
    cx: 319.5
    cy: 239.5
    distortion: []
  cameras_per_scene: 1
  splits:
    train: 4000
    val: 400
    test: 600
  camera:
    radius:
    - 2.0
    - 6.0
    polar:
    - 0.3
    - 1.65
    azimuth:
    - 0.0
    - 6.283185307179586
    lookat_height: 0.5
    lookat_offset: 1.0
    random_roll: true
    min_joints_in_view: 5
    max_tries: 200
    near: 0.05
    far: 50.0
  humans:
    count:
    - 0
    - 2
    distance:
    - 1.2
    - 3.5
    height:
    - 1.55
    - 1.95
    girth:
    - 0.85
    - 1.25
    motions:
      walk: 3.0
      run: 1.0
      punch: 2.0
      kick: 1.0
      dance_a: 1.0
      dance_b: 1.0
      jump: 1.0
      spin: 1.0
      getup_faceup: 1.0
      getup_facedown: 1.0
      crawl: 0.5
    random_pose: 0.15
    pose_noise: 0.15
    pose_scale: 1.0
    max_tries: 30
  sequences:
    count: 4
    frames: 200
    segment_frames:
    - 15
    - 40
    dwell_frames:
    - 0
    - 8
    waypoint_range: 1.5
    max_joint_step: 0.12
    fps: 10.0
    walkers:
    - 0
    - 2
    walk_distance:
    - 1.8
    - 3.5
  appearance:
    robot_rgba:
    - 0.78
    - 0.8
    - 0.84
    - 1.0
    human_rgba:
    - 0.8
    - 0.72
    - 0.64
    - 1.0
    background_rgb:
    - 0
    - 177
    - 64
    random_colors: 0.5
    human_clothes: 1.0
    hair: 0.9
    face: true
    textures: 8
    texture_probability: 0.25
    mesh_materials: 0.3
    material_jitter: 0.15
    shadows: 0.5
    light_direction:
    - 0.4
    - -0.3
    - 1.0
    light_ambient_default: 0.6
    light_diffuse_default: 0.35
    light_specular_default: 0.05
    random_light: true
    light_ambient:
    - 0.45
    - 0.75
    light_diffuse:
    - 0.2
    - 0.6
    light_specular:
    - 0.0
    - 0.3
    excluded_hue_deg:
    - 60.0
    - 180.0
  distractors:
    count:
    - 0
    - 3
  mounts:
    probability: 0.5
  occlusion_tolerance_m: 0.12
  occlusion_window_px: 2
  floor_clearance_m: 0.02
  self_collision: true
  write_masks: true
composite:
  workers: 2
  foreground: mask
  chroma:
    hsv_low:
    - 35
    - 60
    - 40
    hsv_high:
    - 85
    - 255
    - 255
    soft_edge_px: 1.0
    despill: true
    speck_px: 4
  backgrounds:
    folder: null
    procedural: true
    folder_weight: 0.5
    package_photos: 0.5
    scale:
    - 1.0
    - 1.6
  clutter:
    probability: 0.3
    split_probability:
      train: 0.7
    count:
    - 1
    - 2
    scale:
    - 0.5
    - 1.2
    front_probability: 0.4
  photometric:
    brightness:
    - -0.15
    - 0.15
    contrast:
    - 0.75
    - 1.3
    saturation:
    - 0.7
    - 1.3
    hue_shift_deg:
    - -10.0
    - 10.0
    blur_sigma:
    - 0.0
    - 1.2
    noise_std:
    - 0.0
    - 6.0
    jpeg_quality:
    - 40
    - 95
    p: 0.8
  sheet_frames: 16
pose:
  model:
    backbone: resnet18
    num_joints: 7
    background_map: true
    deconv_channels: 128
    deconv_layers: 3
    input_size:
    - 224
    - 160
    pretrained_weights: models/detector/backbone.pt
    skips: true
  data:
    category: robot
    sigma: 2.0
    box_enlarge: 0.2
    detection_enlarge: 0.1
    min_visible: 2
    augment:
      enabled: true
      scale: 0.1
      rotation_deg: 180.0
      translation: 0.1
      flip: 0.5
    photometric: null
    skip_unreadable: false
  train:
    epochs: 20
    batch_size: 32
    optimizer: adam
    lr: 0.001
    lr_schedule: exponential
    lr_decay: 0.1
    momentum: 0.9
    weight_decay: 0.0
    workers: 2
    bf16: true
    channels_last: true
    grad_clip: null
    foreground_weight: 20.0
    keep: best
  decode:
    upsample: bicubic
    upsample_to: input
    refine: dark
    dark_blur_sigma: 1.0
    threshold: 0.7
    flip_test: true
    rotate_test: true
pose_person:
  model:
    num_joints: 15
    facing_map: true
    sides: viewer
  data:
    min_visible: 4
    facing_joints:
    - pelvis
    - neck
    - right_shoulder
    - left_shoulder
    flip_pairs:
    - - right_shoulder
      - left_shoulder
    - - right_elbow
      - left_elbow
    - - right_wrist
      - left_wrist
    - - right_hip
      - left_hip
    - - right_knee
      - left_knee
    - - right_ankle
      - left_ankle
detector:
  model:
    family: fcos_resnet18
    input_size:
    - 288
    - 384
    fpn_channels: 128
    head_convs: 2
    score_threshold: 0.3
    nms_iou: 0.5
    max_detections: 20
    flip_test: true
    test_scales:
    - 1.1111
    - 1.2222
    pretrained_backbone: null
  data:
    min_box_side: 2.0
    skip_unreadable: false
    augment:
      enabled: true
      scale: 0.25
      translation: 0.1
      flip: 0.5
  train:
    epochs: 18
    batch_size: 8
    optimizer: adamw
    lr: 0.001
    lr_schedule: cosine
    lr_decay: 0.12
    warmup_steps: 100
    momentum: 0.9
    weight_decay: 0.0001
    grad_clip: 10.0
    freeze: none
    tune_threshold: true
    keep: best
    workers: 2
    bf16: true
    channels_last: true
calibrate:
  pnp:
    max_points: 1000
    min_spacing_m: 0.0
    min_confidence: 0.0
    ransac_px: 8.0
    ransac_iterations: 500
    confidence_bands: 4
    bootstrap: 50
  frames:
  - 1
  - 5
  - 10
  - 20
  - 50
  - 100
  noise_px:
  - 0.5
  - 1.0
  - 2.0
  - 4.0
  trials: 20
  flag_rmse_px: 5.0
  flag_position_std_m: 0.05
  tag:
    family: 36h11
    id: 0
    size_m: 0.2
    margin_m: 0.025
    link: tool0
    offset_m: 0.004
  distortion:
    coefficients:
    - -0.3
    - 0.08
    - 0.0
    - 0.0
    - 0.0
label_recording:
  robot: ur10
  max_gap_s: 0.02
  near: 0.05
  far: 50.0
  occlusion_tolerance_m: 0.12
  occlusion_window_px: 2
crossings:
  sequences: 2
  scale:
  - 0.8
  - 1.0
  sweeps: 1.0
  margin: 0.35
track:
  similarity_threshold: 0.65
  angle_weight: 0.5
  iou_weight: 0.25
  min_pairs: 3
  gate: 3.0
  keypoint_score: 0.5
  assignment: greedy
  iou_fallback: 0.2
  overlap_veto: null
  confirm_hits: 2
  max_missed: 10
  max_predicted: 10
  reid_threshold: 0.8
  reid_frames: 100
  history: 10
  decay: 0.3
  method: kalman
  box_enlarge: 0.2
app:
  detector_views: single
  pose_views: single
  min_scores: {}
  tracking: true
  tracking_first: false
  redetect_every: 10
  track_confidence: 0.5
  min_joints: 3
  min_pose_score: 0.7
  referee_joints: 12
  referee_margin: 0.1
  cover_iou: 0.5
  refit_enlarge: null
  bf16: true
  runtime: auto
  int8: false
  calibration_frames: 16
  int8_check_every: 64
  int8_drift: 0.025
  int8_recalibrations: 2
  pipeline: false
track_bench:
  noise_sigma: 0.5
  noise_clip_px: 40.0
  p_invisible: 0.1
  p_missed: 0.1
  box_jitter: 0.03
  decays:
  - -0.5
  - -0.2
  - 0.0
  - 0.1
  - 0.2
  - 0.3
  - 0.5
  - 0.8
  - 1.2
  - 2.0
  tsne_samples: 1500
  negative_pairs: 3000
  recover_iou: 0.5
shift:
  sim:
    appearance:
      mesh_materials: 1.0
      random_colors: 0.0
      texture_probability: 0.0
      light_ambient:
      - 0.25
      - 0.45
  composite: {}
  photos: true
finetune:
  domain:
    sim:
      splits: {}
      sequences:
        count: 12
        frames: 50
      camera:
        radius:
        - 6.0
        - 9.0
      appearance:
        light_ambient:
        - 0.3
        - 0.5
    composite:
      clutter:
        probability: 0.0
        split_probability: {}
    mining_sequences: 8
  mining:
    min_joints: 5
    keypoint_score: 0.5
    box_enlarge: 0.075
    min_box_side: 8.0
    max_inside: 0.5
    every: 1
    referee_joints: 12
    referee_margin: 0.1
  original_share: 1.0
  curve_epochs: 5
  train:
    epochs: 3
    batch_size: 8
    optimizer: sgd
    lr: 1.0e-05
    lr_decay: 0.0
    momentum: 0.0
    freeze: backbone
    workers: 2
