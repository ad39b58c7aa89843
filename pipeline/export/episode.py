"""The values that cross from ``r2r2r generate`` into the dataset writer.

:class:`DatasetSpec` fixes the dataset's schema once per run (cameras, image
size, joints, action space); :class:`RenderedEpisode` is one rendered,
kinematically consistent episode, ready to be written frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .kinematics import RobotKinematics

ActionSpace = Literal["joint", "eef_absolute", "eef_delta"]
ACTION_SPACES: tuple[ActionSpace, ...] = ("joint", "eef_absolute", "eef_delta")
VideoCodec = Literal["h264", "av1"]
VIDEO_CODECS: tuple[VideoCodec, ...] = ("h264", "av1")


@dataclass(frozen=True)
class DatasetSpec:
    """The schema of one generated dataset, fixed for the whole run.

    Attributes:
        fps: Control rate of the planned trajectories, frames per second.
        cameras: Rendered camera names; each becomes ``observation.images.<name>``.
        height: Image height in pixels.
        width: Image width in pixels.
        joint_names: Every robot joint in ``qpos`` order (gripper joints included).
        n_eef: Number of end-effectors (1, or 2 for a bimanual robot).
        action: ``"joint"`` (next-step joint targets, gripper absolute),
            ``"eef_absolute"`` or ``"eef_delta"`` (xyz + 6D rotation + gripper per
            end-effector; the delta is to the next step, in the world frame).
        robot: Robot name, as in ``task.json`` ``plan.robot.name``.
        joint_limits: ``(lo, hi)`` per joint (rad or m; None or infinite bounds where unlimited),
            stored in the dataset so ``r2r2r validate`` does not need the robot model;
            None reads them from ``kinematics``' MJCF when the writer opens.
        kinematics: The robot model for forward kinematics (validate, physics check);
            None skips those checks.
        gripper_joints: Joints the gripper command drives (left out of the joint action);
            empty guesses them by name (``finger``, ``gripper``, ...).
        part_ids: Part ids in ``T_world_part`` order; empty takes the first episode's.
        use_videos: Store images as video (LeRobot's default) rather than PNG frames.
        video_codec: ``"h264"`` (fast to encode on a CPU, the default) or ``"av1"``
            (LeRobot's default, smaller files); see ``pipeline.export._lerobot.rgb_encoder``.
    """

    fps: float
    cameras: tuple[str, ...]
    height: int
    width: int
    joint_names: tuple[str, ...]
    n_eef: int
    action: ActionSpace = "joint"
    robot: str = "panda"
    joint_limits: tuple[tuple[float, float] | None, ...] | None = None
    kinematics: RobotKinematics | None = None
    gripper_joints: tuple[str, ...] = ()
    part_ids: tuple[str, ...] = ()
    use_videos: bool = True
    video_codec: VideoCodec = "h264"

    def __post_init__(self) -> None:
        if self.action not in ACTION_SPACES:
            raise ValueError(f"action must be one of {ACTION_SPACES}, not {self.action!r}")
        if self.video_codec not in VIDEO_CODECS:
            raise ValueError(f"video_codec must be one of {VIDEO_CODECS}, not {self.video_codec!r}")
        if self.fps <= 0 or self.height <= 0 or self.width <= 0 or self.n_eef <= 0:
            raise ValueError("fps, height, width and n_eef must be positive")
        if not self.cameras or not self.joint_names:
            raise ValueError("a dataset needs at least one camera and one joint")
        if self.joint_limits is not None and len(self.joint_limits) != len(self.joint_names):
            raise ValueError("joint_limits needs one (lo, hi) pair per joint")
        if any("/" in c or not c for c in self.cameras):
            raise ValueError("camera names must be non-empty and must not contain '/'")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError("camera names must be unique")
        if self.kinematics is not None and len(self.kinematics.eef_frames) != self.n_eef:
            raise ValueError("kinematics needs one end-effector frame per end-effector")
        if round(self.fps) != self.fps:
            raise ValueError(
                f"a LeRobot dataset needs a whole number of frames per second, not {self.fps}"
            )


@dataclass(frozen=True, eq=False)
class RenderedEpisode:
    """One rendered episode, every array indexed by frame ``t`` in ``[0, T)``.

    Attributes:
        index: Episode index in the run (the plan's episode index); unique.
        seed: The seed this episode was planned and rendered with.
        images: Camera name -> ``(T, H, W, 3) uint8`` RGB frames.
        joint_names: Joint names in ``qpos`` column order.
        qpos: ``(T, J) float32`` joint positions (rad or m), gripper joints included.
        gripper: ``(T,) float32`` gripper command in [0 = open, 1 = closed] (``(T, E)``
            for one command per end-effector).
        T_world_eef: ``(T, E, 7) float32`` end-effector poses, wxyz_xyz, world frame.
        T_world_part: ``(T, P, 7) float32`` part poses, wxyz_xyz, world frame.
        part_ids: Part ids in ``T_world_part`` order.
        randomisation: What was randomised for this episode (JSON-able).
        fps: Frames per second (must equal the dataset's).
        task: The language instruction (``task.json`` ``instruction``).
        phase: Optional ``(T,) uint8`` plan phase (0 approach, 1 close, 2 transport,
            3 open, 4 retreat); lets ``r2r2r validate`` check the transport phase.
        grasped: Optional part id held by each end-effector during transport.
        source_demo: Optional name of the demo this episode was made from.
    """

    index: int
    seed: int
    images: dict[str, np.ndarray]
    joint_names: tuple[str, ...]
    qpos: np.ndarray
    gripper: np.ndarray
    T_world_eef: np.ndarray
    T_world_part: np.ndarray
    part_ids: tuple[str, ...]
    randomisation: dict[str, Any]
    fps: float
    task: str
    phase: np.ndarray | None = None
    grasped: tuple[str | None, ...] = field(default=())
    source_demo: str = ""

    @property
    def length(self) -> int:
        """Number of frames ``T``."""
        return int(self.qpos.shape[0])

    def check(self, spec: DatasetSpec) -> None:
        """Raise ValueError when this episode does not fit ``spec`` or its arrays disagree."""
        t = self.length
        if t < 2:
            raise ValueError(f"episode {self.index} has {t} frames; at least 2 are needed")
        if spec.part_ids and tuple(self.part_ids) != tuple(spec.part_ids):
            raise ValueError(
                f"episode {self.index} parts {self.part_ids} != dataset parts {spec.part_ids}"
            )
        if tuple(self.joint_names) != tuple(spec.joint_names):
            raise ValueError(
                f"episode {self.index} joints {self.joint_names} != dataset joints {spec.joint_names}"
            )
        if abs(float(self.fps) - float(spec.fps)) > 1e-6:
            raise ValueError(f"episode {self.index} fps {self.fps} != dataset fps {spec.fps}")
        shapes = {
            "qpos": (self.qpos.shape, (t, len(spec.joint_names))),
            "gripper": (self.gripper.shape, (t,) if self.gripper.ndim == 1 else (t, spec.n_eef)),
            "T_world_eef": (self.T_world_eef.shape, (t, spec.n_eef, 7)),
            "T_world_part": (self.T_world_part.shape, (t, len(self.part_ids), 7)),
        }
        if self.phase is not None:
            shapes["phase"] = (self.phase.shape, (t,))
        for cam in spec.cameras:
            if cam not in self.images:
                raise ValueError(f"episode {self.index} has no images for camera '{cam}'")
            shapes[f"images[{cam}]"] = (self.images[cam].shape, (t, spec.height, spec.width, 3))
        for name, (got, want) in shapes.items():
            if tuple(got) != tuple(want):
                raise ValueError(
                    f"episode {self.index} {name} has shape {tuple(got)}, expected {want}"
                )
        for cam in spec.cameras:
            if self.images[cam].dtype != np.uint8:
                raise ValueError(f"episode {self.index} images[{cam}] must be uint8")
        for name in ("qpos", "gripper", "T_world_eef", "T_world_part"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"episode {self.index} {name} holds NaN or infinity")
