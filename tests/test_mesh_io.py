"""Tests of rigwarp.mesh_io: reading each format, keeping components, and clear errors on bad files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rigwarp.errors import InputError
from rigwarp.mesh_io import MESH_SUFFIXES, as_mesh, load_mesh
from rigwarp.mesh_topology import boundary_edge_count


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
