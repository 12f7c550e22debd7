"""Tests of rigwarp.mesh_io: reading each format, keeping components, and clear errors on bad files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from rigwarp import mesh_io
from rigwarp.errors import InputError
from rigwarp.mesh_io import (
    MESH_SUFFIXES,
    as_mesh,
    boundary_edge_count,
    load_mesh,
    mesh_topology,
    orient_faces,
    weld_vertices,
)


def _two_boxes() -> trimesh.Trimesh:
    """Two disjoint boxes: 16 vertices, 24 triangles, bounds [-0.5, 3.5] x [-0.5, 0.5] x [-1, 1]."""
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(1.0, 1.0, 2.0)).apply_translation([3.0, 0.0, 0.0])
    return trimesh.util.concatenate([a, b])


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".off", ".glb"])
def test_load_trimesh_formats_keep_every_component(tmp_path, suffix):
    """Read OBJ, PLY, STL, OFF and GLB with both components, the same bounds and the volume preserved."""
    boxes = _two_boxes()
    path = tmp_path / f"boxes{suffix}"
    boxes.export(path)
    mesh = load_mesh(path)
    assert mesh.name == "boxes"
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert mesh.faces.shape == (24, 3)
    np.testing.assert_allclose(mesh.bounds, boxes.bounds, atol=1e-6)
    assert mesh.extent == pytest.approx(4.0)
    loaded = trimesh.Trimesh(mesh.vertices, mesh.faces)
    assert len(loaded.split(only_watertight=False)) == 2
    assert loaded.volume == pytest.approx(boxes.volume, rel=1e-6)
    assert boundary_edge_count(mesh.faces, mesh.vertices) == 0


def test_load_glb_applies_node_transforms(tmp_path):
    """Merge every node of a glTF scene, each placed by its own transform (instances of one box included)."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    scene = trimesh.Scene()
    scene.add_geometry(
        box, node_name="a", geom_name="box", transform=trimesh.transformations.translation_matrix([5, 0, 0])
    )
    turn = trimesh.transformations.rotation_matrix(np.pi / 4, [0, 0, 1])
    scene.add_geometry(box, node_name="b", geom_name="box", transform=turn)
    path = tmp_path / "instanced.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert mesh.faces.shape == (24, 3)
    half_diagonal = np.sqrt(0.5)
    np.testing.assert_allclose(
        mesh.bounds, [[-half_diagonal, -half_diagonal, -0.5], [5.5, half_diagonal, 0.5]], atol=1e-6
    )


def test_load_usd_applies_xform_and_triangulates_quads(tmp_path):
    """Read a USD quad cube under a translated, scaled Xform as 12 triangles in world space."""
    from pxr import Gf, Usd, UsdGeom

    path = tmp_path / "cube.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    xform = UsdGeom.Xform.Define(stage, "/World")
    xform.AddTranslateOp().Set(Gf.Vec3d(10.0, 0.0, 0.0))
    xform.AddScaleOp().Set(Gf.Vec3f(2.0, 2.0, 2.0))
    cube = UsdGeom.Mesh.Define(stage, "/World/cube")
    corners = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    cube.CreatePointsAttr([Gf.Vec3f(*c) for c in corners])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    cube.CreateFaceVertexCountsAttr([4] * 6)
    cube.CreateFaceVertexIndicesAttr([i for quad in quads for i in quad])
    stage.Save()
    mesh = load_mesh(path)
    assert mesh.faces.shape == (12, 3)
    np.testing.assert_allclose(mesh.bounds, [[10.0, 0.0, 0.0], [12.0, 2.0, 2.0]])
    assert mesh.up_axis == "Z" and mesh.meters_per_unit == pytest.approx(0.01)
    assert abs(trimesh.Trimesh(mesh.vertices, mesh.faces).volume) == pytest.approx(8.0)
    assert boundary_edge_count(mesh.faces, mesh.vertices) == 0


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
        assert mesh_io._edge_counts_warp(case, warp_device) == mesh_io._edge_counts(case)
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


def test_missing_file_raises():
    """Name the missing file."""
    with pytest.raises(InputError, match=r"no_such_mesh\.obj"):
        load_mesh("no_such_mesh.obj")


def test_unknown_suffix_raises(tmp_path):
    """Name the file and the formats that are supported."""
    path = tmp_path / "mesh.xyz"
    path.write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"mesh\.xyz.*\.obj") as info:
        load_mesh(path)
    assert all(suffix in str(info.value) for suffix in MESH_SUFFIXES)


def test_point_cloud_ply_raises(tmp_path):
    """Reject a PLY point cloud as holding no triangles."""
    path = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(path)
    with pytest.raises(InputError, match=r"cloud\.ply.*(no triangles|no mesh)"):
        load_mesh(path)


def test_empty_obj_raises(tmp_path):
    """Reject an OBJ with no faces, naming the file."""
    path = tmp_path / "empty.obj"
    path.write_text("# nothing here\nv 0 0 0\nv 1 0 0\n")
    with pytest.raises(InputError, match=r"empty\.obj"):
        load_mesh(path)


def test_out_of_range_index_raises(tmp_path):
    """Reject an OBJ face that points past the last vertex, naming the file."""
    path = tmp_path / "bad_index.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 9\n")
    with pytest.raises(InputError, match=r"bad_index\.obj"):
        load_mesh(path)


def test_as_mesh_rejects_out_of_range_index():
    """Name the triangle and the valid index range."""
    with pytest.raises(InputError, match=r"triangle 1 .*outside 0\.\.3"):
        as_mesh(np.eye(4, 3), [[0, 1, 2], [0, 1, 4]])


def test_nan_coordinates_raise(tmp_path):
    """Reject a vertex with a NaN coordinate, naming the file."""
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match=r"nan\.obj.*non-finite"):
        load_mesh(path)


def test_zero_extent_raises(tmp_path):
    """Reject a mesh whose vertices all coincide, naming the file."""
    path = tmp_path / "point.obj"
    path.write_text("v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n")
    with pytest.raises(InputError, match=r"point\.obj.*zero extent"):
        load_mesh(path)


@pytest.mark.parametrize("suffix", [".ply", ".glb", ".stl", ".usda"])
def test_garbled_file_raises(tmp_path, suffix):
    """Reject a file of random bytes with an InputError naming it."""
    path = tmp_path / f"garbled{suffix}"
    path.write_bytes(np.random.default_rng(1).integers(0, 256, 600, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match=rf"garbled\{suffix}"):
        load_mesh(path)


def test_cesium_man_loads(shared_data):
    """Load CesiumMan as a closed mesh of 4,672 triangles about 1.5 units tall."""
    path = shared_data / "characters" / "khronos" / "CesiumMan.glb"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    mesh = load_mesh(path)
    assert mesh.faces.shape == (4672, 3)
    assert 1.0 < mesh.extent < 2.5
    assert boundary_edge_count(mesh.faces, mesh.vertices) == 0


def test_quaternius_gltf_merges_primitives_with_transforms(shared_data):
    """Merge the Quaternius body, eyes and eyebrows, placed by their node transforms, into a 1.5-2.2 m figure."""
    path = shared_data / "characters" / "quaternius" / "Superhero_Male_FullBody.gltf"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    scene = trimesh.load(str(path), process=False)
    assert len(scene.geometry) == 3
    expected = scene.to_geometry()
    mesh = load_mesh(path)
    assert len(mesh.faces) == sum(len(g.faces) for g in scene.geometry.values())
    np.testing.assert_allclose(mesh.bounds, expected.bounds, atol=1e-6)
    lo, hi = mesh.bounds
    assert 1.5 < hi[1] - lo[1] < 2.2  # Y-up, metres
    assert 1.5 < hi[0] - lo[0] < 2.2 and hi[2] - lo[2] < 0.5  # T-pose: the arm span is about the height
    # The body is closed; the open eyebrows are the only boundary.
    assert 0 < boundary_edge_count(mesh.faces, mesh.vertices) < 0.05 * len(mesh.faces)


def test_mesh_bounds_ignore_unused_vertices_and_are_computed_once():
    """Bounds span only the vertices that triangles use; a second read returns the same array."""
    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    vertices = np.vstack([box.vertices, [[100.0, -50.0, 9.0]]])  # a stray point no triangle uses
    mesh = as_mesh(vertices, box.faces)
    np.testing.assert_array_equal(mesh.bounds, [[-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]])
    assert mesh.bounds is mesh.bounds and mesh.extent == 6.0
    every = as_mesh(box.vertices, box.faces)
    np.testing.assert_array_equal(every.bounds, mesh.bounds)
