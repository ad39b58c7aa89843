"""Damage a dataset on purpose: rewrite one episode's rows in its parquet file."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq


def edit_episode(root: Path, episode: int, edit: Callable[[pd.DataFrame], pd.DataFrame]) -> None:
    """Apply ``edit`` to the rows of one episode in whichever data file holds it."""
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path)
        df = table.to_pandas()
        mask = df["episode_index"] == episode
        if not mask.any():
            continue
        edited = edit(df[mask].copy())
        out = pd.concat(
            [df[~mask & (df.index < mask.idxmax())], edited, df[~mask & (df.index > mask.idxmax())]]
        )
        pq.write_table(pa.Table.from_pandas(out, schema=table.schema, preserve_index=False), path)
        return
    raise AssertionError(f"episode {episode} not found")


def set_vector(
    df: pd.DataFrame, column: str, frames: slice, col: int, value: float
) -> pd.DataFrame:
    vals = np.stack(list(df[column])).astype(np.float32)
    if vals.ndim == 1:  # LeRobot stores shape-(1,) features as scalars
        vals[frames] = value
        df[column] = vals
    else:
        vals[frames, col] = value
        df[column] = list(vals)
    return df
