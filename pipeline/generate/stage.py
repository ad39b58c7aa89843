"""``r2r2r generate``: render every planned episode into the task's LeRobot dataset.

Reads ``plans/`` (the valid episodes), ``assets/`` and ``track/`` (the scene and the demo
camera) and ``task.json`` ``render``/``generate``; writes ``dataset/`` through
``pipeline.export.DatasetWriter`` (built in ``dataset.partial/``, swapped in at the
end), then ``dataset/manifest.json`` last.

Resuming: the digest of the run in progress is kept in ``cache/generate_run.json``. Run
the same command again after a kill (or a cancel) and the writer continues from its last
committed episode; each episode is committed as it is written, so nothing finished is
redone and nothing partial is kept. When an input changed, the run starts over (the
complete ``dataset/`` of an earlier run stays until the new one is finished).
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import R2R2RError
from ..export import DatasetSpec, DatasetWriter, RobotKinematics, WriterStats, portable_mjcf
from ..export.physics import load_part_meshes
from ..progress import ProgressFn, report
from ..render import (
    RendererConfig,
    Trajectory,
    episode_seed,
    load_plan,
    plan_files,
    robot_visual,
    scene_config,
)
from ..task import (
    Workspace,
    inputs_digest,
    read_manifest,
    require_upstream,
    stage_status,
    write_manifest,
)
from ..task._atomic import write_text_atomic
from .engine import STAGE, EngineResult, EpisodeJob, PhysicsCheck, run_episodes

RUN_FILE = "generate_run.json"


@dataclass(frozen=True)
class GenerateResult:
    """Summary of one ``r2r2r generate`` run.

    Attributes:
        dataset: The dataset folder (complete only when not ``cancelled``).
        episodes: Episodes in the dataset now.
        written: Episodes rendered and written in this run.
        resumed: Episodes kept from an interrupted earlier run.
        missing: Requested episodes without a valid plan (rejected by the planner).
        seconds: Wall time.
        demos_per_minute: Episodes written per minute in this run.
        cancelled: True when stopped early (run again to continue).
        up_to_date: True when the dataset was already fresh and nothing was done.
        engine: The engine's own figures (None when nothing ran).
        writer: Where the dataset writer's time went (wall and CPU; None when nothing ran).
    """

    dataset: Path
    episodes: int
    written: int
    resumed: int
    missing: int
    seconds: float
    demos_per_minute: float
    cancelled: bool = False
    up_to_date: bool = False
    engine: EngineResult | None = None
    writer: WriterStats | None = None


def _valid_plans(ws: Workspace, wanted: int) -> tuple[list[tuple[int, Path]], int]:
    files = plan_files(ws.plans_dir)
    manifest = read_manifest(ws, "plan") or {}
    valid = manifest.get("valid")
    indices = (
        sorted(files) if valid is None else [i for i in sorted(int(v) for v in valid) if i in files]
    )
    chosen = indices[:wanted]
    return [(i, files[i]) for i in chosen], max(0, wanted - len(chosen))


def dataset_spec(ws: Workspace, sample: Trajectory, config: RendererConfig) -> DatasetSpec:
    """The dataset schema for this task (cameras, image size, joints, robot kinematics)."""
    task = ws.load()
    robot = robot_visual(task.plan.robot, ws.root)
    sc = config.scene
    base = tuple(
        float(v)
        for v in (sample.T_world_base if sample.T_world_base is not None else sc.T_world_base)
    )
    limits = dict(zip(robot.joint_names, robot.joint_limits, strict=True))
    return DatasetSpec(
        fps=sample.fps,
        cameras=tuple(c.name for c in sc.cameras),
        height=sc.height,
        width=sc.width,
        joint_names=sample.joint_names,
        n_eef=int(sample.T_world_eef.shape[1]),
        action=task.generate.action,
        robot=task.plan.robot.name,
        joint_limits=tuple(
            limits.get(n, (float("-inf"), float("inf"))) for n in sample.joint_names
        ),
        kinematics=RobotKinematics(
            mjcf=portable_mjcf(robot.mjcf),
            eef_frames=robot.ee_bodies,
            T_frame_eef=robot.T_body_tcp,
            T_world_base=base,  # type: ignore[arg-type]
        ),
        gripper_joints=robot.gripper_joints,
        part_ids=sample.part_ids,
        video_codec=task.generate.video_codec,
    )


def _run_record(ws: Workspace) -> Path:
    return ws.cache_dir / RUN_FILE


def _resumable(ws: Workspace, digest: str) -> bool:
    try:
        return json.loads(_run_record(ws).read_text()).get("digest") == digest
    except (FileNotFoundError, ValueError):
        return False


def run_generate(
    ws: Workspace,
    *,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    workers: int | None = None,
    ray: str | None = None,
    shard_size: int | None = None,
) -> GenerateResult:
    """Render the planned episodes and write the dataset.

    Args:
        ws: The task workspace (``r2r2r plan`` done).
        progress: Receives ``generate`` events: episodes done of all, demos/min and ETA.
        cancel: Set it to stop cleanly; run again to continue where it stopped.
        workers: Local worker processes (default ``task.generate.workers``).
        ray: Run the shards as Ray tasks: ``"auto"`` or a cluster address.
        shard_size: Episodes per shard (default: chosen from the episode count).

    Raises:
        R2R2RError: when the plans are missing or an asset cannot be read.
    """
    start = time.perf_counter()
    require_upstream(ws, STAGE)
    task = ws.load()
    digest = inputs_digest(ws, STAGE, task)
    if stage_status(ws, STAGE, task) == "fresh":
        manifest = read_manifest(ws, STAGE) or {}
        n = int(manifest.get("episodes", 0))
        report(progress, STAGE, n, n, "up to date")
        return GenerateResult(
            ws.dataset_dir, n, 0, 0, int(manifest.get("missing", 0)), 0.0, 0.0, up_to_date=True
        )

    plans, missing = _valid_plans(ws, task.generate.episodes)
    if not plans:
        raise R2R2RError(
            f"no valid plans in {ws.plans_dir}; run 'r2r2r plan {ws.root}' (see plans/rejected.json)"
        )
    report(progress, STAGE, 0, len(plans), "preparing the scene")
    sample = load_plan(plans[0][1])
    config = RendererConfig(
        scene=scene_config(ws, task, sample),
        randomisation=task.render.randomisation,
        instruction=task.instruction or task.name.replace("_", " "),
    )
    spec = dataset_spec(ws, sample, config)
    resume = _resumable(ws, digest)
    ws.cache_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(
        _run_record(ws), json.dumps({"digest": digest, "started_unix": time.time()}) + "\n"
    )
    jobs = [EpisodeJob(i, episode_seed(task.generate.seed, i), str(p)) for i, p in plans]

    physics = None
    if task.generate.physics_check:
        physics = PhysicsCheck(spec, load_part_meshes(ws.assets_dir))
    writer = DatasetWriter.open(
        ws, spec, resume=resume, checkpoint_every=task.generate.checkpoint_every
    )
    try:
        result = run_episodes(
            config,
            jobs,
            writer,
            workers=workers or task.generate.workers,
            ray=ray,
            shard_size=shard_size,
            progress=progress,
            cancel=cancel,
            physics=physics,
        )
    except BaseException:
        writer.close(publish=False)
        raise
    if result.cancelled:
        writer.close(publish=False)
        done = len(writer.done_episodes())
        return GenerateResult(
            writer.root, done, len(result.written), len(result.skipped), missing,
            time.perf_counter() - start, result.demos_per_minute, cancelled=True, engine=result,
            writer=writer.stats,
        )  # fmt: skip
    episodes = len(writer.done_episodes())
    writer.close()
    write_manifest(
        ws, STAGE, digest, episodes=episodes, missing=missing, cameras=list(spec.cameras),
        width=spec.width, height=spec.height, preset=config.scene.preset.name, seed=task.generate.seed,
        physics_passed=result.physics_passed,
    )  # fmt: skip
    with contextlib.suppress(FileNotFoundError):
        os.unlink(_run_record(ws))
    return GenerateResult(
        ws.dataset_dir, episodes, len(result.written), len(result.skipped), missing,
        time.perf_counter() - start, result.demos_per_minute, engine=result,
        writer=writer.stats,
    )  # fmt: skip
