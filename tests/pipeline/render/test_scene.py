"""The MjSpec scene: camera conventions, where things land in the image, robot placement."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.geometry import poses
from pipeline.render import (
    Scene,
    build_scene,
    load_plan,
    mujoco_to_opencv,
    opencv_to_mujoco,
    plan_files,
    robot_visual,
    scene_config,
)
from pipeline.render.scene import PART_PREFIX
from pipeline.task import Workspace

from ._fixture import make_workspace

unit = st.floats(-1.0, 1.0, allow_nan=False)


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return make_workspace(tmp_path_factory.mktemp("scene") / "task", episodes=1, frames=10, size=96)


@pytest.fixture(scope="module")
def scene(ws: Workspace) -> Scene:
    traj = load_plan(plan_files(ws.plans_dir)[0])
    return build_scene(scene_config(ws, ws.load(), traj))


@given(
    st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1),
    st.tuples(unit, unit, unit),
)
def test_opencv_mujoco_round_trip(q: tuple[float, ...], t: tuple[float, ...]) -> None:
    T = poses.pose(q, t)
    pos, quat = opencv_to_mujoco(T)
    back = mujoco_to_opencv(pos, quat)
    assert np.allclose(back[4:], T[4:], atol=1e-9)
    assert poses.rotation_angle_deg(back[:4], T[:4]) < 1e-5
    # MuJoCo's camera looks along its -z: the same direction as OpenCV's +z.
    R_cv = poses.as_matrix(T)[:3, :3]
    R_mj = poses.as_matrix(poses.pose(quat, pos))[:3, :3]
    assert np.allclose(-R_mj[:, 2], R_cv[:, 2], atol=1e-9)
    assert np.allclose(R_mj[:, 1], -R_cv[:, 1], atol=1e-9)


def test_nothing_collides_and_only_the_robot_has_joints(scene: Scene) -> None:
    m = scene.model
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    assert m.nmocap == 2 and set(scene.mocap) == {"cube", "pad"}
    assert m.nq == len(scene.joint_qpos) == 9


def _silhouette_centre(scene: Scene, camera: str, part: str) -> np.ndarray:
    r = mujoco.Renderer(scene.model, scene.config.height, scene.config.width)
    try:
        r.enable_segmentation_rendering()
        r.update_scene(scene.data, scene.camera_ids[camera])
        seg = r.render()
    finally:
        r.close()
    body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, PART_PREFIX + part)
    geoms = np.flatnonzero(scene.model.geom_bodyid == body)
    mask = np.isin(seg[..., 0], geoms) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
    assert mask.sum() > 4
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


def test_a_part_lands_where_the_opencv_camera_model_says(scene: Scene) -> None:
    cam = next(c for c in scene.config.cameras if c.name == "demo")
    traj_parts = np.array([poses.pose(xyz=(0.03, -0.02, 0.03)), poses.pose(xyz=(5.0, 5.0, -3.0))])
    scene.set_frame(np.zeros(0, np.int64), np.zeros(0), traj_parts, ("cube", "pad"))
    got = _silhouette_centre(scene, "demo", "cube")
    h, w = scene.config.height, scene.config.width
    f = (h / 2) / np.tan(np.radians(cam.fovy_deg) / 2)
    p = poses.transform_points(poses.invert(cam.T_cam), traj_parts[:1, 4:])[0]
    want = np.array([f * p[0] / p[2] + w / 2 - 0.5, f * p[1] / p[2] + h / 2 - 0.5])
    assert np.linalg.norm(got - want) < 1.5
    # Moving the part moves its image the way the camera model says.
    moved = traj_parts.copy()
    moved[0, 4:] += poses.as_matrix(cam.T_cam)[:3, 0] * 0.05  # along the camera's x (image right)
    scene.set_frame(np.zeros(0, np.int64), np.zeros(0), moved, ("cube", "pad"))
    assert _silhouette_centre(scene, "demo", "cube")[0] > got[0] + 3


def test_robot_in_the_scene_matches_the_planners_forward_kinematics(
    ws: Workspace, scene: Scene
) -> None:
    traj = load_plan(plan_files(ws.plans_dir)[0])
    robot = robot_visual(ws.load().plan.robot)
    adr = scene.qpos_addresses(traj.joint_names)
    for t in (0, traj.length // 2, traj.length - 1):
        scene.set_frame(adr, traj.qpos[t], traj.T_world_part[t], traj.part_ids)
        eef = poses.compose(scene.body_pose(scene.ee_body_ids[0]), robot.T_body_tcp[0])
        assert np.allclose(eef[4:], traj.T_world_eef[t, 0, 4:], atol=1e-6)
        assert poses.rotation_angle_deg(eef[:4], traj.T_world_eef[t, 0, :4]) < 1e-3
    # Moving the base moves the hand rigidly with it.
    shifted = np.asarray(scene.config.T_world_base, np.float64).copy()
    shifted[5] += 0.1
    scene.set_base(shifted)
    scene.set_frame(adr, traj.qpos[-1], traj.T_world_part[-1], traj.part_ids)
    eef = poses.compose(scene.body_pose(scene.ee_body_ids[0]), robot.T_body_tcp[0])
    assert np.allclose(eef[4:], traj.T_world_eef[-1, 0, 4:] + [0, 0.1, 0], atol=1e-6)
    scene.set_base(scene.config.T_world_base)


def test_unknown_joint_names_are_reported(scene: Scene) -> None:
    with pytest.raises(KeyError, match="elbow"):
        scene.qpos_addresses(("joint1", "elbow"))


def test_second_camera_sees_the_work_area_from_another_side(scene: Scene) -> None:
    demo, side = (next(c for c in scene.config.cameras if c.name == n) for n in ("demo", "side"))
    centre = np.asarray(scene.config.centre)
    for cam in (demo, side):
        p = poses.transform_points(poses.invert(cam.T_cam), centre[None])[0]
        assert p[2] > 0 and np.hypot(p[0], p[1]) / p[2] < 0.3
    angle = poses.rotation_angle_deg(demo.T_cam[:4], side.T_cam[:4])
    assert 30.0 < float(angle) < 120.0


def test_scene_config_is_picklable_for_workers(scene: Scene, tmp_path: Path) -> None:
    import pickle

    again = pickle.loads(pickle.dumps(scene.config))
    assert again == scene.config
