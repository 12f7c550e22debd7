"""Surface path lengths (:mod:`rigwarp.surface_distance`): welding, separate parts, contacts, big meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rigwarp import surface_distance
from rigwarp.surface_distance import SurfaceDistance
from rigwarp.types import Mesh


def _mesh(t: trimesh.Trimesh) -> Mesh:
    return Mesh(np.asarray(t.vertices, dtype=np.float64), np.asarray(t.faces, dtype=np.int64))


def _ring(gap: float, radius: float = 0.5) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A tube bent into a ring open by ``gap`` between its two end caps (a hand almost touching the
    face), and the caps' centres."""
    sweep = 2 * np.pi - gap / radius
    tube = trimesh.creation.cylinder(radius=0.05, height=radius * sweep, sections=24).subdivide_to_size(0.04)
    v = tube.vertices
    angle = (v[:, 2] + radius * sweep / 2) / radius
    ring = radius + v[:, 0]
    tube.vertices = np.stack([ring * np.cos(angle), v[:, 1], ring * np.sin(angle)], axis=1)
    caps = radius * np.array([[1.0, 0.0, 0.0], [np.cos(sweep), 0.0, np.sin(sweep)]])
    return tube, caps


def test_path_between_touching_ends_goes_round_the_body():
    """Between the caps of a nearly closed ring the surface path goes round it, not across the gap."""
    tube, caps = _ring(gap=0.02)
    d = SurfaceDistance(_mesh(tube)).between(caps)
    assert d.shape == (2, 2) and d[0, 0] == 0.0 and np.isclose(d[0, 1], d[1, 0])
    assert np.linalg.norm(caps[0] - caps[1]) < 0.03
    # Round the ring along its inner side (radius 0.45) at the least.
    assert d[0, 1] > 0.45 * (2 * np.pi - 0.04)


def test_welded_soup_and_separate_parts():
    """A triangle soup welds into the same graph; two boxes apart are at infinite distance."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    other = box.copy()
    other.apply_translation((3.0, 0.0, 0.0))
    soup = Mesh(box.vertices[box.faces].reshape(-1, 3), np.arange(3 * len(box.faces)).reshape(-1, 3))
    corners = np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    indexed = SurfaceDistance(_mesh(box)).between(corners)
    assert np.allclose(SurfaceDistance(soup).between(corners), indexed)
    # A cube's corner to the opposite corner along its edges: a face diagonal and an edge at best.
    assert indexed[0, 1] >= np.sqrt(2.0) + 1.0 - 1e-9
    both = SurfaceDistance(_mesh(trimesh.util.concatenate([box, other]))).between(
        np.array([[0.5, 0.5, 0.5], [3.5, 0.5, 0.5]])
    )
    assert np.isinf(both[0, 1]) and both[0, 0] == 0.0


def test_big_mesh_graph_on_cells_keeps_lengths(monkeypatch):
    """Above the vertex limit the cell graph gives the same paths within a few per cent."""
    tube, caps = _ring(gap=0.05)
    tips = np.vstack([caps, [[-0.5, 0.0, 0.0]]])
    exact = SurfaceDistance(_mesh(tube)).between(tips)
    monkeypatch.setattr(surface_distance, "_MAX_GRAPH_VERTICES", len(tube.vertices) // 8)
    coarse = SurfaceDistance(_mesh(tube))
    assert len(coarse.positions) <= len(tube.vertices) // 4
    assert np.allclose(coarse.between(tips), exact, rtol=0.08)


def test_empty_points_and_mesh():
    """No points give a (0, 0) matrix; an empty mesh leaves every point apart."""
    box = _mesh(trimesh.creation.box())
    assert SurfaceDistance(box).between(np.zeros((0, 3))).shape == (0, 0)
    empty = SurfaceDistance(Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)))
    assert np.isinf(empty.between(np.zeros((2, 3)))).all()


@pytest.mark.parametrize("count", [1, 3])
def test_repeated_points_share_a_source(count):
    """The same point given several times gives equal rows."""
    box = _mesh(trimesh.creation.box())
    d = SurfaceDistance(box).between(np.tile([[0.5, 0.5, 0.5]], (count, 1)))
    assert np.allclose(d, 0.0)


def test_kept_rows_are_bounded_and_results_unchanged(monkeypatch):
    """Past the kept-row limit the cache starts again; the lengths are the same."""
    box = _mesh(trimesh.creation.box().subdivide())
    points = np.array([[0.5, 0.5, 0.5], [-0.5, -0.5, -0.5], [0.5, -0.5, 0.5]])
    expected = SurfaceDistance(box).between(points)
    monkeypatch.setattr(surface_distance, "_KEPT_ROWS", 2)
    bounded = SurfaceDistance(box)
    bounded.between(points[:2])
    assert np.allclose(bounded.between(points), expected)
    assert len(bounded._rows) <= 3
