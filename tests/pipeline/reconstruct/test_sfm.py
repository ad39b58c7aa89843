"""The check for photos SfM placed on the far side of the scene."""

from __future__ import annotations

import numpy as np

from pipeline.geometry import look_at
from pipeline.geometry.poses import as_matrix
from pipeline.reconstruct.sfm import mirrored_runs


def _orbit(azimuths_deg, radius=0.5, height=0.3) -> np.ndarray:
    """World-to-camera poses (OpenCV) on a circle, each looking at the origin."""
    return np.stack(
        [
            np.linalg.inv(
                as_matrix(look_at([radius * np.cos(a), radius * np.sin(a), height], [0, 0, 0]))
            )
            for a in np.radians(azimuths_deg)
        ]
    )


def test_two_photos_placed_on_the_far_side_are_found():
    az = np.arange(24) * 15.0
    az[8:10] += 180.0  # the faucet's trap: photos 8 and 9 registered behind the scene
    assert mirrored_runs(_orbit(az)) == [8, 9]


def test_an_orderly_orbit_and_close_ups_are_kept():
    assert mirrored_runs(_orbit(np.arange(24) * 15.0)) == []
    T = _orbit(np.arange(24) * 15.0)
    T[5:7] = _orbit([75.0, 90.0], radius=0.2, height=0.1)  # two close-ups, same side
    assert mirrored_runs(T) == []


def test_unregistered_photos_are_skipped_and_never_flagged():
    T = _orbit(np.arange(24) * 15.0)
    T[3] = np.nan
    T[12:14] = _orbit([0.0, 15.0])  # photos 12 and 13 placed at the start of the orbit
    assert mirrored_runs(T) == [12, 13]
