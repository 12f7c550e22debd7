"""Tests of rigwarp.mesh_topology: welding, boundary and same-way edge counts (numpy and Warp), re-winding."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from rigwarp import mesh_topology as mesh_topology_module
from rigwarp.mesh_topology import boundary_edge_count, mesh_topology, orient_faces, weld_vertices


def test_boundary_edges_are_counted_after_welding():
    """Count no holes across a seam of duplicated vertices, and the rim of a removed triangle."""
    box = trimesh.creation.box()
    unwelded = box.vertices[box.faces].reshape(-1, 3)  # every triangle has its own three vertices
    soup = np.arange(len(unwelded)).reshape(-1, 3)
    assert boundary_edge_count(soup) == 36
    assert boundary_edge_count(soup, unwelded) == 0
    assert boundary_edge_count(soup[1:], unwelded) == 3


def test_mesh_topology_counts_holes_and_winding_breaks_from_one_weld():
    """Skip the weld on a closed consistent mesh; weld a soup; count same-way edges and holes exactly."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    vertices, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    clean = mesh_topology(faces, vertices)
    assert (clean.boundary_edge_count, clean.inconsistent_edge_count, clean.weld) == (0, 0, None)
    unchanged, none_flipped = orient_faces(vertices, faces, topology=clean)
    assert none_flipped == 0 and np.shares_memory(unchanged, faces)
    flipped = faces.copy()
    flipped[7] = flipped[7][[0, 2, 1]]
    broken = mesh_topology(flipped, vertices)
    assert broken.boundary_edge_count == 0 and broken.inconsistent_edge_count == 3 and not broken.consistent
    repaired, flip_count = orient_faces(vertices, flipped, topology=broken)
    assert flip_count == 1 and np.array_equal(repaired, faces)
    soup_vertices = vertices[flipped.reshape(-1)]
    soup = np.arange(len(soup_vertices)).reshape(-1, 3)
    welded = mesh_topology(soup[1:], soup_vertices)
    assert welded.weld is not None and len(np.unique(welded.weld)) == len(vertices)
    assert welded.boundary_edge_count == 3 and welded.inconsistent_edge_count == 3
    assert mesh_topology(soup[1:]).boundary_edge_count == 3 * (len(soup) - 1)
    assert mesh_topology(np.zeros((2, 3), dtype=np.int64), vertices) == mesh_topology(np.zeros((0, 3), np.int64))


@pytest.mark.parametrize(
    "device", ["cpu", pytest.param("cuda:0", marks=pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA"))]
)
def test_edge_counts_of_warp_sort_match_numpy_sort(device):
    """Count boundary and same-way edges in Warp kernels exactly as the numpy sort does.

    Covers closed, holed, re-wound and random meshes with degenerate and non-manifold edges.
    """
    sphere = trimesh.creation.icosphere(subdivisions=3)
    faces = np.asarray(sphere.faces, dtype=np.int64)
    flipped = faces.copy()
    flipped[::7] = flipped[::7][:, [0, 2, 1]]
    rng = np.random.default_rng(11)
    cases = [faces, faces[5:], flipped, np.concatenate([faces, faces[:9]])]
    for _ in range(30):
        soup = rng.integers(0, 25, (int(rng.integers(1, 120)), 3))
        soup[::9, 2] = soup[::9, 0]  # degenerate half-edges
        cases.append(soup)
    cases.append(np.zeros((3, 3), dtype=np.int64))  # every triangle one vertex
    warp_device = wp.get_device(device)
    for case in cases:
        assert mesh_topology_module._edge_counts_warp(case, warp_device) == mesh_topology_module._edge_counts(case)
    on_device = mesh_topology(flipped, np.asarray(sphere.vertices), device=device)
    on_host = mesh_topology(flipped, np.asarray(sphere.vertices))
    assert on_device.boundary_edge_count == on_host.boundary_edge_count == 0
    assert on_device.inconsistent_edge_count == on_host.inconsistent_edge_count > 0


def test_weld_vertices_matches_rounded_positions_exactly():
    """Give equal ids exactly to positions equal after rounding, -0.0 and 0.0 included, NaN never."""
    rng = np.random.default_rng(3)
    points = np.round(rng.random((400, 3)), 2)
    points[:50] = points[50:100]  # twins
    points[100, 0], points[101] = -0.0, points[100]
    points[101, 0] = 0.0
    points[102:104] = np.nan
    weld = weld_vertices(points)
    same_id = weld[:, None] == weld[None, :]
    same_position = np.all(np.round(points, 9)[:, None] == np.round(points, 9)[None, :], axis=2)
    same_position |= np.eye(len(points), dtype=bool)  # a NaN vertex is only its own twin
    assert np.array_equal(same_id, same_position)
    assert np.array_equal(np.unique(weld), np.arange(len(np.unique(weld))))
