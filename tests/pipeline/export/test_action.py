"""Property tests of the action spaces: each action reproduces the next state."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.export import DatasetSpec, RenderedEpisode, action_names, compute_actions
from pipeline.geometry import as_matrix

JOINTS = ("j1", "j2", "j3", "finger_a", "finger_b")


def _spec(action: str, n_eef: int = 1) -> DatasetSpec:
    return DatasetSpec(
        fps=30,
        cameras=("c",),
        height=4,
        width=4,
        joint_names=JOINTS,
        n_eef=n_eef,
        action=action,  # type: ignore[arg-type]
    )


def _episode(seed: int, t: int, n_eef: int = 1) -> RenderedEpisode:
    rng = np.random.default_rng(seed)
    quat = (
        Rotation.random(t * n_eef, rng=np.random.default_rng(seed))
        .as_quat(scalar_first=True)
        .reshape(t, n_eef, 4)
    )
    eef = np.concatenate([quat, rng.uniform(-1, 1, (t, n_eef, 3))], axis=-1).astype(np.float32)
    return RenderedEpisode(
        index=0,
        seed=seed,
        images={"c": np.zeros((t, 4, 4, 3), np.uint8)},
        joint_names=JOINTS,
        qpos=rng.uniform(-2, 2, (t, len(JOINTS))).astype(np.float32),
        gripper=rng.uniform(0, 1, t).astype(np.float32),
        T_world_eef=eef,
        T_world_part=np.zeros((t, 1, 7), np.float32) + np.array([1, 0, 0, 0, 0, 0, 0], np.float32),
        part_ids=("p",),
        randomisation={},
        fps=30,
        task="t",
    )


def _from6d(r6: np.ndarray) -> np.ndarray:
    """Gram-Schmidt back to a rotation matrix (Zhou et al.)."""
    a, b = r6[..., :3], r6[..., 3:]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(x * b, axis=-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), t=st.integers(2, 12))
def test_joint_action_is_the_next_arm_target_and_gripper(seed: int, t: int) -> None:
    spec = _spec("joint")
    ep = _episode(seed, t)
    a = compute_actions(spec, ep)
    assert action_names(spec) == ["j1", "j2", "j3", "gripper"]
    np.testing.assert_array_equal(a[:-1, :3], ep.qpos[1:, :3])
    np.testing.assert_array_equal(a[:-1, 3], ep.gripper[1:])
    np.testing.assert_array_equal(a[-1, :3], ep.qpos[-1, :3])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), t=st.integers(2, 12), n_eef=st.integers(1, 2))
def test_eef_absolute_and_delta_reproduce_the_next_pose(seed: int, t: int, n_eef: int) -> None:
    ep = _episode(seed, t, n_eef)
    M = as_matrix(ep.T_world_eef.astype(np.float64))
    absolute = compute_actions(_spec("eef_absolute", n_eef), ep).reshape(t, n_eef, 10)
    np.testing.assert_allclose(absolute[:-1, :, :3], M[1:, :, :3, 3], atol=1e-6)
    np.testing.assert_allclose(_from6d(absolute[:-1, :, 3:9]), M[1:, :, :3, :3], atol=1e-5)
    delta = compute_actions(_spec("eef_delta", n_eef), ep).reshape(t, n_eef, 10)
    np.testing.assert_allclose(M[:-1, :, :3, 3] + delta[:-1, :, :3], M[1:, :, :3, 3], atol=1e-5)
    np.testing.assert_allclose(
        _from6d(delta[:-1, :, 3:9]) @ M[:-1, :, :3, :3], M[1:, :, :3, :3], atol=1e-5
    )
    np.testing.assert_allclose(delta[-1, :, :3], 0.0, atol=1e-7)
    np.testing.assert_allclose(
        _from6d(delta[-1, :, 3:9]), np.broadcast_to(np.eye(3), (n_eef, 3, 3)), atol=1e-6
    )


def test_eef_action_names() -> None:
    assert action_names(_spec("eef_delta"))[:4] == ["dx", "dy", "dz", "drot6d_0"]
    assert action_names(_spec("eef_absolute", 2))[10] == "eef1.x"
    assert len(action_names(_spec("eef_absolute", 2))) == 20
