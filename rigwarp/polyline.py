"""Arc length along polylines: the measure by which fitting maps joints onto the geometric skeleton.

Curve paths of the geometric skeleton, logic joint chains and torso lines are all polylines
(n, 3) [mesh units]; these functions are the one place their (cumulative) arc length is taken
and points are read off at a given length.
"""

from __future__ import annotations

import numpy as np

__all__ = ["arc_lengths", "at_arc_length", "polyline_length"]


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length [mesh units] at each point of a polyline (n, 3), shape (n,), 0 at the first.

    A single point (or none) gives ``[0.0]``.
    """
    points = np.asarray(points, dtype=np.float64)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def polyline_length(points: np.ndarray) -> float:
    """Total arc length [mesh units] of a polyline (n, 3); 0 for one point or none.

    Summed segment by segment (``sum`` of the lengths, not the last :func:`arc_lengths`, whose
    running sum can differ in the last bit).
    """
    points = np.asarray(points, dtype=np.float64)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def at_arc_length(points: np.ndarray, along: np.ndarray, at) -> np.ndarray:
    """Points of a polyline (n, 3) at arc length(s) ``at``, linearly interpolated and clamped to its ends.

    Args:
        points: Shape (n, 3) (any (n, d) works).
        along: The polyline's :func:`arc_lengths` (or any increasing parameter), shape (n,).
        at: One arc length (gives shape (3,)) or several, shape (k,) (gives (k, 3)).
    """
    points = np.asarray(points, dtype=np.float64)
    return np.stack([np.interp(at, along, points[:, axis]) for axis in range(points.shape[1])], axis=-1)
