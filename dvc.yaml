# The ropose DAG. Every stage runs `ropose <stage>`: the same function as the CLI.
# params.yaml is composed from params/ (Hydra); `dvc exp run -S profile=ci` picks a profile.
stages:
  sim:
    cmd: ropose sim
    deps:
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/progress.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/dataset/__init__.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/resume.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/errors.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/sim
      - ropose/skeleton.py
      - ropose/structures.py
      - stages/sim.py
    params:
      - run.seed
      - sim
    outs:
      # persist: an interrupted run resumes from the frames already written (same settings only)
      - data/sim:
          persist: true
      - reports/sim/metrics.json:   # its figures (`dvc metrics show` keeps to the headlines)
          cache: false

  composite:
    cmd: ropose composite
    deps:
      - data/sim
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/progress.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/composite/__init__.py
      - ropose/composite/backgrounds.py
      - ropose/composite/camera_effects.py
      - ropose/composite/chroma.py
      - ropose/composite/clutter.py
      - ropose/composite/photometric.py
      - ropose/composite/photos.py
      - ropose/composite/runner.py
      - ropose/dataset/__init__.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/resume.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/draw.py
      - ropose/errors.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/skeleton.py
      - ropose/structures.py
      - stages/composite.py
    params:
      - run.seed
      - composite
    outs:
      - data/composite:
          persist: true
      - reports/composite/metrics.json:   # its figures (`dvc metrics show` keeps to the headlines)
          cache: false
    plots:
      - reports/composite/sheets:
          cache: false

  train_pose:
    # one definition, one network per category: train_pose@robot (params pose), train_pose@person (pose_person
    # over pose); the robot's run also lists `pose` as its extra key (DVC keeps one)
    foreach:
      robot: {params: pose}
      person: {params: pose_person}
    do:
      cmd: ropose train-pose --category ${key}
      deps:
        - data/composite/train
        - data/composite/val
        - models/detector/backbone.pt   # pose.model.pretrained_weights: the pose backbone starts from it
        - pipeline/__init__.py
        - pipeline/params.py
        - pipeline/paths.py
        - pipeline/resume.py
        - pipeline/stage.py
        - pipeline/tracking.py
        - ropose/__init__.py
        - ropose/composite/__init__.py
        - ropose/composite/photometric.py
        - ropose/dataset/__init__.py
        - ropose/dataset/cache.py
        - ropose/dataset/frame.py
        - ropose/dataset/original.py
        - ropose/dataset/reader.py
        - ropose/dataset/schema.py
        - ropose/dataset/writer.py
        - ropose/errors.py
        - ropose/exported.py
        - ropose/fingerprint.py
        - ropose/geometry.py
        - ropose/instances.py
        - ropose/io.py
        - ropose/lock.py
        - ropose/metrics/__init__.py
        - ropose/metrics/keypoints.py
        - ropose/pose
        - ropose/runtime.py
        - ropose/schedules.py
        - ropose/shipped/__init__.py
        - ropose/skeleton.py
        - ropose/structures.py
        - ropose/training.py
        - ropose/training_config.py
        - stages/train_pose.py
      params:
        - run
        - pose              # pose.decode too: model.pt carries it (a finished run only re-exports)
        - ${item.params}
      outs:
        # persist: an interrupted training resumes from its last checkpoint (same settings only)
        - models/pose_${key}:
            persist: true
        - reports/train_pose/${key}/metrics.json:   # its figures (`dvc metrics show` keeps to the headlines)
            cache: false
      plots:
        - reports/train_pose/${key}/curve.json:
            cache: false
            x: epoch
            y: val_pck_0_2
            title: ${key} pose training (val PCK@0.2 ranks the epochs)

  train_detector:
    cmd: ropose train-detector
    deps:
      - data/composite/train
      - data/composite/val
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/resume.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect
      - ropose/errors.py
      - ropose/exported.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/metrics/__init__.py
      - ropose/metrics/boxes.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/training.py
      - ropose/training_config.py
      - stages/train_detector.py
    params:
      - run
      - detector
    outs:
      # persist: an interrupted training resumes from its last checkpoint (same settings only)
      - models/detector:
          persist: true
      - reports/train_detector/metrics.json:   # its figures (`dvc metrics show` keeps to the headlines)
          cache: false
    plots:
      - reports/train_detector/curve.json:
          cache: false
          x: epoch
          y: val_robot_ap_50
          title: detector training (val robot AP50 ranks the epochs)

  evaluate_detector:
    cmd: ropose evaluate-detector
    deps:
      - data/composite/test
      - models/detector/model.pt
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect/__init__.py
      - ropose/detect/config.py
      - ropose/detect/data.py
      - ropose/detect/model.py
      - ropose/detect/predict.py
      - ropose/detect/thresholds.py
      - ropose/errors.py
      - ropose/evaluate/__init__.py
      - ropose/evaluate/groups.py
      - ropose/evaluate/plots.py
      - ropose/exported.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/metrics/__init__.py
      - ropose/metrics/boxes.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/training.py
      - ropose/training_config.py
      - stages/evaluate_detector.py
    params:
      - detector
    outs:
      - reports/evaluate_detector/metrics.json:   # every figure; `dvc metrics show` prints the headline
          cache: false
    metrics:
      - reports/evaluate_detector/headline.json:
          cache: false
    plots:
      - reports/evaluate_detector/plots/f1_over_iou_robot.json:
          cache: false
          x: iou
          y: f1
          title: detector F1 over the IoU threshold (robot, test split)
      - reports/evaluate_detector/plots/f1_over_iou_person.json:
          cache: false
          x: iou
          y: f1
          title: detector F1 over the IoU threshold (person, test split)
      - reports/evaluate_detector/plots/pr_curves.png:
          cache: false
      - reports/evaluate_detector/plots/f1_over_iou.png:
          cache: false

  evaluate:
    # evaluate@robot, evaluate@person: each network on the test split (reports/evaluate/CATEGORY)
    foreach:
      robot: {params: pose}
      person: {params: pose_person}
    do:
      cmd: ropose evaluate --category ${key}
      deps:
        - data/composite/test
        - data/composite/train
        - models/pose_${key}/model.pt
        - models/detector/model.pt
        - pipeline/__init__.py
        - pipeline/params.py
        - pipeline/paths.py
        - pipeline/stage.py
        - pipeline/tracking.py
        - ropose/__init__.py
        - ropose/composite/__init__.py
        - ropose/composite/photometric.py
        - ropose/dataset/__init__.py
        - ropose/dataset/cache.py
        - ropose/dataset/frame.py
        - ropose/dataset/original.py
        - ropose/dataset/reader.py
        - ropose/dataset/schema.py
        - ropose/dataset/writer.py
        - ropose/detect/__init__.py
        - ropose/detect/config.py
        - ropose/detect/data.py
        - ropose/detect/model.py
        - ropose/detect/predict.py
        - ropose/errors.py
        - ropose/evaluate/__init__.py
        - ropose/evaluate/plots.py
        - ropose/evaluate/pose.py
        - ropose/evaluate/tables.py
        - ropose/exported.py
        - ropose/fingerprint.py
        - ropose/geometry.py
        - ropose/instances.py
        - ropose/io.py
        - ropose/lock.py
        - ropose/metrics
        - ropose/pose/__init__.py
        - ropose/pose/config.py
        - ropose/pose/crop.py
        - ropose/pose/data.py
        - ropose/pose/decode.py
        - ropose/pose/loss.py
        - ropose/pose/model.py
        - ropose/pose/predict.py
        - ropose/pose/targets.py
        - ropose/runtime.py
        - ropose/schedules.py
        - ropose/shipped/__init__.py
        - ropose/skeleton.py
        - ropose/structures.py
        - ropose/training.py
        - ropose/training_config.py
        - stages/evaluate.py
      params:
        - pose
        - ${item.params}
      outs:
        - reports/evaluate/${key}/metrics.json:   # every figure; `dvc metrics show` prints the headline
            cache: false
      metrics:
        - reports/evaluate/${key}/headline.json:
            cache: false
      plots:
        - reports/evaluate/${key}/plots/pck_curve.json:
            cache: false
            x: alpha
            y: combined
            title: ${key} PCK over alpha (test split, ground-truth boxes)
        - reports/evaluate/${key}/plots/pck_curves.png:
            cache: false
        - reports/evaluate/${key}/plots/pixel_errors.png:
            cache: false
        - reports/evaluate/${key}/plots/methods.png:
            cache: false

  calibrate:
    cmd: ropose calibrate
    deps:
      - data/composite           # its seq_* splits: static cameras, joint angles recorded
      - models/detector/model.pt
      - models/pose_robot/model.pt
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/app/__init__.py
      - ropose/app/source.py
      - ropose/calib
      - ropose/composite/__init__.py
      - ropose/composite/photometric.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect/__init__.py
      - ropose/detect/config.py
      - ropose/detect/data.py
      - ropose/detect/model.py
      - ropose/detect/predict.py
      - ropose/draw.py
      - ropose/errors.py
      - ropose/evaluate/__init__.py
      - ropose/evaluate/plots.py
      - ropose/evaluate/tables.py
      - ropose/exported.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/pose/__init__.py
      - ropose/pose/config.py
      - ropose/pose/crop.py
      - ropose/pose/data.py
      - ropose/pose/decode.py
      - ropose/pose/loss.py
      - ropose/pose/model.py
      - ropose/pose/predict.py
      - ropose/pose/targets.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/sim/__init__.py
      - ropose/sim/config.py
      - ropose/sim/labels.py
      - ropose/sim/materials.py
      - ropose/sim/motions.py
      - ropose/sim/robots.py
      - ropose/sim/scene.py
      - ropose/sim/textures.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/training.py
      - ropose/training_config.py
      - stages/calibrate.py
    params:
      - run.seed
      - calibrate
    outs:
      - reports/calibrate/metrics.json:
          cache: false
      - reports/calibrate/report.md:
          cache: false
      - reports/calibrate/views.png:     # the tag painted in, and through the lens
          cache: false
    metrics:
      - reports/calibrate/headline.json:
          cache: false
    plots:
      - reports/calibrate/plots/translation_mm.json:
          cache: false
          x: frames
          y: network
          title: camera position error (mm) over the frames used, network keypoints
      - reports/calibrate/plots/translation_mm.png:
          cache: false
      - reports/calibrate/plots/rotation_deg.png:
          cache: false

  crossings:
    cmd: ropose crossings
    deps:
      - data/sim                 # the green-screen seq_* splits the second arm is cut from
      - data/composite           # the seq_* splits it is pasted into
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/composite
      - ropose/dataset/__init__.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/resume.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/draw.py
      - ropose/errors.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/skeleton.py
      - ropose/structures.py
      - stages/crossings.py
    params:
      - run.seed
      - crossings
    outs:
      - data/tracks
      - reports/crossings/metrics.json:
          cache: false

  track_bench:
    cmd: ropose track-bench
    deps:
      - data/composite           # its seq_* splits (how many: sim.sequences.count)
      - data/tracks              # the crossings
      - models/detector/model.pt
      - models/pose_robot/model.pt
      - models/pose_person/model.pt      # its people are posed by it where it exists
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/app/__init__.py
      - ropose/app/config.py
      - ropose/app/referee.py
      - ropose/app/source.py
      - ropose/app/stream.py
      - ropose/composite/__init__.py
      - ropose/composite/photometric.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect/__init__.py
      - ropose/detect/config.py
      - ropose/detect/data.py
      - ropose/detect/model.py
      - ropose/detect/predict.py
      - ropose/errors.py
      - ropose/evaluate/__init__.py
      - ropose/evaluate/plots.py
      - ropose/evaluate/tables.py
      - ropose/evaluate/track_plots.py
      - ropose/evaluate/tracking.py
      - ropose/exported.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/metrics/__init__.py
      - ropose/metrics/boxes.py
      - ropose/pose/__init__.py
      - ropose/pose/config.py
      - ropose/pose/crop.py
      - ropose/pose/data.py
      - ropose/pose/decode.py
      - ropose/pose/loss.py
      - ropose/pose/model.py
      - ropose/pose/predict.py
      - ropose/pose/targets.py
      - ropose/quantize.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/track
      - ropose/training.py
      - ropose/training_config.py
      - stages/track_bench.py
    params:
      - run.seed
      - track
      - track_bench
      - app
    outs:
      - reports/track/metrics.json:   # every figure; `dvc metrics show` prints the headline
          cache: false
      - reports/track/report.md:
          cache: false
    metrics:
      - reports/track/headline.json:
          cache: false
    plots:
      - reports/track/plots/prediction_error.json:
          cache: false
          x: k
          y: displaced
          title: predicted-joint error (px) of displaced joints over the history weight k (H = 10)
      - reports/track/plots/similarity.png:
          cache: false
      - reports/track/plots/prediction_error.png:
          cache: false
      - reports/track/plots/tsne.png:
          cache: false

  domain:
    cmd: ropose domain
    deps:
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/progress.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/composite/__init__.py
      - ropose/composite/backgrounds.py
      - ropose/composite/camera_effects.py
      - ropose/composite/chroma.py
      - ropose/composite/clutter.py
      - ropose/composite/photometric.py
      - ropose/composite/photos.py
      - ropose/composite/runner.py
      - ropose/dataset/__init__.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/resume.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/draw.py
      - ropose/errors.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/sim
      - ropose/skeleton.py
      - ropose/structures.py
      - stages/domain.py
    params:
      - run.seed
      - sim
      - composite
      - finetune.domain
    outs:
      - data/domain:
          persist: true
      - reports/domain/metrics.json:
          cache: false
    plots:
      - reports/domain/sheets:
          cache: false

  finetune:
    cmd: ropose finetune
    deps:
      - data/domain/composite       # seq_* splits: the first finetune.domain.mining_sequences are mined
      - data/composite/train        # the original frames mixed in
      - data/composite/test         # the original test split, before and after
      - models/detector/model.pt    # the parent
      - models/pose_robot/model.pt
      - models/pose_person/model.pt # the referee: a person taken for a robot is not mined
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/app/__init__.py
      - ropose/app/config.py
      - ropose/app/outputs.py
      - ropose/app/overlay.py
      - ropose/app/referee.py
      - ropose/app/source.py
      - ropose/app/stream.py
      - ropose/composite/__init__.py
      - ropose/composite/photometric.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect
      - ropose/draw.py
      - ropose/errors.py
      - ropose/evaluate/__init__.py
      - ropose/evaluate/tables.py
      - ropose/exported.py
      - ropose/finetune/__init__.py
      - ropose/finetune/config.py
      - ropose/finetune/evaluate.py
      - ropose/finetune/mine.py
      - ropose/finetune/plots.py
      - ropose/finetune/samples.py
      - ropose/finetune/train.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/metrics/__init__.py
      - ropose/metrics/boxes.py
      - ropose/pose/__init__.py
      - ropose/pose/config.py
      - ropose/pose/crop.py
      - ropose/pose/data.py
      - ropose/pose/decode.py
      - ropose/pose/loss.py
      - ropose/pose/model.py
      - ropose/pose/predict.py
      - ropose/pose/targets.py
      - ropose/quantize.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/track
      - ropose/training.py
      - ropose/training_config.py
      - stages/finetune.py
    params:
      - run.seed
      - run.device
      - detector.model
      - detector.data
      - track
      - app
      - finetune
    outs:
      - data/finetune/mined
      - models/detector_finetuned
      - reports/finetune/metrics.json:   # every figure; `dvc metrics show` prints the headline
          cache: false
      - reports/finetune/mined.png:
          cache: false
    metrics:
      - reports/finetune/headline.json:
          cache: false
    plots:
      - reports/finetune/curve.json:
          cache: false
          x: epoch
          y: domain_robot_recall_0_5
          title: held-out recall@0.5 of the new domain over finetune epochs (0 = the parent)
      - reports/finetune/curve.png:
          cache: false

  shift:
    cmd: ropose shift
    deps:
      - data/composite/test        # its first frames, for the sheet beside the shifted ones
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/progress.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/composite/__init__.py
      - ropose/composite/backgrounds.py
      - ropose/composite/camera_effects.py
      - ropose/composite/chroma.py
      - ropose/composite/clutter.py
      - ropose/composite/photometric.py
      - ropose/composite/photos.py
      - ropose/composite/runner.py
      - ropose/dataset/__init__.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/resume.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/draw.py
      - ropose/errors.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/sim
      - ropose/skeleton.py
      - ropose/structures.py
      - stages/shift.py
    params:
      - run.seed
      - sim
      - composite
      - shift
    outs:
      - data/shift:
          persist: true
      - reports/shift/metrics.json:
          cache: false
      - reports/shift/sheet.png:   # shifted frames over the normal test split's same frames
          cache: false

  evaluate_detector_shift:
    cmd: ropose evaluate-detector --data data/shift/composite/test --out reports/shift/detector
    deps:
      - data/shift/composite/test
      - models/detector/model.pt
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect/__init__.py
      - ropose/detect/config.py
      - ropose/detect/data.py
      - ropose/detect/model.py
      - ropose/detect/predict.py
      - ropose/detect/thresholds.py
      - ropose/errors.py
      - ropose/evaluate/__init__.py
      - ropose/evaluate/groups.py
      - ropose/evaluate/plots.py
      - ropose/exported.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/metrics/__init__.py
      - ropose/metrics/boxes.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/training.py
      - ropose/training_config.py
      - stages/evaluate_detector.py
    params:
      - detector
    outs:
      - reports/shift/detector:
          cache: false

  evaluate_shift:
    cmd: ropose evaluate --data data/shift/composite/test --out reports/shift/pose_robot
    deps:
      - data/shift/composite/test
      - data/composite/train        # the mean-pose baseline
      - models/detector/model.pt
      - models/pose_robot/model.pt
      - pipeline/__init__.py
      - pipeline/params.py
      - pipeline/paths.py
      - pipeline/stage.py
      - pipeline/tracking.py
      - ropose/__init__.py
      - ropose/composite/__init__.py
      - ropose/composite/photometric.py
      - ropose/dataset/__init__.py
      - ropose/dataset/cache.py
      - ropose/dataset/frame.py
      - ropose/dataset/original.py
      - ropose/dataset/reader.py
      - ropose/dataset/schema.py
      - ropose/dataset/writer.py
      - ropose/detect/__init__.py
      - ropose/detect/config.py
      - ropose/detect/data.py
      - ropose/detect/model.py
      - ropose/detect/predict.py
      - ropose/errors.py
      - ropose/evaluate/__init__.py
      - ropose/evaluate/plots.py
      - ropose/evaluate/pose.py
      - ropose/evaluate/tables.py
      - ropose/exported.py
      - ropose/fingerprint.py
      - ropose/geometry.py
      - ropose/instances.py
      - ropose/io.py
      - ropose/lock.py
      - ropose/metrics
      - ropose/pose/__init__.py
      - ropose/pose/config.py
      - ropose/pose/crop.py
      - ropose/pose/data.py
      - ropose/pose/decode.py
      - ropose/pose/loss.py
      - ropose/pose/model.py
      - ropose/pose/predict.py
      - ropose/pose/targets.py
      - ropose/runtime.py
      - ropose/schedules.py
      - ropose/shipped/__init__.py
      - ropose/skeleton.py
      - ropose/structures.py
      - ropose/training.py
      - ropose/training_config.py
      - stages/evaluate.py
    params:
      - run
      - pose
    outs:
      - reports/shift/pose_robot:
          cache: false

  shift_gap:
    cmd: ropose shift-gap
    deps:
      - reports/shift/detector
      - reports/shift/pose_robot
      - reports/evaluate_detector/metrics.json
      - reports/evaluate/robot/metrics.json
      - pipeline/__init__.py
      - pipeline/paths.py
      - pipeline/stage.py
      - ropose/__init__.py
      - ropose/errors.py
      - ropose/io.py
      - stages/shift_gap.py
    outs:
      - reports/shift/gap.json:
          cache: false
    metrics:
      - reports/shift/headline.json:
          cache: false
