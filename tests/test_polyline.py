"""Tests of rigwarp.polyline: cumulative arc length and points read off at a length."""

from __future__ import annotations

import numpy as np

from rigwarp.polyline import arc_lengths, at_arc_length


def test_arc_lengths_accumulate_segment_lengths_from_zero():
    """An L of a 3-4-5 leg and a 2-unit leg measures 0, 5, 7; one point measures 0."""
    points = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 2.0]])
    np.testing.assert_allclose(arc_lengths(points), [0.0, 5.0, 7.0])
    np.testing.assert_array_equal(arc_lengths(points[:1]), [0.0])


def test_at_arc_length_interpolates_and_clamps_to_the_ends():
    """Read the midpoint of each leg, one point as (3,), several as (k, 3), and clamp past either end."""
    points = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 2.0]])
    along = arc_lengths(points)
    np.testing.assert_allclose(at_arc_length(points, along, 2.5), [1.5, 2.0, 0.0])
    several = at_arc_length(points, along, np.array([-1.0, 6.0, 99.0]))
    assert several.shape == (3, 3)
    np.testing.assert_allclose(several, [[0.0, 0.0, 0.0], [3.0, 4.0, 1.0], [3.0, 4.0, 2.0]])
