"""Rendering whole episodes: shapes, determinism per seed, what the randomisation changes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.export import DatasetSpec
from pipeline.geometry import poses
from pipeline.render import (
    PRESETS,
    EpisodeRenderer,
    RenderCancelled,
    RendererConfig,
    Trajectory,
    episode_seed,
    load_plan,
    opencv_to_mujoco,
    plan_files,
    robot_visual,
    scene_config,
)
from pipeline.task import Workspace

from ._fixture import make_workspace


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return make_workspace(
        tmp_path_factory.mktemp("renderer") / "task", episodes=2, frames=10, size=48, wrist=True
    )


@pytest.fixture(scope="module")
def trajs(ws: Workspace) -> list[Trajectory]:
    return [load_plan(p) for p in plan_files(ws.plans_dir).values()]


@pytest.fixture(scope="module")
def config(ws: Workspace, trajs: list[Trajectory]) -> RendererConfig:
    task = ws.load()
    return RendererConfig(
        scene_config(ws, task, trajs[0]), task.render.randomisation, task.instruction
    )


@pytest.fixture(scope="module")
def renderer(config: RendererConfig):
    with EpisodeRenderer(config) as r:
        yield r


def test_episode_has_every_camera_and_fits_the_dataset_contract(
    renderer: EpisodeRenderer, trajs: list[Trajectory]
) -> None:
    traj = trajs[0]
    ep = renderer.render(traj, seed=episode_seed(7, traj.index))
    assert renderer.camera_names == ("demo", "side", "wrist")
    spec = DatasetSpec(
        fps=traj.fps, cameras=renderer.camera_names, height=48, width=48,
        joint_names=traj.joint_names, n_eef=1,
    )  # fmt: skip
    ep.check(spec)
    for cam in renderer.camera_names:
        img = ep.images[cam]
        assert img.dtype == np.uint8 and img.shape == (traj.length, 48, 48, 3)
        assert img.std() > 5  # a scene, not a blank frame
    assert ep.task == "put the cube on the pad"
    assert np.array_equal(ep.T_world_part, traj.T_world_part.astype(np.float32))
    record = json.loads(json.dumps(ep.randomisation))
    assert record["seed"] == ep.seed and record["placement"]["cube"]["episode"] == traj.index
    assert record["plan_seed"] == traj.plan_seed and record["preset"] == "default"
    # The pose each exterior camera rendered from, as the model holds it (the wrist moves).
    assert set(record["cameras"]) == {"demo", "side"}
    for cam in ("demo", "side"):
        pos, quat = opencv_to_mujoco(record["cameras"][cam]["T_world_cam"])
        cid = renderer.scene.camera_ids[cam]
        np.testing.assert_allclose(renderer.scene.model.cam_pos[cid], pos, atol=1e-9)
        np.testing.assert_allclose(renderer.scene.model.cam_quat[cid], quat, atol=1e-9)
        assert record["cameras"][cam]["fovy_deg"] > 0


def test_same_seed_same_pixels_whatever_was_rendered_before(
    config: RendererConfig, renderer: EpisodeRenderer, trajs: list[Trajectory]
) -> None:
    a = renderer.render(trajs[0], seed=11)
    renderer.render(trajs[1], seed=12)  # leaves other lights, cameras and looks in the model
    b = renderer.render(trajs[0], seed=11)
    with EpisodeRenderer(config) as fresh:
        c = fresh.render(trajs[0], seed=11)
    for cam in a.images:
        assert np.array_equal(a.images[cam], b.images[cam])
        assert np.array_equal(a.images[cam], c.images[cam])
    assert a.randomisation == c.randomisation
    d = renderer.render(trajs[0], seed=99)
    assert not np.array_equal(a.images["demo"], d.images["demo"])


def test_joint_noise_only_moves_the_approach_and_keeps_ee_consistent(
    ws: Workspace, renderer: EpisodeRenderer, trajs: list[Trajectory]
) -> None:
    traj = trajs[0]
    ep = renderer.render(traj, seed=3)
    approach = traj.phase == 0
    moved = np.abs(ep.qpos - traj.qpos.astype(np.float32)).max(axis=1)
    assert moved[0] > 1e-4
    assert np.all(moved[~approach] == 0.0)
    assert np.all(ep.qpos[:, 7:] == traj.qpos[:, 7:].astype(np.float32))  # fingers untouched
    # The recorded end-effector is where the drawn joints put it.
    robot = robot_visual(ws.load().plan.robot)
    sc = renderer.scene
    adr = sc.qpos_addresses(traj.joint_names)
    for t in range(traj.length):
        sc.set_frame(adr, ep.qpos[t].astype(np.float64), traj.T_world_part[t], traj.part_ids)
        eef = poses.compose(sc.body_pose(sc.ee_body_ids[0]), robot.T_body_tcp[0])
        assert np.allclose(eef[4:], ep.T_world_eef[t, 0, 4:], atol=2e-5)
    assert np.allclose(ep.T_world_eef[~approach], traj.T_world_eef[~approach].astype(np.float32))


def test_without_randomisation_every_seed_looks_the_same(
    ws: Workspace, trajs: list[Trajectory]
) -> None:
    task = ws.load()
    off = task.render.randomisation.model_copy(
        update={
            "lights": False,
            "camera": False,
            "table_texture": False,
            "background_texture": False,
            "robot_joints": False,
        }
    )
    config = RendererConfig(scene_config(ws, task, trajs[0]), off, task.instruction)
    with EpisodeRenderer(config) as r:
        a, b = r.render(trajs[0], seed=1), r.render(trajs[0], seed=2)
    for cam in a.images:
        assert np.array_equal(a.images[cam], b.images[cam])
    assert np.array_equal(a.qpos, b.qpos)


def test_cancel_stops_mid_episode(renderer: EpisodeRenderer, trajs: list[Trajectory]) -> None:
    calls = []

    def cancel() -> bool:
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(RenderCancelled):
        renderer.render(trajs[0], seed=1, cancel=cancel)
    assert len(calls) == 4


def test_presets_trade_cost_for_quality() -> None:
    d, h = PRESETS["default"], PRESETS["high"]
    assert not (d.shadows or d.reflections or d.msaa_samples) and d.robot_triangles
    assert h.shadows and h.reflections and h.msaa_samples > 0 and h.robot_triangles is None


def test_high_quality_draws_the_full_meshes(ws: Workspace, trajs: list[Trajectory]) -> None:
    task = ws.load()
    task.render.quality = "high"
    cfg = scene_config(ws, task, trajs[0])
    assert cfg.robot_meshes == () and cfg.preset.shadows
    low = scene_config(ws, ws.load(), trajs[0])
    assert len(low.robot_meshes) > 50


def test_a_plan_for_another_robot_is_a_user_error(
    renderer: EpisodeRenderer, trajs: list[Trajectory]
) -> None:
    from dataclasses import replace

    from pipeline.errors import R2R2RError

    wrong = replace(trajs[0], joint_names=("shoulder", *trajs[0].joint_names[1:]))
    with pytest.raises(R2R2RError, match="robot model"):
        renderer.render(wrong, seed=1)
    ghost = replace(trajs[0], part_ids=("cube", "ghost"))
    with pytest.raises(R2R2RError, match="ghost"):
        renderer.render(ghost, seed=1)


def test_reports_which_opengl_renderer_draws(renderer: EpisodeRenderer) -> None:
    assert renderer.gl_renderer  # "llvmpipe (...)" on a CPU, the GPU's name elsewhere
