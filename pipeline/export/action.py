"""The ``action`` a dataset stores, in one of three spaces (``task.json`` ``generate.action``).

- ``joint``: next-step joint position targets of the arm joints (rad or m), then the
  gripper command per end-effector (absolute, 0 open .. 1 closed).
- ``eef_absolute``: per end-effector the next-step pose: ``x y z`` (m, table frame), the
  rotation as 6 numbers (the first two columns of the rotation matrix, Zhou et al.
  2019), then the gripper command.
- ``eef_delta``: per end-effector the step to the next pose: ``dx dy dz`` (m, table
  frame), the rotation ``R[t+1] R[t]^T`` as 6 numbers, then the gripper command.

The last frame's action holds the last state (zero step for ``eef_delta``).
"""

from __future__ import annotations

import re

import numpy as np

from ..geometry import as_matrix
from .episode import DatasetSpec, RenderedEpisode

_GRIPPER_NAME = re.compile(r"finger|gripper|jaw|knuckle|driver|coupler|follower|spring_link|pad")


def gripper_joint_names(spec: DatasetSpec) -> tuple[str, ...]:
    """The joints the gripper command drives: ``spec.gripper_joints``, else guessed by name."""
    if spec.gripper_joints:
        return spec.gripper_joints
    return tuple(n for n in spec.joint_names if _GRIPPER_NAME.search(n.lower()))


def arm_joint_indices(spec: DatasetSpec) -> np.ndarray:
    """Columns of ``qpos`` that are arm joints (everything but the gripper joints)."""
    grip = set(gripper_joint_names(spec))
    return np.array([i for i, n in enumerate(spec.joint_names) if n not in grip], dtype=np.int64)


def _eef_prefixes(n_eef: int) -> list[str]:
    return [""] if n_eef == 1 else [f"eef{e}." for e in range(n_eef)]


def gripper_names(n_eef: int) -> list[str]:
    """Names of the per-end-effector gripper command columns."""
    return ["gripper"] if n_eef == 1 else [f"eef{e}.gripper" for e in range(n_eef)]


def eef_pose_names(n_eef: int) -> list[str]:
    """Names of ``observation.eef_pose`` columns: wxyz_xyz per end-effector."""
    return [p + c for p in _eef_prefixes(n_eef) for c in ("qw", "qx", "qy", "qz", "x", "y", "z")]


def action_names(spec: DatasetSpec) -> list[str]:
    """Names of the ``action`` columns, in order."""
    if spec.action == "joint":
        return [spec.joint_names[i] for i in arm_joint_indices(spec)] + gripper_names(spec.n_eef)
    pos = ("dx", "dy", "dz") if spec.action == "eef_delta" else ("x", "y", "z")
    rot = tuple(f"{'d' if spec.action == 'eef_delta' else ''}rot6d_{k}" for k in range(6))
    return [p + c for p in _eef_prefixes(spec.n_eef) for c in (*pos, *rot, "gripper")]


def rot6d(R: np.ndarray) -> np.ndarray:
    """``(..., 6)``: the first two columns of ``(..., 3, 3)`` rotation matrices, column after column."""
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def gripper_matrix(ep: RenderedEpisode, n_eef: int) -> np.ndarray:
    """``(T, E)`` gripper commands; a ``(T,)`` command is shared by every end-effector."""
    g = np.asarray(ep.gripper, dtype=np.float32)
    if g.ndim == 1:
        g = np.repeat(g[:, None], n_eef, axis=1)
    return g


def _next(a: np.ndarray) -> np.ndarray:
    return np.concatenate([a[1:], a[-1:]], axis=0)


def compute_actions(spec: DatasetSpec, ep: RenderedEpisode) -> np.ndarray:
    """``(T, A) float32`` actions for every frame of ``ep`` (see the module docstring)."""
    grip = _next(gripper_matrix(ep, spec.n_eef))
    if spec.action == "joint":
        q = np.asarray(ep.qpos, dtype=np.float64)[:, arm_joint_indices(spec)]
        return np.concatenate([_next(q), grip], axis=1).astype(np.float32)
    M = as_matrix(np.asarray(ep.T_world_eef, dtype=np.float64))  # (T, E, 4, 4)
    M_next = _next(M)
    if spec.action == "eef_absolute":
        pos, R = M_next[..., :3, 3], M_next[..., :3, :3]
    else:
        pos = M_next[..., :3, 3] - M[..., :3, 3]
        R = M_next[..., :3, :3] @ np.swapaxes(M[..., :3, :3], -1, -2)
    per_eef = np.concatenate([pos, rot6d(R), grip[..., None]], axis=-1)  # (T, E, 10)
    return per_eef.reshape(per_eef.shape[0], -1).astype(np.float32)
