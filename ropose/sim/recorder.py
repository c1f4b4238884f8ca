"""Generate simulated splits: plan in this process, render in worker processes, write atomically.

Resumable: a frame is done once its label file exists (written last); a rerun with the same
settings renders only the missing frames and ends with the same files. Changed settings clear
the split first.
"""

from __future__ import annotations

import multiprocessing as mp
import shutil
from collections.abc import Callable, Iterable
from multiprocessing.pool import Pool
from pathlib import Path

import numpy as np

from ropose import __version__
from ropose.dataset.resume import SplitResult, check_writable, done_labels, prepare_split
from ropose.dataset.schema import METADATA_FILE, OCCLUDER_ID, DatasetMetadata
from ropose.dataset.writer import SplitWriter, frame_paths
from ropose.fingerprint import closure_hash, combine
from ropose.lock import folder_lock
from ropose.sim.config import SimConfig
from ropose.sim.labels import greenscreen, instance_label, instance_mask
from ropose.sim.planning import FramePlan, plan_random_split, plan_sequence
from ropose.sim.robots import HUMAN, ROBOTS
from ropose.sim.scene import Scene
from ropose.skeleton import get_skeleton
from ropose.structures import Category, FrameLabel, Pose

GENERATOR = "ropose.sim"
Progress = Callable[[Iterable[list[FrameLabel]], int, str], Iterable[list[FrameLabel]]]


def camera_names(config: SimConfig) -> list[str]:
    return [f"cam{i}" for i in range(config.cameras_per_scene)]


NO_BODY = -2  # a body id no pixel has (background is -1): keeps the mask's numbers where a person is unseen


def render_frame(scene: Scene, split_dir: Path, plan: FramePlan) -> list[FrameLabel]:
    """Render every camera of one planned frame, write image, mask and label; return the labels."""
    cfg = scene.config
    spec = ROBOTS[cfg.robot]
    scene.set_robot(plan.joints)  # type: ignore[arg-type]
    scene.set_mount(plan.mount)  # first: the distractors stand on its floor
    human_bodies = scene.set_humans(list(plan.humans))
    scene.set_distractors(plan.distractors)
    scene.apply_look(plan.look)
    robot_points = scene.robot_keypoints()
    human_points = [scene.human_keypoints(b) for b in human_bodies]
    k = cfg.intrinsics.matrix()
    arm, person = get_skeleton(spec.skeleton), get_skeleton(HUMAN.skeleton)
    writer = SplitWriter(split_dir)
    labels = []
    for cam_name, pose in zip(camera_names(cfg), plan.cameras, strict=True):
        render = scene.render(pose, cfg.intrinsics)
        common = dict(world_from_camera=pose, k=k, render=render, near=cfg.camera.near,
                      tolerance=cfg.occlusion_tolerance_m, window=cfg.occlusion_window_px)
        # a person with no visible pixel is no instance of this image; the mask numbers the instances as
        # the label does: robot 1, the person of human slot s is s + 2 in every frame (a sequence's track id)
        seen = {slot: (b, pts) for slot, (b, pts) in enumerate(zip(human_bodies, human_points, strict=True))
                if (render.body == b).any()}
        instances = [instance_label(instance_id=1, category=Category.ROBOT, model=spec.name, skeleton=arm.name,
                                    names=arm.keypoints, points_world=robot_points, body=scene.robot,
                                    joint_positions=plan.joints, **common)]
        instances += [instance_label(instance_id=slot + 2, category=Category.PERSON, model=HUMAN.name,
                                     skeleton=person.name, names=person.keypoints, points_world=pts, body=body,
                                     **common)
                      for slot, (body, pts) in seen.items()]
        image, mask = frame_paths(plan.index, with_mask=cfg.write_masks)
        label = FrameLabel(frame=plan.index, camera=cam_name, image=image, mask=mask, sequence=plan.sequence,
                           timestamp=plan.timestamp, redundant=plan.redundant,
                           camera_pose=Pose.from_matrix(pose), instances=instances)
        order = [scene.robot] + [seen[slot][0] if slot in seen else NO_BODY for slot in range(len(human_bodies))]
        mask = None
        if cfg.write_masks:
            mask = instance_mask(render, order)
            if scene.occluders:  # composite pastes them with the instances: they stand in front
                mask[np.isin(render.body, scene.occluders)] = OCCLUDER_ID
        writer.write_frame(label, greenscreen(render, cfg.appearance.background_rgb), mask)
        labels.append(label)
    return labels


# --- worker processes ------------------------------------------------------------------------------
_worker_scene: Scene | None = None


def _init_worker(config: SimConfig) -> None:
    global _worker_scene
    _worker_scene = Scene(config)


def _render_task(args: tuple[Path, FramePlan]) -> list[FrameLabel]:
    assert _worker_scene is not None, "worker used before its initializer ran"
    return render_frame(_worker_scene, *args)


# --- splits ----------------------------------------------------------------------------------------
def split_metadata(config: SimConfig, renderer: str, split: str) -> DatasetMetadata:
    exclude = {"workers", "splits"} | (set() if split.startswith("seq_") else {"sequences"})
    return DatasetMetadata(
        robot_type=config.robot,
        simulated=True,
        greenscreened=True,
        generator=GENERATOR,
        generator_version=__version__,
        seed=config.seed,
        renderer=renderer,
        cameras={c: config.intrinsics for c in camera_names(config)},
        skeletons={Category.ROBOT.value: ROBOTS[config.robot].skeleton, Category.PERSON.value: HUMAN.skeleton},
        # same settings and the same generator code, or the split is rebuilt
        # a random split's looks draw once per person slot, sequences' walkers included: their count counts
        config_hash=combine(config.fingerprint(frozenset(exclude)), closure_hash(__name__),
                            "" if split.startswith("seq_") else f"walkers={config.sequences.walkers[1]}"),
        settings={"split": split, "cameras_per_scene": config.cameras_per_scene},
    )


def _no_progress(it: Iterable[list[FrameLabel]], total: int, desc: str) -> Iterable[list[FrameLabel]]:
    return it


def generate(config: SimConfig, out_dir: Path, progress: Progress = _no_progress) -> list[SplitResult]:
    """Plan, render and write every split of ``config`` into ``out_dir/<split>``, holding the folder's lock."""
    check_writable(out_dir)
    with folder_lock(out_dir, "sim"):
        return _generate(config, out_dir, progress)


def _generate(config: SimConfig, out_dir: Path, progress: Progress) -> list[SplitResult]:
    planner = Scene(config)  # also decides the renderer every worker will use
    worker_config = config.model_copy(update={"renderer": planner.renderer})
    # workers start (scene loading) while this process plans. Fork skips the re-imports (measured:
    # 2-worker speed-up 1.60 -> 1.74 over 200 frames); a process holding an EGL context is not forked.
    method = "fork" if planner.renderer == "tiny" else "spawn"
    pool = mp.get_context(method).Pool(config.workers, _init_worker, (worker_config,)) if config.workers > 1 else None
    try:
        plans = {s: plan_random_split(planner, s, n) for s, n in config.splits.items()}
        plans.update({f"seq_{k}": plan_sequence(planner, k) for k in range(config.sequences.count)})
        _remove_stale_splits(out_dir, set(plans))
        return [_write_split(config, planner, pool, out_dir / name, name, split_plans, progress)
                for name, split_plans in plans.items()]
    finally:
        if pool:
            pool.terminate()
        planner.close()


def _remove_stale_splits(out_dir: Path, keep: set[str]) -> None:
    for folder in out_dir.iterdir():
        if folder.is_dir() and (folder / METADATA_FILE).is_file() and folder.name not in keep:
            shutil.rmtree(folder)


def _write_split(config: SimConfig, planner: Scene, pool: Pool | None, split_dir: Path, name: str,
                 plans: list[FramePlan], progress: Progress) -> SplitResult:
    metadata = split_metadata(config, planner.renderer, name)
    prepare_split(split_dir, metadata, len(plans))
    cameras = camera_names(config)
    labels: dict[int, list[FrameLabel]] = {}
    todo = []
    for plan in plans:
        done = done_labels(split_dir, cameras, plan.index)
        if done is None:
            todo.append(plan)
        else:
            labels[plan.index] = done
    reused = len(labels)
    tasks = [(split_dir, p) for p in todo]
    it = pool.imap_unordered(_render_task, tasks) if pool else (render_frame(planner, *t) for t in tasks)
    for frame_labels in progress(it, len(tasks), name):
        labels[frame_labels[0].frame] = frame_labels
    ordered = [lab for i in sorted(labels) for lab in labels[i]]
    manifest = SplitWriter(split_dir, metadata).write_manifest(ordered)
    return SplitResult(name, split_dir, manifest, len(todo), reused)
