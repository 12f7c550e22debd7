"""Dual-quaternion skinning keeps a twisted joint's volume where linear blend skinning collapses it."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks.bench_skin import dual_quaternion_blend, linear_blend, twist_collapse


def test_dual_quaternion_blend_of_one_joint_is_its_rigid_motion():
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(20, 3))
    motion = np.eye(4)
    motion[:3, :3] = Rotation.from_rotvec([0.3, -1.2, 0.5]).as_matrix()
    motion[:3, 3] = [1.0, -2.0, 0.5]
    indices = np.zeros((20, 2), dtype=np.int64)
    weights = np.tile([1.0, 0.0], (20, 1))
    expected = vertices @ motion[:3, :3].T + motion[:3, 3]
    np.testing.assert_allclose(dual_quaternion_blend(vertices, indices, weights, motion[None, None]), expected[None])


def test_twist_collapses_linear_blend_but_not_dual_quaternion():
    rows = {(r["angle"], r["method"]): r for r in twist_collapse((120.0,), device="cpu")}
    linear, dual = rows[(120.0, "linear blend")], rows[(120.0, "dual quaternion")]
    # Half-and-half blending of a 120 degree twist pulls the skin to cos(60) = 0.5 of the radius.
    assert linear["min_radius"] < 0.6 and linear["volume"] < 0.85
    assert dual["min_radius"] > 0.99 and dual["volume"] > 0.97


def test_linear_blend_matches_dual_quaternion_without_rotation():
    vertices = np.random.default_rng(0).normal(size=(10, 3))
    skinning = np.tile(np.eye(4), (1, 2, 1, 1))
    skinning[0, 1, :3, 3] = [0.5, 0.0, 0.0]
    indices = np.tile([0, 1], (10, 1))
    weights = np.tile([0.25, 0.75], (10, 1))
    np.testing.assert_allclose(
        dual_quaternion_blend(vertices, indices, weights, skinning), linear_blend(vertices, indices, weights, skinning)
    )
