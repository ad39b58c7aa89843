"""What the renderer needs to know about a robot, read from the planner's ``RobotSpec``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geometry import look_at, poses
from ..task.sections import RobotSettings
from .scene import Pose7

# The wrist camera in the TCP frame (z along the approach, y along the jaw-closing axis):
# behind and beside the jaws, looking just past the fingertips.
_WRIST_EYE = (0.065, 0.0, -0.045)
_WRIST_TARGET = (0.0, 0.0, 0.06)


@dataclass(frozen=True)
class RobotVisual:
    """A robot as the renderer sees it.

    Attributes:
        name: Robot name (``task.json`` ``plan.robot.name``).
        mjcf: The robot's MJCF file.
        ee_bodies: The body each end-effector (TCP) is fixed to, in ``T_world_eef`` order.
        T_body_tcp: Each TCP in its body's frame.
        T_center_base: The planner's default base pose relative to the workspace centre.
        joint_names: Every robot joint, in the plans' ``qpos`` order.
        joint_limits: ``(lo, hi)`` per joint.
        gripper_joints: Joints the gripper commands drive, every arm.
    """

    name: str
    mjcf: Path
    ee_bodies: tuple[str, ...]
    T_body_tcp: tuple[Pose7, ...]
    T_center_base: Pose7
    joint_names: tuple[str, ...]
    joint_limits: tuple[tuple[float, float], ...]
    gripper_joints: tuple[str, ...] = ()

    def wrist_T_body_cam(self) -> Pose7:
        """Default ``T_body_cam`` (OpenCV) of a wrist camera on the first end-effector's body."""
        T_tcp_cam = look_at(_WRIST_EYE, _WRIST_TARGET, up=(1.0, 0.0, 0.0))
        return tuple(float(v) for v in poses.compose(self.T_body_tcp[0], T_tcp_cam))  # type: ignore[return-value]


def robot_visual(settings: RobotSettings, root: Path | None = None) -> RobotVisual:
    """Resolve ``task.plan.robot`` (a built-in name or a custom MJCF).

    Raises:
        R2R2RError: for an unknown robot or a model that cannot be loaded.
    """
    from ..plan.robots import robot_from_settings  # the planner (mink, ...) loads only when asked

    spec = robot_from_settings(settings, root)
    return RobotVisual(
        name=spec.name,
        mjcf=Path(spec.mjcf),
        ee_bodies=tuple(body for body, _ in spec.tcp_mounts),
        T_body_tcp=tuple(tuple(float(v) for v in T) for _, T in spec.tcp_mounts),  # type: ignore[misc]
        T_center_base=tuple(float(v) for v in spec.T_center_base),  # type: ignore[arg-type]
        joint_names=tuple(spec.joint_names),
        joint_limits=tuple(
            (float(lo), float(hi)) for lo, hi in np.asarray(spec.joint_limits).reshape(-1, 2)
        ),
        gripper_joints=tuple(j for arm in spec.arms for j in arm.gripper_joints),
    )
