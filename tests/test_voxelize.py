"""Tests of rigwarp.voxelize: inside tests, grid layout, validation, determinism."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
import warp as wp

from rigwarp import voxelize as voxelize_module
from rigwarp.errors import InputError
from rigwarp.mesh_io import as_mesh, load_mesh
from rigwarp.mesh_topology import mesh_topology
from rigwarp.types import Mesh
from rigwarp.voxelize import InsideTest, estimate_voxelize_bytes, voxel_length, voxelize_mesh, voxelize_mesh_device

from .kernels_for_tests import winding_dense_kernel


def _mesh(tm: trimesh.Trimesh, name: str = "test") -> Mesh:
    return as_mesh(tm.vertices, tm.faces, name=name)


def _box(lo, hi, subdivisions: int = 0) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    box = trimesh.creation.box(bounds=np.stack([lo, hi]))
    vertices, faces = box.vertices, box.faces
    for _ in range(subdivisions):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return trimesh.Trimesh(vertices, faces, process=False)


def _centres(grid) -> np.ndarray:
    """Centres of every voxel, shape (nx, ny, nz, 3)."""
    axes = [grid.origin[a] + (np.arange(n) + 0.5) * grid.voxel_length for a, n in enumerate(grid.shape)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def _half_open_box(centres: np.ndarray, lo, hi) -> np.ndarray:
    """Centres inside [lo, hi) in x and y and (lo, hi] in z: the tie rule for faces through voxel centres."""
    x, y, z = centres[..., 0], centres[..., 1], centres[..., 2]
    return (x >= lo[0]) & (x < hi[0]) & (y >= lo[1]) & (y < hi[1]) & (z > lo[2]) & (z <= hi[2])


def test_box_count_matches_volume(device):
    """Fill an off-grid box with its analytic volume / voxel^3 voxels, up to a one-voxel shell."""
    lo, hi = np.array([0.013, -0.41, 0.2]), np.array([0.71, 0.37, 1.33])
    h = 0.05
    grid = voxelize_mesh(_mesh(_box(lo, hi)), voxel_length=h, inside="crossings", device=device)
    span = hi - lo
    inner, outer = np.prod(span / h - 1), np.prod(span / h + 1)
    assert inner <= grid.voxel_count <= outer
    inside = _half_open_box(_centres(grid), lo, hi)
    np.testing.assert_array_equal(grid.occupancy.astype(bool), inside)


def test_box_on_voxel_boundaries_is_exact(device):
    """Fill exactly 8^3 voxels for a unit box on voxel faces whose tessellation puts vertices on column centres."""
    h = 0.125  # binary fractions: column centres and the subdivided vertices coincide exactly
    box = _box([0, 0, 0], [1, 1, 1], subdivisions=4)
    grid = voxelize_mesh(_mesh(box), voxel_length=h, inside="crossings", device=device)
    assert grid.shape == (10, 10, 10)
    assert grid.voxel_count == 8**3
    assert grid.occupancy[1:9, 1:9, 1:9].all()


@pytest.mark.parametrize("inside", ["crossings", "winding"])
def test_boxes_with_faces_through_voxel_centres(device, inside):
    """Fill overlapping boxes whose faces and edges pass exactly through voxel centres with the half-open tie rule."""
    h = 0.125
    # The union's bounds [0, 1.5] x [0, 1] x [0, 1] are whole voxels, so centres sit at 0.0625 + 0.125 k;
    # every other face below lies on such centres (binary fractions: exact in floating point).
    boxes = [
        (np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]), 2),
        (np.array([0.5625, 0.3125, 0.4375]), np.array([1.5, 0.6875, 0.8125]), 3),
        (np.array([0.3125, 0.1875, 0.5625]), np.array([0.8125, 0.5625, 0.9375]), 1),
    ]
    union = trimesh.util.concatenate([_box(lo, hi, n) for lo, hi, n in boxes])
    grid = voxelize_mesh(_mesh(union), voxel_length=h, inside=inside, device=device)
    np.testing.assert_allclose(grid.origin, [-h, -h, -h])
    centres = _centres(grid)
    expected = np.zeros(grid.shape, bool)
    on_face = np.zeros(grid.shape, bool)
    for lo, hi, _ in boxes:
        expected |= _half_open_box(centres, lo, hi)
        on_face |= (centres == lo).any(-1) | (centres == hi).any(-1)
    assert on_face.sum() > 100
    if inside == "crossings":
        np.testing.assert_array_equal(grid.occupancy.astype(bool), expected)
    else:
        # A centre on a face has winding number 0.5 or 1.5 give or take float32 error: compare off the faces.
        np.testing.assert_array_equal(grid.occupancy.astype(bool)[~on_face], expected[~on_face])


def test_pyramid_apexes_on_column_centres(device):
    """Fill pyramids whose apexes and apex edges lie exactly on column centres without streaks above the apex."""
    h = 0.125
    # Bases on voxel boundaries, apexes over column centres (0.0625 + 0.125 k); one pyramid has diagonal
    # apex edges, the other axis-aligned ones (a diamond base), so both tie-breaking branches are used.
    square = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0], [0.1875, 0.3125, 0.6]])
    diamond = np.array(
        [[0.75, 0.3125, 0], [1.375, 0.3125, 0], [1.0625, 0, 0], [1.0625, 0.625, 0], [1.0625, 0.3125, 0.7]]
    )
    hulls = [trimesh.convex.convex_hull(points) for points in (square, diamond)]
    grid = voxelize_mesh(_mesh(trimesh.util.concatenate(hulls)), voxel_length=h, inside="crossings", device=device)
    np.testing.assert_allclose(grid.origin[:2], [-h, -h])
    centres = _centres(grid).reshape(-1, 3)
    expected = np.zeros(len(centres), bool)
    on_surface = np.zeros(len(centres), bool)
    for hull in hulls:
        signed = np.einsum("nfk,fk->nf", centres[:, None, :] - hull.triangles[None, :, 0], hull.face_normals)
        expected |= (signed < -1e-9).all(axis=1)
        on_surface |= ((np.abs(signed) <= 1e-9) & (signed <= 1e-9).all(axis=1, keepdims=True)).any(axis=1)
    occupied = grid.occupancy.reshape(-1).astype(bool)
    np.testing.assert_array_equal(occupied[~on_surface], expected[~on_surface])
    for apex in (square[4], diamond[4]):
        column = grid.indices(apex[None])[0]
        assert grid.occupancy[column[0], column[1], column[2] + 1 :].sum() == 0  # nothing above the apex
        assert grid.occupancy[column[0], column[1], : column[2]].sum() > 0


def test_sphere_volume(device):
    """Match the volume of an icosphere within 1 %."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    grid = voxelize_mesh(_mesh(sphere), voxel_length=0.04, device=device)
    assert grid.voxel_count * grid.voxel_length**3 == pytest.approx(sphere.volume, rel=0.01)


def test_overlapping_spheres_fill_the_union(device):
    """Fill the whole union of two intersecting spheres, the overlap included (crossing count 2 is inside)."""
    radius, h = 1.0, 0.05
    centres_xyz = np.array([[0.0, 0.0, 0.0], [0.9, 0.3, 0.2]])
    shells = [trimesh.creation.icosphere(subdivisions=4, radius=radius).apply_translation(c) for c in centres_xyz]
    both = trimesh.util.concatenate(shells)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # closed: no winding fallback, no flip
        grid = voxelize_mesh(_mesh(both), voxel_length=h, device=device)
    centres = _centres(grid)
    depth = radius - np.min(np.linalg.norm(centres[..., None, :] - centres_xyz, axis=-1), axis=-1)
    occupied = grid.occupancy.astype(bool)
    # The icosphere lies within 0.5 % of the radius inside the true sphere; one voxel of margin covers it.
    assert occupied[depth > h].all()
    assert not occupied[depth < -h].any()
    overlap = (np.linalg.norm(centres - centres_xyz[0], axis=-1) < radius - h) & (
        np.linalg.norm(centres - centres_xyz[1], axis=-1) < radius - h
    )
    assert overlap.sum() > 100 and occupied[overlap].all()


def test_inverted_faces_give_same_occupancy(device):
    """Voxelize an inside-out mesh like the original, with a warning."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    grid = voxelize_mesh(_mesh(sphere), voxel_length=0.05, device=device)
    inverted = as_mesh(sphere.vertices, sphere.faces[:, ::-1])
    with pytest.warns(UserWarning, match="signed volume is negative"):
        flipped = voxelize_mesh(inverted, voxel_length=0.05, device=device)
    np.testing.assert_array_equal(flipped.occupancy, grid.occupancy)
    assert grid.voxel_count > 0


def test_open_sphere_uses_winding_number(device):
    """Pick the winding-number test for a sphere with removed faces, warn with the hole size, fill its interior."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(7)
    removed = rng.choice(len(sphere.faces), size=4, replace=False)
    keep = np.setdiff1d(np.arange(len(sphere.faces)), removed)
    holed = as_mesh(sphere.vertices, sphere.faces[keep], name="holed")
    open_edges = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    expected_edges = int((np.unique(open_edges.edges_sorted, axis=0, return_counts=True)[1] == 1).sum())
    with pytest.warns(UserWarning, match=rf"{expected_edges} boundary edges"):
        grid = voxelize_mesh(holed, voxel_length=0.05, device=device)
    closed = voxelize_mesh(_mesh(sphere), voxel_length=0.05, device=device)
    assert grid.shape == closed.shape
    differ = np.count_nonzero(grid.occupancy != closed.occupancy)
    assert differ <= 0.01 * closed.voxel_count
    depth = 0.99 - np.linalg.norm(_centres(grid), axis=-1)
    assert grid.occupancy[depth > 0.1].all()
    # Signed crossings on the open mesh would leave streaks through the holes; winding must not.
    streaky = voxelize_mesh(holed, voxel_length=0.05, inside="crossings", device=device)
    assert np.count_nonzero(streaky.occupancy != closed.occupancy) > differ


def test_winding_runs_match_dense_winding(device):
    """Give the same occupancy from run-sampled winding numbers as from one query per voxel."""
    sphere = trimesh.creation.icosphere(subdivisions=3).apply_translation([0.013, 0.021, -0.007])
    keep = np.arange(len(sphere.faces)) % 37 != 0
    holed = as_mesh(sphere.vertices, sphere.faces[keep])
    grid = voxelize_mesh(holed, voxel_length=0.06, inside=InsideTest.WINDING, device=device)
    wp_mesh = wp.Mesh(
        points=wp.array(holed.vertices.astype(np.float32), dtype=wp.vec3, device=device),
        indices=wp.array(holed.faces.astype(np.int32).reshape(-1), dtype=wp.int32, device=device),
        support_winding_number=True,
    )
    dense = wp.zeros(grid.shape, dtype=wp.uint8, device=device)
    wp.launch(
        winding_dense_kernel,
        dim=grid.shape,
        inputs=[wp_mesh.id, wp.vec3d(*grid.origin), wp.float64(grid.voxel_length), 1.0e6],
        outputs=[dense],
        device=device,
    )
    np.testing.assert_array_equal(grid.occupancy, dense.numpy())


def _sampled_every_run(monkeypatch, mesh, **options):
    """The grid of the reference winding fill: every z run sampled from the mesh's winding numbers, no votes."""
    with monkeypatch.context() as patch:
        patch.setattr(voxelize_module, "_SAMPLE_EVERY_RUN", True)
        return voxelize_mesh(mesh, inside="winding", **options)


def _holed_shells() -> Mesh:
    """Three overlapping spheres and an open cylinder, with faces removed: holes of every size, shells inside shells."""
    rng = np.random.default_rng(11)
    parts = [
        trimesh.creation.icosphere(subdivisions=3, radius=r).apply_translation(c)
        for r, c in ((1.0, (0, 0, 0)), (0.45, (0.3, 0.1, -0.2)), (0.6, (0.9, 0.4, 0.5)))
    ]
    tube = trimesh.creation.cylinder(radius=0.3, height=2.5, sections=24)
    tube = trimesh.Trimesh(tube.vertices, tube.faces[np.abs(tube.face_normals[:, 2]) < 0.5], process=False)
    parts.append(tube.apply_translation((-0.4, 0.2, 0.3)))
    whole = trimesh.util.concatenate(parts)
    keep = rng.random(len(whole.faces)) > 0.03
    return as_mesh(whole.vertices, whole.faces[keep], name="holed-shells")


def test_caps_close_the_mesh():
    """Close a holed mesh with the cap fans: no boundary edge and consistent winding after welding."""
    mesh = _holed_shells()
    faces = np.asarray(mesh.faces)
    assert mesh_topology(faces, mesh.vertices).boundary_edge_count > 50
    cap_vertices, cap_faces = voxelize_module._caps(np.asarray(mesh.vertices, float), faces)
    closed = np.concatenate([faces, cap_faces])
    topology = mesh_topology(closed, cap_vertices)
    assert topology.boundary_edge_count == 0 and topology.consistent
    # A closed mesh needs no caps.
    sphere = trimesh.creation.icosphere(subdivisions=2)
    assert len(voxelize_module._caps(sphere.vertices, sphere.faces)[1]) == 0


@pytest.mark.parametrize("votes", [True, False])
@pytest.mark.parametrize("length", [0.05, 0.031])
def test_voted_winding_fill_equals_sampling_every_run(device, monkeypatch, length, votes):
    """Give the same solid from votes (or none), caps and few samples as from sampling every run."""
    mesh = _holed_shells()
    monkeypatch.setattr(voxelize_module, "_VOTE_ZONE_FRACTION", -1.0 if votes else 2.0)
    with pytest.warns(UserWarning, match="boundary edges"):
        grid = voxelize_mesh(mesh, voxel_length=length, device=device)
    reference = _sampled_every_run(monkeypatch, mesh, voxel_length=length, device=device)
    assert grid.voxel_count > 1000
    np.testing.assert_array_equal(grid.occupancy, reference.occupancy)


def _open_characters(data: Path) -> dict[str, Mesh]:
    """The shared meshes with holes, as a user loads them: base.obj with every group, Superhero Male, zombie-chubby."""
    from groundtruth.characters import load_quaternius, load_quaternius_more

    base = data / "characters" / "makehuman" / "base.obj"
    if not base.is_file():
        pytest.skip(f"{base} not found")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the loaders' notes on textures and helper groups
        return {
            "base.obj": load_mesh(base, groups=["*"]),
            "superhero": load_quaternius(data, as_shipped=True).mesh,
            "zombie-chubby": load_quaternius_more("zombie-chubby", data).mesh,
        }


@pytest.mark.parametrize("voxel_size", [0.0065, 0.005])
def test_open_characters_voxelize_as_sampling_every_run(shared_data, monkeypatch, voxel_size):
    """Give the same solid as sampling every run on base.obj (784 boundary edges), Superhero Male and zombie-chubby."""
    for name, mesh in _open_characters(shared_data).items():
        assert mesh_topology(np.asarray(mesh.faces), mesh.vertices).boundary_edge_count > 100, name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the holes' warning
            reference = _sampled_every_run(monkeypatch, mesh, voxel_size=voxel_size, device="cpu")
            for votes in (True, False):
                monkeypatch.setattr(voxelize_module, "_VOTE_ZONE_FRACTION", -1.0 if votes else 2.0)
                grid = voxelize_mesh(mesh, voxel_size=voxel_size, device="cpu")
                assert grid.voxel_count > 40_000, name
                differ = np.count_nonzero(grid.occupancy != reference.occupancy)
                assert differ == 0, f"{name} at {voxel_size}, votes {votes}: {differ} of {reference.voxel_count} differ"


@pytest.mark.parametrize("padding", [1, 3])
def test_padding_layers_are_empty(device, padding):
    """Leave at least `padding` empty layers on all six sides."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    grid = voxelize_mesh(_mesh(sphere), voxel_length=0.1, padding=padding, device=device)
    occ = grid.occupancy
    p = padding
    for axis in range(3):
        assert not np.take(occ, range(p), axis=axis).any()
        assert not np.take(occ, range(occ.shape[axis] - p, occ.shape[axis]), axis=axis).any()
    assert np.take(
        np.take(np.take(occ, range(p, occ.shape[0] - p), 0), range(p, occ.shape[1] - p), 1),
        range(p, occ.shape[2] - p),
        2,
    ).any()


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf"), "x"])
def test_voxelize_rejects_nonpositive_voxel_size(bad):
    """Reject a voxel size or length that is not a finite positive number."""
    sphere = _mesh(trimesh.creation.icosphere(subdivisions=1))
    with pytest.raises(InputError, match="voxel_size"):
        voxelize_mesh(sphere, voxel_size=bad, device="cpu")
    with pytest.raises(InputError, match="voxel_length"):
        voxelize_mesh(sphere, voxel_length=bad, device="cpu")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"padding": 0}, "padding"),
        ({"inside": "parity"}, "inside"),
        ({"max_voxels": 0}, "max_voxels"),
        ({"voxel_size": 1.5}, "at most 1"),
    ],
)
def test_voxelize_rejects_bad_options(kwargs, match):
    """Reject a bad padding, inside test, max_voxels or relative size with InputError naming it."""
    with pytest.raises(InputError, match=match):
        voxelize_mesh(_mesh(trimesh.creation.icosphere(subdivisions=1)), device="cpu", **kwargs)


def test_grid_too_large_names_a_size_that_fits():
    """Refuse a grid over max_voxels, naming relative and absolute sizes that indeed fit."""
    mesh = _mesh(trimesh.creation.icosphere(subdivisions=2).apply_scale([1.0, 2.0, 0.5]))
    max_voxels = 20_000
    with pytest.raises(InputError, match="max_voxels") as info:
        voxelize_mesh(mesh, voxel_size=0.01, max_voxels=max_voxels, device="cpu")
    message = str(info.value)
    assert "GiB" in message
    relative = float(re.search(r"voxel_size >= ([0-9.e+-]+)", message).group(1))
    absolute = float(re.search(r"voxel_length >= ([0-9.e+-]+)", message).group(1))
    fits = voxelize_mesh(mesh, voxel_size=relative, max_voxels=max_voxels, device="cpu")
    assert np.prod(fits.shape) <= max_voxels
    fits = voxelize_mesh(mesh, voxel_length=absolute, max_voxels=max_voxels, device="cpu")
    assert np.prod(fits.shape) <= max_voxels
    assert np.prod(fits.shape) > max_voxels / 2  # the suggestion is close to the limit, not merely safe


def test_relative_and_absolute_voxel_size_agree(device):
    """Give the same grid for voxel_size = fraction of the extent as for the equal voxel_length."""
    box = _mesh(_box([0, 0, 0], [0.7, 2.0, 1.1]))
    assert box.extent == pytest.approx(2.0)
    assert voxel_length(box, voxel_size=0.05) == pytest.approx(0.1)
    assert voxel_length(box, voxel_size=0.05, voxel_length=0.3) == 0.3
    relative = voxelize_mesh(box, voxel_size=0.05, device=device)
    absolute = voxelize_mesh(box, voxel_length=0.1, device=device)
    assert relative.voxel_length == pytest.approx(absolute.voxel_length)
    np.testing.assert_array_equal(relative.occupancy, absolute.occupancy)
    np.testing.assert_allclose(relative.origin, absolute.origin)


def test_voxelize_is_deterministic(device):
    """Give identical grids on two runs over a random self-intersecting soup of spheres."""
    rng = np.random.default_rng(3)
    shells = [
        trimesh.creation.icosphere(subdivisions=2, radius=r).apply_translation(c)
        for r, c in zip(rng.uniform(0.2, 0.6, 6), rng.uniform(-1, 1, (6, 3)), strict=True)
    ]
    mesh = _mesh(trimesh.util.concatenate(shells))
    first = voxelize_mesh(mesh, voxel_size=0.02, device=device)
    second = voxelize_mesh(mesh, voxel_size=0.02, device=device)
    np.testing.assert_array_equal(first.occupancy, second.occupancy)
    assert first.occupancy.dtype == np.uint8 and isinstance(first.occupancy, np.ndarray)
    assert first.voxel_count > 0


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("inside", ["crossings", "winding"])
def test_cpu_and_cuda_agree(inside):
    """Give bit-identical occupancy on the CPU and on CUDA."""
    rng = np.random.default_rng(5)
    shells = [
        trimesh.creation.icosphere(subdivisions=3, radius=r).apply_translation(c)
        for r, c in zip(rng.uniform(0.2, 0.6, 5), rng.uniform(-1, 1, (5, 3)), strict=True)
    ]
    mesh = _mesh(trimesh.util.concatenate(shells))
    cpu = voxelize_mesh(mesh, voxel_size=0.01, inside=inside, device="cpu")
    cuda = voxelize_mesh(mesh, voxel_size=0.01, inside=inside, device="cuda:0")
    np.testing.assert_array_equal(cpu.occupancy, cuda.occupancy)


@pytest.mark.parametrize("inside", ["crossings", "winding"])
def test_device_voxelization_stays_on_the_device_and_matches(device, inside):
    """Return a device array, origin and voxel length equal to voxelize_mesh's grid."""
    mesh = _mesh(trimesh.creation.icosphere(subdivisions=3).apply_translation((0.3, -0.2, 0.1)))
    occupancy, origin, length = voxelize_mesh_device(mesh, voxel_size=0.04, inside=inside, device=device)
    grid = voxelize_mesh(mesh, voxel_size=0.04, inside=inside, device=device)
    assert isinstance(occupancy, wp.array) and occupancy.dtype == wp.uint8 and str(occupancy.device) == device
    np.testing.assert_array_equal(occupancy.numpy(), grid.occupancy)
    np.testing.assert_array_equal(origin, grid.origin)
    assert length == grid.voxel_length and grid.voxel_count > 0


def test_voxelize_empty_mesh_returns_empty_grid():
    """Return an empty, well-typed grid for a mesh without triangles."""
    empty = Mesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=np.int64))
    grid = voxelize_mesh(empty, voxel_length=0.1, device="cpu")
    assert grid.shape == (0, 0, 0) and grid.occupancy.dtype == np.uint8 and grid.voxel_count == 0


def test_memory_estimate_scales_with_grid():
    """Estimate 5 bytes per voxel for signed crossings and more for the winding test."""
    assert estimate_voxelize_bytes((10, 20, 30), "crossings") == 6000 * 5
    assert estimate_voxelize_bytes((10, 20, 30), InsideTest.WINDING) > 6000 * 5


def test_cesium_man_voxel_count_is_plausible(shared_data):
    """Voxelize CesiumMan to about its volume and between trimesh's interior and filled voxel counts."""
    path = shared_data / "characters" / "khronos" / "CesiumMan.glb"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    mesh = load_mesh(path)
    grid = voxelize_mesh(mesh, voxel_size=0.01, device="cpu")
    reference = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    surface = reference.voxelized(grid.voxel_length)
    filled = surface.copy().fill()
    assert filled.filled_count - surface.filled_count <= grid.voxel_count <= filled.filled_count
    assert grid.voxel_count * grid.voxel_length**3 == pytest.approx(reference.volume, rel=0.03)
