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


# ---------------------------------------------------------------------------------------------- the asset

PNG_BYTES = (  # a 1 x 1 PNG, enough for a texture file to copy and embed
    b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x02\x00\x00\x00\x90wS\xde\x00\x00"
    b"\x00\x0cIDATx\x9cc\xf8\xcf\xc0\x00\x00\x03\x01\x01\x00\xc9\xfe\x92\xef\x00\x00\x00\x00IEND\xaeB`\x82"
)


def write_asset_obj(folder, *, texture: bool = True, helper: bool = True):
    """An OBJ of two quad boxes (groups ``body`` and ``arm``) with a ``vt`` per corner, a material with
    a diffuse texture (``skin.png``, written where ``texture``) and a ``helper-skirt`` box spanning both.

    Returns:
        ``(path, uv of each face corner (C, 2) of body then arm, in file order)``.
    """
    lines, uvs, corner_uv = ["mtllib skin.mtl"], [], []
    base = 0
    rng = np.random.default_rng(3)
    groups = [("body", (0, 0, 0), (1, 2, 1)), ("arm", (1.5, 1, 0), (2.5, 1.5, 0.5))]
    if helper:
        groups.append(("helper-skirt", (-0.5, -0.5, -0.5), (3, 0.5, 1.5)))
    for name, lo, hi in groups:
        box = trimesh.creation.box(bounds=[lo, hi])
        corners = np.array(list(np.ndindex(2, 2, 2)))
        points = np.where(corners, hi, lo)
        lines += [f"v {x} {y} {z}" for x, y, z in points]
        lines += [f"g {name}", "usemtl skin"]
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        for quad in quads:
            refs = []
            for corner in quad:
                uvs.append(rng.random(2).round(4))
                corner_uv.append(uvs[-1])
                refs.append(f"{base + corner + 1}/{len(uvs)}")
            lines.append("f " + " ".join(refs))
        lines += [f"vt {u} {v}" for u, v in uvs[-24:]]
        base += 8
        del box
    (folder / "asset.obj").write_text("\n".join(lines) + "\n")
    (folder / "skin.mtl").write_text("newmtl skin\nKd 0.5 0.25 0.125\nd 1\nmap_Kd skin.png\n")
    if texture:
        (folder / "skin.png").write_bytes(PNG_BYTES)
    # the vt lines come after the faces that use them, which OBJ allows only backwards: keep them first
    text = (folder / "asset.obj").read_text().splitlines()
    vts = [line for line in text if line.startswith("vt ")]
    others = [line for line in text if not line.startswith("vt ")]
    (folder / "asset.obj").write_text("\n".join(vts + others) + "\n")
    body_arm = np.asarray(corner_uv[:48])
    return folder / "asset.obj", body_arm


def test_obj_asset_keeps_quads_uvs_groups_materials_and_drops_helpers(tmp_path):
    """Quads, a vt per corner, groups as parts, the MTL texture; the helper group left out with a warning."""
    path, corner_uv = write_asset_obj(tmp_path)
    with pytest.warns(UserWarning, match="helper-skirt"):
        mesh = load_mesh(path)
    assert [p.name for p in mesh.parts] == ["body", "arm"]
    assert mesh.excluded_groups == ("helper-skirt",)
    np.testing.assert_array_equal(mesh.polygon_counts, np.full(12, 4))
    assert mesh.faces.shape == (24, 3) and len(mesh.vertices) == 16  # the helper's vertices are gone
    st = mesh.uv_sets["st"]
    assert st.interpolation == "faceVarying"
    np.testing.assert_allclose(st.values[st.indices], corner_uv)
    (material,) = mesh.materials
    assert material.base_color == pytest.approx((0.5, 0.25, 0.125, 1.0))
    assert material.base_color_texture.read_bytes() == PNG_BYTES
    np.testing.assert_array_equal(mesh.polygon_materials, np.zeros(12))
    # The polygons' vertices are the triangles' ones: fan triangulation of each quad.
    np.testing.assert_array_equal(mesh.faces[:2], mesh.polygon_indices[[[0, 1, 2], [0, 2, 3]]])


def test_obj_groups_and_exclude_groups_choose_parts(tmp_path):
    path, _ = write_asset_obj(tmp_path)
    body = load_mesh(path, groups=["body"])
    assert [p.name for p in body.parts] == ["body"] and len(body.vertices) == 8
    np.testing.assert_allclose(body.bounds, [[0, 0, 0], [1, 2, 1]])
    with pytest.warns(UserWarning, match="arm"):
        no_arm = load_mesh(path, exclude_groups=["ar*"])
    assert [p.name for p in no_arm.parts] == ["body"]
    skirt = load_mesh(path, groups=["helper-*"])  # asked for by name: kept
    assert [p.name for p in skirt.parts] == ["helper-skirt"]
    with pytest.raises(InputError, match="no group matches 'leg'"):
        load_mesh(path, groups=["leg"])


def test_obj_missing_texture_is_a_warning_naming_it(tmp_path):
    path, _ = write_asset_obj(tmp_path, texture=False, helper=False)
    with pytest.warns(UserWarning, match="skin.png is missing"):
        mesh = load_mesh(path)
    assert mesh.materials[0].base_color_texture is None


def test_obj_group_inside_the_body_is_left_out_of_the_extraction_only(tmp_path):
    """A disconnected box inside the body: not in the triangles the stages see, but still a part to write."""
    outer = trimesh.creation.box(extents=(2, 2, 2))
    inner = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    lines = [f"v {x} {y} {z}" for x, y, z in np.vstack([outer.vertices, inner.vertices])]
    lines += ["g body"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in outer.faces]
    lines += ["g eye"] + [f"f {a + 9} {b + 9} {c + 9}" for a, b, c in inner.faces]
    path = tmp_path / "inner.obj"
    path.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match="groups eye are apart from and inside the body"):
        mesh = load_mesh(path)
    assert [p.name for p in mesh.parts] == ["body", "eye"]
    assert len(mesh.faces) == 12 and len(mesh.polygon_counts) == 24
    assert mesh.faces.max() < 8


def test_makehuman_base_obj_leaves_helpers_out(shared_data):
    path = shared_data / "characters" / "makehuman" / "base.obj"
    if not path.is_file():
        pytest.skip("MakeHuman base.obj not in the shared data")
    with pytest.warns(UserWarning, match=r"helper-\* \(13.*joint-\* \(125"):
        mesh = load_mesh(path)
    assert [p.name for p in mesh.parts] == ["body"]
    assert "helper-skirt" in mesh.excluded_groups
    assert (mesh.polygon_counts == 4).all() and len(mesh.polygon_counts) == 13378
    assert mesh.uv_sets["st"].interpolation == "faceVarying"


@pytest.mark.parametrize("relative", ["khronos/CesiumMan.glb", "quaternius/more/quaternius_UMM_Spacesuit.gltf"])
def test_gltf_asset_keeps_parts_uvs_normals_materials(shared_data, relative):
    """Geometry equal to trimesh's merge; per part, UVs and normals equal to the source accessors."""
    import pygltflib

    from rigwarp.mesh_io import _read_trimesh

    path = shared_data / "characters" / relative
    if not path.is_file():
        pytest.skip(f"{relative} not in the shared data")
    mesh = load_mesh(path)
    vertices, faces = _read_trimesh(path)
    np.testing.assert_allclose(np.sort(mesh.vertices, axis=0), np.sort(vertices, axis=0), atol=1e-9)
    assert len(mesh.faces) == len(faces)
    gltf = pygltflib.GLTF2().load(str(path)) if path.suffix == ".glb" else None
    source_nodes = [n for n in (gltf.nodes if gltf else []) if n.mesh is not None]
    if gltf is not None:
        from rigwarp.gltf import accessor_array

        uv = np.concatenate(
            [
                accessor_array(gltf, p.attributes.TEXCOORD_0)
                for n in source_nodes
                for p in gltf.meshes[n.mesh].primitives
            ]
        )
        np.testing.assert_allclose(mesh.uv_sets["st"].values[:, 0], uv[:, 0], atol=1e-7)
        np.testing.assert_allclose(mesh.uv_sets["st"].values[:, 1], 1.0 - uv[:, 1], atol=1e-7)
        texture = mesh.materials[0].base_color_texture
        image = gltf.images[gltf.textures[0].source]
        view = gltf.bufferViews[image.bufferView]
        blob = gltf.binary_blob()
        assert texture.read_bytes() == blob[view.byteOffset : view.byteOffset + view.byteLength]
    else:
        assert [p.name for p in mesh.parts] == ["SpaceSuit_Body", "SpaceSuit_Feet", "SpaceSuit_Head", "SpaceSuit_Legs"]
        assert len(mesh.materials) == 5
    assert mesh.normals is not None and np.allclose(np.linalg.norm(mesh.normals.values, axis=1), 1.0)
