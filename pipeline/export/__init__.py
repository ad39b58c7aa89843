"""Export: write generated episodes into a LeRobot dataset, copy it out, validate it."""

from .action import action_names, compute_actions
from .episode import ACTION_SPACES, ActionSpace, DatasetSpec, RenderedEpisode
from .export import ExportResult, export_dataset, run_export
from .kinematics import ForwardKinematics, RobotKinematics, portable_mjcf, resolve_mjcf
from .physics import PhysicsResult, PhysicsSettings, PhysicsSummary, check_dataset
from .validate import EpisodeCheck, Tolerances, ValidationReport, validate_dataset
from .writer import DatasetWriter, WriterStats, lerobot_features

__all__ = [
    "ACTION_SPACES",
    "ActionSpace",
    "DatasetSpec",
    "DatasetWriter",
    "EpisodeCheck",
    "ExportResult",
    "ForwardKinematics",
    "PhysicsResult",
    "PhysicsSettings",
    "PhysicsSummary",
    "RenderedEpisode",
    "RobotKinematics",
    "Tolerances",
    "ValidationReport",
    "WriterStats",
    "action_names",
    "check_dataset",
    "compute_actions",
    "export_dataset",
    "lerobot_features",
    "portable_mjcf",
    "resolve_mjcf",
    "run_export",
    "validate_dataset",
]
