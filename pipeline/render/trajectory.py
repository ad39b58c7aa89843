"""One planned episode, as the renderer reads it from ``plans/episode_<i>.npz``.

The file format is the plan stage's (``docs/formats.md`` "plans/"); this is its reader.
"""

from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import R2R2RError

_PLAN_FILE = re.compile(r"^episode_(\d{6,})\.npz$")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Everything to pose per frame ``t`` in ``[0, T)``; poses are wxyz_xyz, world frame.

    Attributes:
        index: The plan's episode index.
        plan_seed: The seed the plan sampled this episode with.
        robot: Robot name.
        joint_names: Robot joints in ``qpos`` column order (gripper joints included).
        qpos: ``(T, J)`` joint positions (rad or m).
        gripper: ``(T,)`` gripper command in [0 = open, 1 = closed] (``(T, E)`` per
            end-effector when the plan gives one per arm).
        T_world_eef: ``(T, E, 7)`` end-effector poses.
        part_ids: Part ids in ``T_world_part`` order.
        T_world_part: ``(T, P, 7)`` part poses.
        phase: ``(T,)`` uint8: 0 approach, 1 close, 2 transport, 3 open, 4 retreat.
        placement_json: The sampled placement, JSON text.
        fps: Frames per second.
        T_world_base: ``(7,)`` the robot base pose the plan used, when it records one.
    """

    index: int
    plan_seed: int
    robot: str
    joint_names: tuple[str, ...]
    qpos: np.ndarray
    gripper: np.ndarray
    T_world_eef: np.ndarray
    part_ids: tuple[str, ...]
    T_world_part: np.ndarray
    phase: np.ndarray
    placement_json: str
    fps: float
    T_world_base: np.ndarray | None = None

    @property
    def length(self) -> int:
        """Frames ``T``."""
        return int(self.qpos.shape[0])


def plan_files(plans_dir: Path) -> dict[int, Path]:
    """Episode index -> plan file, for every ``episode_<i>.npz`` in ``plans_dir``."""
    out: dict[int, Path] = {}
    if Path(plans_dir).is_dir():
        for p in Path(plans_dir).iterdir():
            m = _PLAN_FILE.match(p.name)
            if m:
                out[int(m.group(1))] = p
    return dict(sorted(out.items()))


def _str(value: np.ndarray) -> str:
    return str(value.item() if value.ndim == 0 else value)


def load_plan(path: Path) -> Trajectory:
    """Read one plan file.

    Raises:
        R2R2RError: when the file is missing, unreadable or inconsistent.
    """
    path = Path(path)
    m = _PLAN_FILE.match(path.name)
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise R2R2RError(f"cannot read plan {path} ({exc}); run 'r2r2r plan' again") from None
    try:
        qpos = np.asarray(a["qpos"], np.float64)
        t = qpos.shape[0]
        traj = Trajectory(
            index=int(m.group(1)) if m else int(a.get("index", np.array(0))),
            plan_seed=int(a["seed"]),
            robot=_str(a["robot"]),
            joint_names=tuple(str(n) for n in a["joint_names"]),
            qpos=qpos,
            gripper=np.asarray(a["gripper"], np.float64),
            T_world_eef=np.asarray(a["T_world_eef"], np.float64).reshape(t, -1, 7),
            part_ids=tuple(str(p) for p in a["part_ids"]),
            T_world_part=np.asarray(a["T_world_part"], np.float64).reshape(t, -1, 7),
            phase=np.asarray(a["phase"], np.uint8).reshape(t),
            placement_json=_str(a["placement_json"]) if "placement_json" in a else "{}",
            fps=float(a["fps"]),
            T_world_base=np.asarray(a["T_world_base"], np.float64).reshape(-1, 7)[0]
            if "T_world_base" in a
            else None,
        )
    except (KeyError, ValueError) as exc:
        raise R2R2RError(f"plan {path} is malformed ({exc}); run 'r2r2r plan' again") from None
    if qpos.ndim != 2 or qpos.shape[1] != len(traj.joint_names) or t < 2:
        raise R2R2RError(
            f"plan {path} has qpos {qpos.shape} for {len(traj.joint_names)} joints; run 'r2r2r plan' again"
        )
    if traj.T_world_part.shape[1] != len(traj.part_ids):
        raise R2R2RError(
            f"plan {path} poses {len(traj.part_ids)} parts inconsistently; run 'r2r2r plan' again"
        )
    return traj
