"""Export: write generated episodes into a LeRobot dataset, copy it out, validate it."""

from .action import action_names, compute_actions
from .episode import ACTION_SPACES, ActionSpace, DatasetSpec, RenderedEpisode
from .kinematics import ForwardKinematics, RobotKinematics, portable_mjcf, resolve_mjcf
from .writer import DatasetWriter, WriterStats, lerobot_features

__all__ = [
    "ACTION_SPACES",
    "ActionSpace",
    "DatasetSpec",
    "DatasetWriter",
    "ForwardKinematics",
    "RenderedEpisode",
    "RobotKinematics",
    "WriterStats",
    "action_names",
    "compute_actions",
    "lerobot_features",
    "portable_mjcf",
    "resolve_mjcf",
]
