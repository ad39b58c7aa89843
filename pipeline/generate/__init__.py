"""``r2r2r generate``: the parallel, resumable rendering engine and the stage around it."""

from .engine import (
    EngineResult,
    EpisodeJob,
    EpisodeSink,
    PhysicsCheck,
    ShardResult,
    render_shard,
    run_episodes,
    shard_jobs,
)
from .stage import GenerateResult, dataset_spec, run_generate

__all__ = [
    "EngineResult",
    "EpisodeJob",
    "EpisodeSink",
    "GenerateResult",
    "PhysicsCheck",
    "ShardResult",
    "dataset_spec",
    "render_shard",
    "run_episodes",
    "run_generate",
    "shard_jobs",
]
