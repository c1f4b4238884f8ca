# Root of the Hydra config tree. `ropose compose --profile NAME` (or `dvc exp run -S profile=NAME`)
# composes it into params.yaml, which every stage reads. Profiles override sizes, never code paths.
defaults:
  - _self_
  - profile: default

run:
  profile: default
  seed: 0
  device: auto          # auto | cpu | cuda
  cache_gb: 8.0         # decoded training frames kept in memory up to this size (0: decode every time)
  threads: auto         # torch's CPU threads: auto = the cores this process may use (taskset narrows it)

mlflow:
  experiment: ropose

sim:
  robot: ur10           # any key of ropose.sim.robots.ROBOTS (ur10, ur5, ur3)
  renderer: tiny        # tiny (CPU, measured fastest here) | egl | auto: EGL where its plugin loads, else tiny
  workers: 2
  intrinsics: {width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, distortion: []}
  cameras_per_scene: 1
  splits: {train: 4000, val: 400, test: 600}
  camera:
    radius: [2.0, 6.0]          # m, around the robot base (thesis: 2-8)
    polar: [0.3, 1.65]          # rad from +z
    azimuth: [0.0, 6.283185307179586]
    lookat_height: 0.5          # m above the base
    lookat_offset: 1.0          # m, max per axis (thesis: 2.0)
    random_roll: true
    min_joints_in_view: 5
    max_tries: 200
    near: 0.05
    far: 50.0
  humans:
    count: [0, 2]
    distance: [1.2, 3.5]
    height: [1.55, 1.95]
    girth: [0.85, 1.25]         # torso and limb thickness: 3 builds x 3 heights
    # a person's pose: a random frame of a motion-capture clip (pybullet_data's DeepMimic clips of this humanoid)
    motions: {walk: 3.0, run: 1.0, punch: 2.0, kick: 1.0, dance_a: 1.0, dance_b: 1.0, jump: 1.0, spin: 1.0,
              getup_faceup: 1.0, getup_facedown: 1.0, crawl: 0.5}
    random_pose: 0.15           # else random joint angles within limits (scaled by pose_scale)
    pose_noise: 0.15            # rad each clip joint may turn more
    pose_scale: 1.0
    max_tries: 30
  sequences:
    count: 4
    frames: 200
    segment_frames: [15, 40]
    dwell_frames: [0, 8]
    waypoint_range: 1.5
    max_joint_step: 0.12
    fps: 10.0
    walkers: [0, 2]             # people walking past (motion capture), crossing in front of and behind the arm
    walk_distance: [1.8, 3.5]   # m, their closest approach to the base (beyond the arm's reach)
  appearance:                  # renderer-side randomisation (2D effects: composite)
    robot_rgba: [0.78, 0.80, 0.84, 1.0]
    human_rgba: [0.80, 0.72, 0.64, 1.0]
    background_rgb: [0, 177, 64]      # chroma-key green
    random_colors: 0.5                # chance of random link/human colours (greens excluded)
    human_clothes: 1.0                # workers dressed: skin on head and hands, shirt, trousers, shoes (else one colour)
    hair: 0.9                         # hair on the back of the head, the face bare: the front is told from the back
    face: true                        # dark eyes and a nose: a front whatever the hair and skin colours
    textures: 8                       # procedural texture pool
    texture_probability: 0.25
    # the looks toward real cameras (issue 29): the robot's own materials, shadows (why: docs/experiments.md)
    mesh_materials: 0.3
    material_jitter: 0.15
    shadows: 0.5
    light_direction: [0.4, -0.3, 1.0]
    light_ambient_default: 0.6
    light_diffuse_default: 0.35
    light_specular_default: 0.05
    random_light: true
    light_ambient: [0.45, 0.75]
    light_diffuse: [0.2, 0.6]
    light_specular: [0.0, 0.3]
    excluded_hue_deg: [60.0, 180.0]   # the key takes OpenCV H 35..85 (70..170 deg); keep a margin
  distractors: {count: [0, 3]}  # boxes and cylinders on the floor that hide parts of the arm and the people
  mounts: {probability: 0.5}    # a pedestal under the base: J0 hidden from below, as in real cells
  occlusion_tolerance_m: 0.12
  occlusion_window_px: 2
  floor_clearance_m: 0.02
  self_collision: true
  write_masks: true

composite:
  workers: 2
  foreground: mask      # mask: the sim's exact instance mask | chroma: key the green (real recordings)
  chroma: {hsv_low: [35, 60, 40], hsv_high: [85, 255, 255], soft_edge_px: 1.0, despill: true, speck_px: 4}
  backgrounds:
    folder: null        # a folder of your own jpg/png images (relative to the repo root), mixed with...
    procedural: true    # ...built-in gradients, noise, shapes, tiles and clutter (no downloads needed)
    folder_weight: 0.5
    # photos of real scenes that scikit-image ships, never the shift split's (why: docs/experiments.md);
    # with a folder, procedural takes what is left
    package_photos: 0.5
    scale: [1.0, 1.6]
  # chance of pasted robots per frame; split_probability overrides it per split (val/test keep 0.3 so
  # their figures compare across runs; why train 0.7: docs/experiments.md)
  clutter: {probability: 0.3, split_probability: {train: 0.7}, count: [1, 2], scale: [0.5, 1.2], front_probability: 0.4}
  photometric:
    brightness: [-0.15, 0.15]
    contrast: [0.75, 1.3]
    saturation: [0.7, 1.3]
    hue_shift_deg: [-10.0, 10.0]
    blur_sigma: [0.0, 1.2]
    noise_std: [0.0, 6.0]
    jpeg_quality: [40, 95]
    p: 0.8
  sheet_frames: 16

pose:                   # the robot keypoint network (thesis 3.3.3)
  model:
    backbone: resnet18  # resnet18 | resnet34 | resnet50 (the thesis model: resnet50, 256x192)
    num_joints: 7
    background_map: true
    deconv_channels: 128            # channels of each deconvolution (the thesis: 256)
    deconv_layers: 3
    input_size: [224, 160]          # (H, W), multiples of 32; the data crops follow it (the thesis: 256x192)
    # start the backbone from the detector's, trained on the same frames (train_detector writes it; a
    # torchvision ResNet state dict of the same depth; null: random weights)
    pretrained_weights: models/detector/backbone.pt
    skips: true                     # lateral C4/C3/C2 connections into the deconvolutions (the thesis: false)
  data:                             # input_size, stride and background_map follow pose.model
    category: robot
    sigma: 2.0
    box_enlarge: 0.2                # each side by 0.2 x the box diagonal (the original)
    detection_enlarge: 0.1          # a detector box (whole body, not just the joints) at inference
    min_visible: 2
    augment: {enabled: true, scale: 0.1, rotation_deg: 180.0, translation: 0.1, flip: 0.5}
    photometric: null               # per-sample 2D effects on the crop (composite already applied them)
    skip_unreadable: false          # true: frames whose image cannot be read are left out and counted (else: stop)
  train:
    epochs: 20                      # training epochs (a run resumes with more: the exponential lr ignores the total)
    batch_size: 32
    optimizer: adam                 # adam | sgd (the thesis: sgd, lr 1e-3, k 1e-3, 400 epochs)
    lr: 0.001
    lr_schedule: exponential        # exponential (eq. 3.14) | cosine (ropose/schedules.py)
    lr_decay: 0.1                   # k of lr = lr0 exp(-k epoch): the last epoch at 0.15 x lr
    momentum: 0.9
    weight_decay: 0.0
    workers: 2
    bf16: true
    channels_last: true
    grad_clip: null
    foreground_weight: 20.0         # loss weight 1 + 20 x target on the joint maps (0: plain MSE, eq. 3.13)
    keep: best                      # best (the epoch best on val pck_0.2) | last (where val is too small to rank)
  # heatmaps to keypoints: bicubic to the input size, then DARK; 4 views (crop, mirrored, turned, both).
  # Chosen on val by `python -m benchmarks.sweep_decode`, never on test (docs/experiments.md)
  decode: {upsample: bicubic, upsample_to: input, refine: dark, dark_blur_sigma: 1.0, threshold: 0.7, flip_test: true,
           rotate_test: true}


pose_person:            # the person keypoint network (ColRoPose, thesis 4.1): these keys over `pose`
  model:
    num_joints: 15      # humanoid15
    facing_map: true    # one more map: facing the camera or not (docs/stages/train_pose.md)
    sides: viewer       # a pair's channels are the viewer's sides, the facing map turns them (docs/experiments.md)
  data:
    min_visible: 4      # a person with fewer joints in the image is skipped (and counted)
    facing_joints: [pelvis, neck, right_shoulder, left_shoulder]  # (lower, upper, right, left): the torso's normal
    # a mirror swaps these channels (flip augmentation and the flip test)
    flip_pairs: [[right_shoulder, left_shoulder], [right_elbow, left_elbow], [right_wrist, left_wrist],
                 [right_hip, left_hip], [right_knee, left_knee], [right_ankle, left_ankle]]
detector:               # the robot and person pre-detector (thesis 3.3.5)
  model:
    family: fcos_resnet18           # fcos_resnet18 | fcos_resnet34 | fcos_mobilenet_v3 | ssdlite_mobilenet_v3
    input_size: [288, 384]          # (H, W), frames scaled to fit, aspect kept
    fpn_channels: 128
    head_convs: 2
    score_threshold: 0.3
    nms_iou: 0.5                    # also the IoU at which the test-time views fuse (the original: 0.1)
    max_detections: 20
    # test-time views: the mirrored image, and 1.11x and 1.22x the input size (six passes, fused; what a
    # pass costs: benchmarks.bench_detect). Chosen on val; `Detector.load(single_view=True)` runs one pass
    flip_test: true
    test_scales: [1.1111, 1.2222]
    pretrained_backbone: null       # a local torchvision state dict of the backbone, if you have one
  data:
    min_box_side: 2.0               # px; thinner label boxes are dropped (and counted)
    skip_unreadable: false          # true: frames whose image cannot be read are left out and counted (else: stop)
    augment: {enabled: true, scale: 0.25, translation: 0.1, flip: 0.5}
  train:
    epochs: 18                      # training epochs
    batch_size: 8
    optimizer: adamw                # adamw | sgd
    lr: 0.001
    lr_schedule: cosine             # exponential (eq. 3.14) | cosine: to ~0 at the last epoch of any length
    lr_decay: 0.12                  # k of the exponential schedule: lr = lr0 exp(-k epoch) (cosine ignores it)
    warmup_steps: 100
    momentum: 0.9
    weight_decay: 0.0001
    grad_clip: 10.0
    freeze: none                    # none | backbone (only the detection heads train: the finetune)
    tune_threshold: true            # then cut each class at its val F1@0.5-maximising score
    keep: best                      # best (the epoch best on val robot AP50) | last
    workers: 2
    bf16: true
    channels_last: true

calibrate:              # the camera from robot keypoints (thesis 3.4; ropose/calib/), measured on the seq splits
  pnp:
    max_points: 1000                # best-rated correspondences kept; the thesis kept 50...
    min_spacing_m: 0.0              # ...at least 5 cm apart: half as accurate (reports/calibrate: *_n50_5cm)
    min_confidence: 0.0
    ransac_px: 8.0
    ransac_iterations: 500
    confidence_bands: 4             # refinement weights: 1 / the residual spread of the point's confidence band
    bootstrap: 50                   # refits on resampled inliers for the uncertainty
  frames: [1, 5, 10, 20, 50, 100]
  noise_px: [0.5, 1.0, 2.0, 4.0]    # ground-truth pixels plus this Gaussian noise
  trials: 20                        # random frame subsets per setting (with 5, other frame draws moved a median 37 -> 49 mm)
  flag_rmse_px: 5.0
  flag_position_std_m: 0.05        # bootstrap spread of the camera position above this: flagged
  tag:                              # an AprilTag on a plate on the flange (the marker baseline; ropose/calib/tag.py)
    family: 36h11
    id: 0
    size_m: 0.2                     # its black square's edge; a 2.5 cm white margin around it
    margin_m: 0.025
    link: tool0                     # the plate in this link's xy plane, its face 4 mm along z
    offset_m: 0.004
  distortion:                       # the seq frames seen again through this lens (OpenCV's k1 k2 p1 p2 k3)
    coefficients: [-0.3, 0.08, 0.0, 0.0, 0.0]

label_recording:        # `ropose label-recording`: a real recording + joint log + calibration -> labels
  robot: ur10
  max_gap_s: 0.02                   # an image takes the joint sample nearest its time, if this close
  near: 0.05
  far: 50.0
  occlusion_tolerance_m: 0.12       # the simulator's
  occlusion_window_px: 2

crossings:              # data/tracks/cross_k: a second arm crossing each seq's (the tracker's test)
  sequences: 2                      # front and behind alternate
  scale: [0.8, 1.0]
  sweeps: 1.0                       # left-right-left sweeps per sequence, beyond both borders
  margin: 0.35

track:                  # kinematic-chain tracking (thesis 4.2; ropose/track/)
  similarity_threshold: 0.65        # the least similarity that matches (the thesis)
  angle_weight: 0.5                 # w_alpha; the length takes 1 - w_alpha
  iou_weight: 0.25                  # w_IoU of eq. 4.10
  min_pairs: 3                      # joint pairs visible in both that a pose comparison needs
  gate: 3.0                         # poses compared only for boxes within 3 box diagonals (speed; null: all)
  keypoint_score: 0.5               # a keypoint at this score or above counts as found
  assignment: greedy                # greedy (the thesis) | hungarian
  iou_fallback: 0.2                 # then what is left by box IoU alone, at ByteTrack's 0.2 (null: the thesis's one pass;
                                    # why: docs/experiments.md)
  overlap_veto: null                # that pass leaves pairs whose poses compare (0.4: only those under 0.4; docs/experiments.md)
  confirm_hits: 2                   # matches before an id is shown; confirmed tracks match first (ByteTrack's order;
                                    # why: docs/experiments.md); the first frame confirms at once
  max_missed: 10                    # frames unseen before a track is lost
  max_predicted: 10                 # frames a track lives on poses in its own predicted boxes (tracking-first:
                                    # keep it >= app.redetect_every)
  reid_threshold: 0.8               # pose similarity that gives a lost track's id back
  reid_frames: 100                  # frames a lost track waits for re-identification
  history: 10                       # H
  decay: 0.3                        # k of the history weights exp(-k h)
  method: kalman                    # kalman (C) | corners (B) | joints (A, the thesis); why: docs/experiments.md
  box_enlarge: 0.2

app:                    # `ropose run`, the streaming application (each has a CLI option)
  detector_views: single            # single: one pass at the streaming cuts | card: the test-time views
  pose_views: single
  min_scores: {}                    # a class's detector cut in place of its tuned one ({robot: 0.4}; --min-score)
  tracking: true
  tracking_first: false             # skip the detector while every track is confident
  redetect_every: 10
  track_confidence: 0.5
  min_joints: 3                     # a tracker-predicted box is kept where its pose has this many joints
  min_pose_score: 0.7               # and this mean joint score (one not found: 0); 0: 90 % of the added boxes were
                                    # on no robot (docs/stages/track_bench.md)
  referee_joints: 12                # a robot the person network poses with 12 of 15 joints at 0.5 is a person: left out
  referee_margin: 0.1               # ... if its mean joint score is the robot network's less 0.1 or more (docs/app.md)
  cover_iou: 0.5
  refit_enlarge: null               # 0.075: a pose found in a tracker box takes its joints' box, so grown (docs/app.md)
  bf16: true                        # the device: run.device
  runtime: auto                     # auto (OpenVINO on a CPU, torch on CUDA) | torch | onnx | openvino
  int8: false                       # onnx / openvino: the networks in int8, calibrated on the stream (docs/app.md)
  calibration_frames: 16            # int8: inputs each network records (in fp32) before it is quantised
  int8_check_every: 64              # int8: inputs 1, 2, 4 ... then every N also run in fp32 to compare (docs/app.md)
  int8_drift: 0.025                 # int8: peaks or box edges this fraction of the box off fp32 twice: recalibrate
  int8_recalibrations: 2            # int8: then fp32 for good
  pipeline: false                   # the detector on the next frame while this one is posed (docs/app.md)

track_bench:            # the tracking benchmark (reports/track; thesis 5.6)
  noise_sigma: 0.5                  # joints shifted by clip(N(0, 0.5), -1, 1) x 40 px (thesis 5.6.1)
  noise_clip_px: 40.0               # at 640x480, scaled to the image diagonal
  p_invisible: 0.1
  p_missed: 0.1                     # ground-truth detections dropped in the multi-object runs
  box_jitter: 0.03
  decays: [-0.5, -0.2, 0.0, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2, 2.0]
  tsne_samples: 1500
  negative_pairs: 3000
  recover_iou: 0.5

shift:                  # the look-shift benchmark: the test split again with looks training never uses (docs/stages/shift.md)
  sim:
    appearance:
      mesh_materials: 1.0           # the robot's own mesh materials, never in training
      random_colors: 0.0
      texture_probability: 0.0
      light_ambient: [0.25, 0.45]   # darker than any training frame (0.45-0.75)
  composite: {}
  photos: true                      # backgrounds: photos installed packages ship, never in training

finetune:               # self-supervised detector finetune on a new domain (thesis 4.3, 5.7; ropose/finetune/)
  domain:                           # the new cell: these keys over sim and composite, sequences only
    sim:
      splits: {}
      sequences: {count: 12, frames: 50}  # many cameras: mined and held-out parts alike (docs/experiments.md)
      camera: {radius: [6.0, 9.0]}  # further away than any training camera (2-6 m)
      appearance: {light_ambient: [0.3, 0.5]}
    composite:
      clutter: {probability: 0.0, split_probability: {}}
    mining_sequences: 8             # seq_0..7 mined, the rest held out
  mining:
    min_joints: 5                   # joints scoring keypoint_score or more in a tracker-predicted box's pose
    keypoint_score: 0.5
    box_enlarge: 0.075               # the joints' box to the arm's: reports/bench/mined_box.md
    min_box_side: 8.0
    max_inside: 0.5                 # a mined box this much inside a detection is a part of it, not a miss
    every: 1
    # the person network referees each robot: with this many joints found (and a mean score within the margin
    # of the robot network's) it is a far, dark person the detector took for a robot (docs/stages/finetune.md)
    referee_joints: 12              # null: no referee
    referee_margin: 0.1
  original_share: 1.0               # original training frames mixed in per mined frame
  curve_epochs: 5                   # epochs measured on the held-out part (thesis fig. 5.14)
  train:
    epochs: 3                       # the model kept: after this many
    batch_size: 8
    optimizer: sgd                  # the thesis: SGD, lr 1e-5, no momentum
    lr: 1.0e-05
    lr_decay: 0.0                   # constant
    momentum: 0.0
    freeze: backbone                # only the detection heads train
    workers: 2
