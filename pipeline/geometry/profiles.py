"""Time profiles of point-to-point motion."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def min_jerk(s: npt.ArrayLike) -> F64:
    """The minimum-jerk profile ``10 s^3 - 15 s^4 + 6 s^5`` of ``s`` clipped to [0, 1].

    The path fraction of a smooth reach from rest to rest (Flash and Hogan, 1985): the
    shape of human arm motion, and of the robot moves planned here.
    """
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)
