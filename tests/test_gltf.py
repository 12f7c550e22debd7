"""Tests of the glTF 2.0 writer: read back with pygltflib, and the Khronos validator where installed."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from rigwarp.errors import InputError
from rigwarp.gltf import accessor_array, gltf_conversion, read_gltf, write_gltf
from rigwarp.pipeline import rig_to_usd
from rigwarp.retarget import world_animation
from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs
from rigwarp.types import JointAnimation, LogicSkeleton, Mesh, Rig

VALIDATOR_SCRIPT = Path(__file__).resolve().parents[1] / ".ci" / "validate_gltf.js"


def _validator_available() -> bool:
    node = shutil.which("node")
    if node is None:
        return False
    probe = subprocess.run([node, "-e", "require('gltf-validator')"], capture_output=True, env=os.environ.copy())
    return probe.returncode == 0


@pytest.fixture(scope="module")
def validator() -> None:
    """Skip unless node can load gltf-validator (NODE_PATH); fail instead with RIGWARP_REQUIRE_GLTF_VALIDATOR=1."""
    if not _validator_available():
        reason = "node or the npm package gltf-validator (found through NODE_PATH) is not installed"
        if os.environ.get("RIGWARP_REQUIRE_GLTF_VALIDATOR") == "1":
            pytest.fail(f"RIGWARP_REQUIRE_GLTF_VALIDATOR=1 but {reason}")
        pytest.skip(reason)


def _validate(*paths: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["node", str(VALIDATOR_SCRIPT), *map(str, paths)], capture_output=True, text=True, env=os.environ.copy()
    )


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def demo():
    """The demo mannequin rigged with the demo BVH (no file written)."""
    mannequin = build_mannequin(pose="demo")
    limbs = {tag: tuple(float(c) for c in p) for tag, p in load_demo_limbs().items()}
    return rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, None, limbs=limbs, device="cpu")


@pytest.fixture(scope="module")
def demo_glb(demo, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("gltf") / "demo.glb"
    return write_gltf(
        path, demo.rig, demo.mesh, weights=(demo.joint_indices, demo.joint_weights), animation=demo.animation
    )


def _chain_rig(seed: int = 0) -> tuple[Rig, Mesh, tuple[np.ndarray, np.ndarray], JointAnimation]:
    """A four-joint Z-up chain in centimetres with rotated bind frames, a mesh around it and random motion."""
    rng = np.random.default_rng(seed)
    parents = np.array([-1, 0, 1, 1])
    local = np.tile(np.eye(4), (4, 1, 1))
    for j, offset in enumerate([[3.0, -2.0, 90.0], [0, 0, 40.0], [0, 0, 30.0], [15.0, 0, 20.0]]):
        local[j, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.5, size=3)).as_matrix()
        local[j, :3, 3] = offset
    bind = np.empty_like(local)
    for j, p in enumerate(parents):
        bind[j] = local[j] if p < 0 else bind[p] @ local[j]
    names = ["root", "spine", "head", "arm"]
    logic = LogicSkeleton(names, parents.copy(), local.copy(), np.zeros(4, dtype=bool))
    rig = Rig(names, parents.copy(), bind, local.copy(), logic, None, {}, {})
    vertices = bind[:, :3, 3].repeat(8, axis=0) + rng.normal(scale=5.0, size=(32, 3))
    faces = np.stack([np.zeros(30), np.arange(1, 31), np.arange(2, 32)], axis=1).astype(np.int64)
    mesh = Mesh(vertices, faces, name="chain", up_axis="Z", meters_per_unit=0.01)
    # Six influences per vertex with repeats, to exercise merging and a second JOINTS/WEIGHTS set.
    indices = rng.integers(0, 4, size=(32, 6))
    weights = rng.random((32, 6)) + 0.05
    frame_count = 5
    rotations = Rotation.from_rotvec(rng.normal(scale=0.6, size=(frame_count * 4, 3))).as_quat().reshape(-1, 4, 4)
    translations = local[None, :, :3, 3] + rng.normal(scale=2.0, size=(frame_count, 4, 3))
    animation = JointAnimation(translations, rotations, np.ones((frame_count, 4, 3)), frames_per_second=30.0)
    return rig, mesh, (indices, weights), animation


def _node_local(node: pygltflib.Node) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(node.rotation or [0, 0, 0, 1]).as_matrix() * np.asarray(node.scale or [1, 1, 1])
    m[:3, 3] = node.translation or [0, 0, 0]
    return m


def _joint_worlds(gltf: pygltflib.GLTF2, local_of=None) -> np.ndarray:
    """World matrices (J, 4, 4) of the skin's joints; ``local_of(node_index)`` overrides node TRS."""
    parent_of = {c: i for i, n in enumerate(gltf.nodes) for c in (n.children or [])}
    cache: dict[int, np.ndarray] = {}

    def world(i: int) -> np.ndarray:
        if i not in cache:
            local = _node_local(gltf.nodes[i]) if local_of is None else local_of(i)
            cache[i] = local if i not in parent_of else world(parent_of[i]) @ local
        return cache[i]

    return np.stack([world(i) for i in gltf.skins[0].joints])


def _sampled_local(gltf: pygltflib.GLTF2, frame: int):
    """``local_of`` for :func:`_joint_worlds` reading the animation's keys at ``frame``."""
    trs: dict[int, dict[str, np.ndarray]] = {}
    animation = gltf.animations[0]
    for channel in animation.channels:
        values = accessor_array(gltf, animation.samplers[channel.sampler].output)
        trs.setdefault(channel.target.node, {})[channel.target.path] = values[frame]

    def local_of(i: int) -> np.ndarray:
        parts = trs[i]
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(parts["rotation"]).as_matrix() * parts["scale"]
        m[:3, 3] = parts["translation"]
        return m

    return local_of


def _skin(vertices, joints, weights, skinning) -> np.ndarray:
    homogeneous = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)
    moved = np.einsum("vkij,vj->vki", skinning[joints], homogeneous)[..., :3]
    return np.einsum("vk,vki->vi", weights, moved)


# ---------------------------------------------------------------------------------------------- tests


def test_demo_glb_round_trip(demo, demo_glb):
    """Read the demo GLB back: joints, hierarchy, inverse binds x binds = identity, weights summing to 1."""
    gltf = read_gltf(demo_glb)
    rig = demo.rig
    skin = gltf.skins[0]
    assert len(skin.joints) == rig.joint_count
    assert [gltf.nodes[i].name for i in skin.joints] == rig.joint_names
    mesh_nodes = [i for i, n in enumerate(gltf.nodes) if n.mesh is not None]
    assert mesh_nodes == [0] and gltf.nodes[0].skin == 0
    assert 0 in gltf.scenes[0].nodes and all(0 not in (n.children or []) for n in gltf.nodes)
    root = skin.joints[int(np.flatnonzero(rig.parents < 0)[0])]
    assert skin.skeleton == root and root in gltf.scenes[0].nodes
    inverse_bind = accessor_array(gltf, skin.inverseBindMatrices).astype(np.float64)
    np.testing.assert_allclose(
        inverse_bind @ rig.bind_transforms, np.broadcast_to(np.eye(4), inverse_bind.shape), atol=1e-5
    )
    np.testing.assert_allclose(_joint_worlds(gltf), rig.bind_transforms, atol=1e-5)  # nodes hold the bind pose
    attributes = gltf.meshes[0].primitives[0].attributes
    positions = accessor_array(gltf, attributes.POSITION)
    np.testing.assert_allclose(positions, demo.mesh.vertices, atol=1e-6)
    position_accessor = gltf.accessors[attributes.POSITION]
    np.testing.assert_allclose(position_accessor.min, positions.min(axis=0))
    np.testing.assert_allclose(position_accessor.max, positions.max(axis=0))
    joints = accessor_array(gltf, attributes.JOINTS_0)
    weights = accessor_array(gltf, attributes.WEIGHTS_0)
    assert joints.dtype == np.uint8 and joints.max() < rig.joint_count
    np.testing.assert_allclose(weights.astype(np.float64).sum(axis=1), 1.0, atol=1e-6)
    assert np.all(np.diff(weights, axis=1) <= 0)  # sorted by weight
    normals = accessor_array(gltf, attributes.NORMAL)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    indices = accessor_array(gltf, gltf.meshes[0].primitives[0].indices)
    np.testing.assert_array_equal(indices.reshape(-1, 3), demo.mesh.faces)


def test_demo_glb_animation_matches_retargeted_motion(demo, demo_glb):
    """Give one sampler per joint and path whose keys reproduce the retargeted world transforms."""
    gltf = read_gltf(demo_glb)
    animation = gltf.animations[0]
    joint_count = demo.rig.joint_count
    assert len(animation.samplers) == len(animation.channels) == 3 * joint_count
    paths = {(c.target.node, c.target.path) for c in animation.channels}
    assert paths == {(n, p) for n in gltf.skins[0].joints for p in ("translation", "rotation", "scale")}
    times = accessor_array(gltf, animation.samplers[0].input)[:, 0]
    frame_count = demo.animation.frame_count
    np.testing.assert_allclose(times, np.arange(frame_count) / demo.animation.frames_per_second, rtol=1e-6)
    assert all(s.interpolation == "LINEAR" for s in animation.samplers)
    expected = world_animation(demo.animation, demo.rig.parents)
    for frame in (0, frame_count // 2, frame_count - 1):
        np.testing.assert_allclose(_joint_worlds(gltf, _sampled_local(gltf, frame)), expected[frame], atol=1e-5)


def test_z_up_centimetres_are_converted_and_skin_alike(tmp_path):
    """Write a Z-up centimetre rig in Y-up metres such that skinning commutes with the conversion."""
    rig, mesh, weights, animation = _chain_rig()
    path = write_gltf(tmp_path / "chain.glb", rig, mesh, weights=weights, animation=animation)
    gltf = read_gltf(path)
    scale, rotation = gltf_conversion("Z", 0.01)
    assert scale == 0.01 and np.allclose(rotation @ [0, 0, 1], [0, 1, 0])
    attributes = gltf.meshes[0].primitives[0].attributes
    positions = accessor_array(gltf, attributes.POSITION).astype(np.float64)
    np.testing.assert_allclose(positions, 0.01 * mesh.vertices @ rotation.T, atol=1e-6)
    assert getattr(attributes, "JOINTS_1", None) is not None and getattr(attributes, "JOINTS_2", None) is None
    joints = np.concatenate([accessor_array(gltf, attributes.JOINTS_0), accessor_array(gltf, attributes.JOINTS_1)], 1)
    values = np.concatenate([accessor_array(gltf, attributes.WEIGHTS_0), accessor_array(gltf, attributes.WEIGHTS_1)], 1)
    np.testing.assert_allclose(values.astype(np.float64).sum(axis=1), 1.0, atol=1e-6)
    for row_joints, row_values in zip(joints, values, strict=True):  # a joint appears once per vertex
        used = row_joints[row_values > 0]
        assert len(used) == len(set(used.tolist()))
    inverse_bind = accessor_array(gltf, gltf.skins[0].inverseBindMatrices).astype(np.float64)
    frame = 3
    gltf_points = _skin(positions, joints, values, _joint_worlds(gltf, _sampled_local(gltf, frame)) @ inverse_bind)
    indices, raw = (np.asarray(a) for a in weights)
    skinning = world_animation(animation, rig.parents)[frame] @ np.linalg.inv(rig.bind_transforms)
    mesh_points = _skin(mesh.vertices, indices, raw / raw.sum(axis=1, keepdims=True), skinning)
    np.testing.assert_allclose(gltf_points, 0.01 * mesh_points @ rotation.T, atol=1e-5)


def test_gltf_json_embeds_the_same_data(demo, demo_glb, tmp_path):
    """Write .gltf with a data-URI buffer holding the same accessors as the .glb."""
    path = write_gltf(
        tmp_path / "demo.gltf", demo.rig, demo.mesh, weights=(demo.joint_indices, demo.joint_weights),
        animation=demo.animation, metadata={"rigwarp:limbNodes": demo.rig.limb_nodes, "scale": np.float32(2)},
    )  # fmt: skip
    embedded, binary = read_gltf(path), read_gltf(demo_glb)
    assert embedded.buffers[0].uri.startswith("data:application/octet-stream;base64,")
    assert embedded.asset.extras["rigwarp:limbNodes"] == {k: int(v) for k, v in demo.rig.limb_nodes.items()}
    assert len(embedded.accessors) == len(binary.accessors)
    for index in (0, len(binary.accessors) // 2, len(binary.accessors) - 1):
        np.testing.assert_array_equal(accessor_array(embedded, index), accessor_array(binary, index))


def test_write_gltf_rejects_bad_targets_and_inputs(demo, tmp_path):
    """Raise InputError for a wrong suffix, a missing folder, missing or mismatched weights; keep old files."""
    weights = (demo.joint_indices, demo.joint_weights)
    with pytest.raises(InputError, match="suffix"):
        write_gltf(tmp_path / "out.fbx", demo.rig, demo.mesh, weights=weights)
    with pytest.raises(InputError, match="does not exist"):
        write_gltf(tmp_path / "nowhere" / "out.glb", demo.rig, demo.mesh, weights=weights)
    with pytest.raises(InputError, match="skin weights"):
        write_gltf(tmp_path / "out.glb", demo.rig, demo.mesh, weights=None)
    existing = tmp_path / "keep.glb"
    existing.write_bytes(b"old")
    with pytest.raises(InputError, match="vertices"):
        write_gltf(existing, demo.rig, demo.mesh, weights=(demo.joint_indices[:10], demo.joint_weights[:10]))
    assert existing.read_bytes() == b"old"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_khronos_validator_reports_no_errors(validator, demo, demo_glb, tmp_path):
    """Pass the Khronos glTF validator with 0 errors and 0 warnings (GLB, embedded glTF, Z-up centimetres)."""
    embedded = write_gltf(tmp_path / "demo.gltf", demo.rig, demo.mesh, weights=(demo.joint_indices, demo.joint_weights))
    rig, mesh, weights, animation = _chain_rig(seed=3)
    chain = write_gltf(tmp_path / "chain.glb", rig, mesh, weights=weights, animation=animation)
    result = _validate(demo_glb, embedded, chain)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count(": 0 errors, 0 warnings") == 3, result.stdout


@pytest.mark.parametrize("name", ["cesiumman", "makehuman"])
def test_shared_characters_pass_the_validator(validator, shared_data, tmp_path, name):
    """Rig a shared character with the CMU motion (every 16th frame), write GLB and validate it clean."""
    from groundtruth import characters as ch

    character = {"cesiumman": ch.load_cesiumman, "makehuman": ch.load_makehuman}[name](shared_data)
    limbs = {tag: tuple(float(c) for c in p) for tag, p in ch.extremities(character).items()}
    result = rig_to_usd(
        character.mesh, shared_data / "bvh" / "cmu" / "01_01.bvh", None, limbs=limbs, stride=16, device="cpu"
    )
    path = write_gltf(
        tmp_path / f"{name}.glb", result.rig, result.mesh, weights=(result.joint_indices, result.joint_weights),
        animation=result.animation,
    )  # fmt: skip
    report = _validate(path)
    assert report.returncode == 0 and ": 0 errors" in report.stdout, report.stdout + report.stderr
    height = np.ptp(accessor_array(read_gltf(path), 0)[:, 1])
    assert 1.4 < height < 2.0  # metres, whatever the source units (MakeHuman is in decimetres)


# ---------------------------------------------------------------------------------------------- the asset


def _asset(tmp_path):
    from rigwarp.mesh_io import load_mesh
    from tests.test_mesh_io import write_asset_obj
    from tests.test_usdskel import _make_rig, _make_weights

    path, corner_uv = write_asset_obj(tmp_path, helper=False)
    mesh = load_mesh(path)
    return mesh, corner_uv, _make_rig(), _make_weights(len(mesh.vertices))


def test_write_gltf_keeps_parts_uvs_normals_and_embedded_texture(tmp_path):
    """One skinned mesh per OBJ group, vertices split at UV seams so every corner keeps its UV,
    normals present, the material's texture embedded byte for byte; validator-clean where installed."""
    mesh, corner_uv, rig, weights = _asset(tmp_path)
    path = write_gltf(tmp_path / "asset.glb", rig, mesh, weights=weights)
    gltf = read_gltf(path)
    assert [m.name for m in gltf.meshes] == ["body", "arm"]
    mesh_nodes = [n for n in gltf.nodes if n.mesh is not None]
    assert [n.skin for n in mesh_nodes] == [0, 0]
    starts = np.arange(0, 48, 4)
    for k, gltf_mesh in enumerate(gltf.meshes):
        (primitive,) = gltf_mesh.primitives
        positions = accessor_array(gltf, primitive.attributes.POSITION)
        uv = accessor_array(gltf, primitive.attributes.TEXCOORD_0)
        normals = accessor_array(gltf, primitive.attributes.NORMAL)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
        triangles = accessor_array(gltf, primitive.indices).reshape(-1, 3)
        # Each quad's fan (0, 1, 2), (0, 2, 3): corner UVs of the source, in the source's order.
        quads = triangles.reshape(-1, 2, 3)[:, [0, 0, 0, 1], [0, 1, 2, 2]]
        expected = corner_uv[np.concatenate([np.arange(s, s + 4) for s in starts[6 * k : 6 * k + 6]])]
        got = uv[quads.reshape(-1)]
        np.testing.assert_allclose(np.stack([got[:, 0], 1 - got[:, 1]], 1), expected, atol=1e-6)
        source_points = mesh.vertices[
            mesh.polygon_indices[np.concatenate([np.arange(s, s + 4) for s in starts[6 * k : 6 * k + 6]])]
        ]
        np.testing.assert_allclose(positions[quads.reshape(-1)], source_points, atol=1e-6)
    (material,) = gltf.materials
    assert material.pbrMetallicRoughness.baseColorFactor == pytest.approx([0.5, 0.25, 0.125, 1.0])
    image = gltf.images[gltf.textures[material.pbrMetallicRoughness.baseColorTexture.index].source]
    view = gltf.bufferViews[image.bufferView]
    assert (
        gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength] == (tmp_path / "skin.png").read_bytes()
    )


def test_write_gltf_asset_passes_the_validator(validator, tmp_path):
    mesh, _, rig, weights = _asset(tmp_path)
    path = write_gltf(tmp_path / "asset.glb", rig, mesh, weights=weights)
    report = _validate(path)
    assert report.returncode == 0 and ": 0 errors, 0 warnings" in report.stdout, report.stdout + report.stderr


@pytest.mark.parametrize("relative", ["khronos/CesiumMan.glb", "quaternius/more/quaternius_UMM_Spacesuit.gltf"])
def test_shared_gltf_round_trips_uvs_materials_and_parts(shared_data, tmp_path, relative):
    """Read a shared glTF, write it rigged: the same meshes, UVs, normals and materials (values compared)."""
    from rigwarp.mesh_io import load_mesh
    from tests.test_usdskel import _make_rig, _make_weights

    source = shared_data / "characters" / relative
    if not source.is_file():
        pytest.skip(f"{relative} not in the shared data")
    mesh = load_mesh(source)
    path = write_gltf(tmp_path / "out.glb", _make_rig(), mesh, weights=_make_weights(len(mesh.vertices)))
    gltf = read_gltf(path)
    assert [m.name for m in gltf.meshes] == [p.name for p in mesh.parts]
    first = 0
    for gltf_mesh, part in zip(gltf.meshes, mesh.parts, strict=True):
        attributes = gltf_mesh.primitives[0].attributes
        uv = accessor_array(gltf, attributes.TEXCOORD_0)
        rows = np.unique(mesh.polygon_indices.reshape(-1, 3)[part.polygons])
        np.testing.assert_allclose(uv[:, 0], mesh.uv_sets["st"].values[rows, 0], atol=1e-6)
        np.testing.assert_allclose(1 - uv[:, 1], mesh.uv_sets["st"].values[rows, 1], atol=1e-6)
        np.testing.assert_allclose(accessor_array(gltf, attributes.NORMAL), mesh.normals.values[rows], atol=1e-6)
        first += len(rows)
    assert [m.name for m in gltf.materials] == [m.name for m in mesh.materials]
    for written, material in zip(gltf.materials, mesh.materials, strict=True):
        assert written.pbrMetallicRoughness.baseColorFactor == pytest.approx(list(material.base_color))
        if material.base_color_texture is not None:
            image = gltf.images[gltf.textures[written.pbrMetallicRoughness.baseColorTexture.index].source]
            view = gltf.bufferViews[image.bufferView]
            blob = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
            assert blob == material.base_color_texture.read_bytes()


def test_write_gltf_keeps_the_vertex_order_and_the_arrays(tmp_path):
    """Read back positions, indices and normals as given, in a vertex order that is not first use."""
    from rigwarp.writing import smooth_normals

    rig, mesh, weights, _ = _chain_rig()
    rng = np.random.default_rng(4)
    numbering = rng.permutation(len(mesh.vertices))  # vertex v becomes numbering[v]
    vertices = np.empty_like(mesh.vertices)
    vertices[numbering] = mesh.vertices
    shuffled = Mesh(vertices * 0.01, numbering[mesh.faces], name="shuffled", up_axis="Y", meters_per_unit=1.0)
    indices, values = (np.empty_like(a) for a in weights)
    indices[numbering], values[numbering] = weights
    gltf = read_gltf(write_gltf(tmp_path / "s.glb", rig, shuffled, weights=(indices, values)))
    primitive = gltf.meshes[0].primitives[0]
    np.testing.assert_array_equal(
        accessor_array(gltf, primitive.attributes.POSITION), shuffled.vertices.astype(np.float32)
    )
    np.testing.assert_array_equal(accessor_array(gltf, primitive.indices).reshape(-1, 3), shuffled.faces)
    np.testing.assert_allclose(
        accessor_array(gltf, primitive.attributes.NORMAL), smooth_normals(shuffled.vertices, shuffled.faces), atol=1e-7
    )
    joints = np.concatenate(
        [accessor_array(gltf, primitive.attributes.JOINTS_0), accessor_array(gltf, primitive.attributes.JOINTS_1)], 1
    )
    written = np.concatenate(
        [accessor_array(gltf, primitive.attributes.WEIGHTS_0), accessor_array(gltf, primitive.attributes.WEIGHTS_1)], 1
    )
    for v in range(len(vertices)):  # per vertex the same joints with the same (merged, normalised) weights
        want: dict[int, float] = {}
        for j, w in zip(indices[v].tolist(), (values[v] / values[v].sum()).tolist(), strict=True):
            want[j] = want.get(j, 0.0) + w
        got = {int(j): float(w) for j, w in zip(joints[v], written[v], strict=True) if w > 0}
        assert got.keys() == want.keys()
        np.testing.assert_allclose([got[j] for j in want], list(want.values()), atol=1e-6)


@pytest.mark.parametrize(
    "rows",
    [
        np.random.default_rng(0).integers(0, 7, (500, 3)),  # small non-negative ints: one packed key
        np.random.default_rng(1).integers(-4, 4, (500, 2)),  # negative ints: the lexsort path
        np.random.default_rng(2).integers(0, 2**40, (50, 3)),  # too wide to pack
        np.random.default_rng(3).random((500, 2)).round(1).astype(np.float32),  # repeated UVs
        np.array([[0.0, 1.0], [np.nan, 0.0], [0.0, 1.0], [np.nan, 0.0], [-1.0, 2.0]]),
        np.zeros((0, 2)),
    ],
)
def test_unique_rows_is_numpys_unique_of_rows(rows):
    """Give np.unique(axis=0, return_inverse=True)'s rows and inverse, which the writers relied on."""
    from rigwarp.writing import unique_rows

    unique, inverse = unique_rows(rows)
    want, want_inverse = np.unique(rows, axis=0, return_inverse=True)
    np.testing.assert_array_equal(unique, want)
    np.testing.assert_array_equal(inverse, want_inverse.reshape(-1))
