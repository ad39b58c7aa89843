"""Export: write generated episodes into a LeRobot dataset, copy it out, validate it."""

from .episode import ACTION_SPACES, ActionSpace, DatasetSpec, RenderedEpisode

__all__ = [
    "ACTION_SPACES",
    "ActionSpace",
    "DatasetSpec",
    "RenderedEpisode",
]
