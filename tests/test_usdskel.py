"""Tests of the UsdSkel writer and the inspection stage, checked with the USD API itself."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel
from scipy.spatial.transform import Rotation

from rigwarp import usdskel
from rigwarp.errors import InputError
from rigwarp.types import GeometricSkeleton, JointAnimation, LogicSkeleton, Mesh, NodeKind, Rig, VoxelGrid
from rigwarp.usdskel import add_skeleton_debug_prims, joint_paths, write_inspect_stage, write_usd

JOINT_NAMES = ["mixamorig:Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "LeftHand"]
PARENTS = np.array([-1, 0, 1, 1, 3, 4])
INFLUENCE_COUNT = 4


def _local(rotvec, translation) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = translation
    return m


def _make_rig(seed: int = 0) -> Rig:
    """Six joints whose bind pose has rotations and translations; rest = local of bind."""
    rng = np.random.default_rng(seed)
    offsets = [[0.1, 1.0, -0.2], [0, 0.3, 0], [0, 0.4, 0], [0.2, 0.25, 0], [0.3, 0, 0], [0.25, 0, 0]]
    local = np.stack([_local(rng.normal(scale=0.4, size=3), t) for t in offsets])
    bind = np.empty_like(local)
    for j, p in enumerate(PARENTS):
        bind[j] = local[j] if p < 0 else bind[p] @ local[j]
    rest = np.stack([bind[j] if p < 0 else np.linalg.inv(bind[p]) @ bind[j] for j, p in enumerate(PARENTS)])
    logic = LogicSkeleton(list(JOINT_NAMES), PARENTS.copy(), rest.copy(), np.zeros(6, dtype=bool))
    return Rig(list(JOINT_NAMES), PARENTS.copy(), bind, rest, logic, None, {}, {})


def _make_mesh(name: str = "test:body") -> Mesh:
    """A closed box of 6 x 6 x 6 vertices per face grid around the rig."""
    n = 6
    lin = np.linspace(0.0, 1.0, n)
    grid = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), axis=-1).reshape(-1, 3)
    on_surface = np.any((grid == 0.0) | (grid == 1.0), axis=1)
    vertices = grid[on_surface] * [1.2, 2.0, 0.6] + [-0.2, 0.2, -0.5]
    # Triangles are not needed to be a manifold for skinning checks; a fan over consecutive vertices suffices.
    faces = np.stack([np.zeros(len(vertices) - 2), np.arange(1, len(vertices) - 1), np.arange(2, len(vertices))], 1)
    return Mesh(vertices, faces.astype(np.int64), name=name, up_axis="Y", meters_per_unit=None)


def _make_weights(vertex_count: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Random (V, 4) influences on distinct joints with random weights, not normalised."""
    rng = np.random.default_rng(seed)
    indices = np.stack([rng.permutation(len(JOINT_NAMES))[:INFLUENCE_COUNT] for _ in range(vertex_count)])
    weights = rng.random((vertex_count, INFLUENCE_COUNT)) + 0.01
    return indices, weights


def _rest_animation(rig: Rig, frame_count: int = 3, *, fps: float = 30.0, start: int = 0) -> JointAnimation:
    """Animation that holds the rest pose, with frame 1 bending the elbow (LeftForeArm) by 60 degrees."""
    rest = rig.rest_transforms
    translations = np.repeat(rest[None, :, :3, 3], frame_count, axis=0)
    rotations = np.repeat(Rotation.from_matrix(rest[:, :3, :3]).as_quat()[None], frame_count, axis=0)
    bent = Rotation.from_matrix(rest[4, :3, :3]) * Rotation.from_euler("z", 60, degrees=True)
    rotations[1, 4] = bent.as_quat()
    scales = np.ones((frame_count, len(JOINT_NAMES), 3))
    return JointAnimation(translations, rotations, scales, frames_per_second=fps, start_frame=start)


def _make_geometric_skeleton() -> GeometricSkeleton:
    """A star: root connection node 0, three flow chains of two nodes, each ending in an end node."""
    voxel = 0.05
    positions = [[0, 0, 0]]
    parents = [-1]
    kinds = [NodeKind.CONNECTION]
    for direction in ([1, 0, 0], [0, 1, 0], [-1, -1, 0]):
        prev = 0
        for step in (1, 2, 3):
            positions.append(np.multiply(direction, step * voxel))
            parents.append(prev)
            kinds.append(NodeKind.END if step == 3 else NodeKind.FLOW)
            prev = len(positions) - 1
    grid = VoxelGrid(np.zeros((2, 2, 2), np.uint8), np.zeros(3), voxel)
    return GeometricSkeleton(
        positions=np.asarray(positions, dtype=np.float64),
        parents=np.asarray(parents, dtype=np.int64),
        kinds=np.asarray(kinds, dtype=np.int8),
        thickness=np.full(len(positions), voxel),
        segments=[],
        root=0,
        solid=grid,
        curve=grid,
    )


def _skel_query(stage: Usd.Stage):
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetDefaultPrim())
    assert root, "defaultPrim is not a SkelRoot"
    cache.Populate(root, Usd.PrimDefaultPredicate)
    skel_query = cache.GetSkelQuery(UsdSkel.Skeleton(root.GetPrim().GetChild("Skeleton")))
    return cache, root, skel_query


def _bake_copy(path, tmp_path) -> Usd.Stage:
    """Bake skinning into a copy of the written stage (the written file itself stays as it is)."""
    copy = tmp_path / "baked.usda"
    written = Usd.Stage.Open(str(path))  # held in a variable: the layer dies with a temporary stage
    assert written.GetRootLayer().Export(str(copy))
    stage = Usd.Stage.Open(str(copy))
    assert UsdSkel.BakeSkinning(UsdSkel.Root(stage.GetDefaultPrim()))
    return stage


def _points(stage: Usd.Stage, time=None) -> np.ndarray:
    mesh = UsdGeom.Mesh(stage.GetDefaultPrim().GetChild("Mesh"))
    return np.array(mesh.GetPointsAttr().Get(Usd.TimeCode.Default() if time is None else time))


def _gf_to_numpy(matrices) -> np.ndarray:
    """Row-vector Gf matrices as the project's column-vector (J, 4, 4) numpy."""
    return np.transpose(np.array(matrices), (0, 2, 1))


# ---------------------------------------------------------------------------------------------- joint paths


def test_joint_paths_sanitise_and_keep_siblings_unique():
    """Make every element a valid prim name and suffix sibling clashes."""
    names = ["mixamorig:Hips", "a b", "a:b", "a_b", "9x"]
    paths = joint_paths(names, np.array([-1, 0, 0, 1, 0]))
    assert paths == [
        "mixamorig_Hips",
        "mixamorig_Hips/a_b",
        "mixamorig_Hips/a_b_1",
        "mixamorig_Hips/a_b/a_b",
        "mixamorig_Hips/_x",
    ]
    valid, reason = UsdSkel.Topology(paths).Validate()
    assert valid, reason


def test_joint_paths_rejects_child_before_parent():
    """Refuse a hierarchy whose parent comes after its child."""
    with pytest.raises(InputError, match="parent"):
        joint_paths(["a", "b"], np.array([1, -1]))
    with pytest.raises(InputError, match="entries"):
        joint_paths(["a", "b"], np.array([-1]))


# ---------------------------------------------------------------------------------------------- write_usd


@pytest.fixture
def rigged(tmp_path):
    """A rig, mesh and weights written to tmp_path/rig.usda without animation."""
    rig, mesh = _make_rig(), _make_mesh()
    weights = _make_weights(len(mesh.vertices))
    path = write_usd(tmp_path / "rig.usda", rig, mesh, weights=weights)
    return path, rig, mesh, weights


def test_write_usd_topology_and_bind_transforms(rigged):
    """Read back a valid topology, the input bind transforms, and the rest transforms."""
    path, rig, _mesh, _ = rigged
    stage = Usd.Stage.Open(str(path))
    assert stage.GetDefaultPrim().GetName() == "test_body"
    _, _, skel_query = _skel_query(stage)
    assert skel_query
    joints = skel_query.GetJointOrder()
    assert list(joints) == joint_paths(JOINT_NAMES, PARENTS)
    assert joints[0] == "mixamorig_Hips"
    valid, reason = UsdSkel.Topology(joints).Validate()
    assert valid, reason
    np.testing.assert_allclose(_gf_to_numpy(skel_query.GetJointWorldBindTransforms()), rig.bind_transforms, atol=1e-6)
    skeleton = UsdSkel.Skeleton(stage.GetDefaultPrim().GetChild("Skeleton"))
    np.testing.assert_allclose(_gf_to_numpy(skeleton.GetRestTransformsAttr().Get()), rig.rest_transforms, atol=1e-6)
    assert list(skeleton.GetJointNamesAttr().Get()) == JOINT_NAMES


def test_write_usd_rest_skinning_transforms_are_identity(rigged):
    """Give identity skinning transforms at rest when there is no animation."""
    stage = Usd.Stage.Open(str(rigged[0]))
    _, _, skel_query = _skel_query(stage)
    skinning = np.array(skel_query.ComputeSkinningTransforms(Usd.TimeCode.Default()))
    np.testing.assert_allclose(skinning, np.tile(np.eye(4), (len(JOINT_NAMES), 1, 1)), atol=1e-5)


def test_write_usd_weight_primvars_normalised_and_sorted(rigged):
    """Write vertex primvars of elementSize N with weights summing to 1, sorted descending, same pairs."""
    path, _rig, mesh, (indices_in, weights_in) = rigged
    stage = Usd.Stage.Open(str(path))
    cache, _, _ = _skel_query(stage)
    mesh_prim = stage.GetDefaultPrim().GetChild("Mesh")
    skinning_query = cache.GetSkinningQuery(mesh_prim)
    assert skinning_query.HasJointInfluences()
    assert skinning_query.GetNumInfluencesPerComponent() == INFLUENCE_COUNT
    binding = UsdSkel.BindingAPI(mesh_prim)
    for primvar in (binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()):
        assert primvar.GetElementSize() == INFLUENCE_COUNT
        assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex
    indices = np.array(binding.GetJointIndicesPrimvar().Get()).reshape(-1, INFLUENCE_COUNT)
    weights = np.array(binding.GetJointWeightsPrimvar().Get()).reshape(-1, INFLUENCE_COUNT)
    assert indices.shape[0] == len(mesh.vertices)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    assert np.all(np.diff(weights, axis=1) <= 0)
    expected = weights_in / weights_in.sum(axis=1, keepdims=True)
    for v in range(len(indices)):
        got = dict(zip(indices[v].tolist(), weights[v].tolist(), strict=True))
        want = dict(zip(indices_in[v].tolist(), expected[v].tolist(), strict=True))
        assert got.keys() == want.keys()
        np.testing.assert_allclose([got[k] for k in want], list(want.values()), atol=1e-6)
    assert UsdSkel.BindingAPI(mesh_prim).GetGeomBindTransformAttr().Get() == Gf.Matrix4d(1.0)


def test_write_usd_bake_at_rest_keeps_points(rigged, tmp_path):
    """Leave the rest points in place when skinning is baked without animation."""
    path, _, mesh, _ = rigged
    baked = _bake_copy(path, tmp_path)
    np.testing.assert_allclose(_points(baked), mesh.vertices, atol=1e-5)


def test_write_usd_animation_bakes_to_moved_points(tmp_path):
    """Keep points at rest frames and move the forearm's vertices at the bent frame."""
    rig, mesh = _make_rig(), _make_mesh()
    animation = _rest_animation(rig, start=10)
    path = write_usd(tmp_path / "anim.usda", rig, mesh, weights=_make_weights(len(mesh.vertices)), animation=animation)
    baked = _bake_copy(path, tmp_path)
    np.testing.assert_allclose(_points(baked, 10), mesh.vertices, atol=1e-5)
    np.testing.assert_allclose(_points(baked, 12), mesh.vertices, atol=1e-5)
    moved = np.linalg.norm(_points(baked, 11) - mesh.vertices, axis=1)
    assert moved.max() > 1e-2


def test_write_usd_animation_round_trips(tmp_path):
    """Read back translations, rotations, scales, time samples and stage time metadata."""
    rig, mesh = _make_rig(), _make_mesh()
    rng = np.random.default_rng(3)
    animation = _rest_animation(rig, frame_count=4, fps=24.0, start=5)
    animation.translations += rng.normal(scale=0.1, size=animation.translations.shape)
    animation.scales[2, 3] = [1.5, 0.5, 2.0]
    path = write_usd(tmp_path / "anim.usdc", rig, mesh, weights=_make_weights(len(mesh.vertices)), animation=animation)
    stage = Usd.Stage.Open(str(path))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (5, 8)
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert stage.GetFramesPerSecond() == 24.0
    skeleton_prim = stage.GetDefaultPrim().GetChild("Skeleton")
    source = UsdSkel.BindingAPI(skeleton_prim).GetAnimationSourceRel().GetTargets()
    anim = UsdSkel.Animation(stage.GetPrimAtPath(source[0]))
    assert list(anim.GetJointsAttr().Get()) == joint_paths(JOINT_NAMES, PARENTS)
    assert anim.GetTranslationsAttr().GetTimeSamples() == [5.0, 6.0, 7.0, 8.0]
    for f in range(animation.frame_count):
        time = Usd.TimeCode(5 + f)
        np.testing.assert_allclose(np.array(anim.GetTranslationsAttr().Get(time)), animation.translations[f], atol=1e-6)
        quats = anim.GetRotationsAttr().Get(time)
        xyzw = np.array([[*q.GetImaginary(), q.GetReal()] for q in quats])
        np.testing.assert_allclose(xyzw, animation.rotations[f], atol=1e-6)
        np.testing.assert_allclose(np.array(anim.GetScalesAttr().Get(time)), animation.scales[f], atol=1e-3)
    _, _, skel_query = _skel_query(stage)
    local = _gf_to_numpy(skel_query.ComputeJointLocalTransforms(Usd.TimeCode(6)))
    expected = rig.rest_transforms[:, :3, :3]
    np.testing.assert_allclose(local[:, :3, 3], animation.translations[1], atol=1e-5)
    np.testing.assert_allclose(local[[0, 1, 2, 3, 5], :3, :3], expected[[0, 1, 2, 3, 5]], atol=1e-5)


def test_write_usd_passes_usd_validators(tmp_path):
    """Pass every validator registered in pxr.UsdValidation without an error, debug prims included."""
    validation = pytest.importorskip("pxr.UsdValidation", reason="this usd-core has no UsdValidation")
    if not hasattr(validation, "ValidationContext"):
        pytest.skip("this usd-core's UsdValidation has no ValidationContext")
    rig, mesh = _make_rig(), _make_mesh()
    rig.geometric = _make_geometric_skeleton()
    rig.limb_nodes = {"head": 3}
    path = write_usd(
        tmp_path / "valid.usda",
        rig,
        mesh,
        weights=_make_weights(len(mesh.vertices)),
        animation=_rest_animation(rig),
        debug=True,
        metadata={"rigwarp:skinning": "geodesic-voxel", "version": "0.1.0", "voxel_size": 0.05, "picks": [3, 6]},
    )
    stage = Usd.Stage.Open(str(path))
    validators = validation.ValidationRegistry().GetOrLoadAllValidators()
    assert validators
    errors = [
        e.GetErrorAsString()
        for e in validation.ValidationContext(validators).Validate(stage)
        if e.GetType() == validation.ValidationErrorType.Error
    ]
    assert errors == []


def test_write_usd_debug_prims_do_not_change_skinning(tmp_path):
    """Add Debug prims beside the mesh while only the mesh is skinned and baking stays at rest."""
    rig, mesh = _make_rig(), _make_mesh()
    rig.geometric = _make_geometric_skeleton()
    path = write_usd(tmp_path / "debug.usda", rig, mesh, weights=_make_weights(len(mesh.vertices)), debug=True)
    stage = Usd.Stage.Open(str(path))
    debug = stage.GetDefaultPrim().GetChild("Debug")
    assert debug.IsA(UsdGeom.Xform)
    assert debug.GetChild("Ends").GetChild("end_3").IsA(UsdGeom.Sphere)
    cache, root, _ = _skel_query(stage)
    bindings = cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate)
    skinned = [q.GetPrim().GetPath() for b in bindings for q in b.GetSkinningTargets()]
    assert skinned == [stage.GetDefaultPrim().GetChild("Mesh").GetPath()]
    np.testing.assert_allclose(_points(_bake_copy(path, tmp_path)), mesh.vertices, atol=1e-5)


def test_write_usd_without_weights_binds_nearest_bone(tmp_path):
    """Bind each vertex rigidly to the joint driving its nearest bone when no weights are given."""
    rig = _make_rig()
    p = rig.positions
    # Midpoints of the bones hips->spine (driven by hips) and elbow->hand (driven by the elbow).
    vertices = np.stack([(p[0] + p[1]) / 2, (p[4] + p[5]) / 2, p[4] + 0.01, (p[3] + p[4]) / 2])
    mesh = Mesh(vertices, np.array([[0, 1, 2], [1, 2, 3]]), name="few")
    stage = Usd.Stage.Open(str(write_usd(tmp_path / "rigid.usda", rig, mesh)))
    binding = UsdSkel.BindingAPI(stage.GetDefaultPrim().GetChild("Mesh"))
    assert binding.GetJointIndicesPrimvar().GetElementSize() == 1
    assert list(binding.GetJointIndicesPrimvar().Get()) == [0, 4, 4, 3]
    assert list(binding.GetJointWeightsPrimvar().Get()) == [1.0] * 4


def test_write_usd_stage_metadata(tmp_path):
    """Write up axis, metersPerUnit and customLayerData as given, and the mesh's or 1.0 otherwise."""
    rig, mesh = _make_rig(), _make_mesh()
    weights = _make_weights(len(mesh.vertices))
    meta = {"rigwarp:skinning": "geodesic-voxel", "voxel_size": 0.01, "limbs": {"head": 3}, "picks": [3, 6]}
    stage = Usd.Stage.Open(
        str(
            write_usd(tmp_path / "a.usda", rig, mesh, weights=weights, up_axis="z", meters_per_unit=0.01, metadata=meta)
        )
    )
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    data = stage.GetRootLayer().customLayerData
    assert data["rigwarp:skinning"] == "geodesic-voxel"
    assert data["voxel_size"] == 0.01
    assert dict(data["limbs"]) == {"head": 3}
    assert list(data["picks"]) == [3, 6]
    assert stage.GetDefaultPrim().IsA(UsdSkel.Root)
    default = Usd.Stage.Open(str(write_usd(tmp_path / "b.usda", rig, mesh, weights=weights)))
    assert UsdGeom.GetStageUpAxis(default) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(default) == 1.0
    in_cm = Mesh(mesh.vertices, mesh.faces, name="cm", up_axis="Z", meters_per_unit=0.01)
    from_mesh = Usd.Stage.Open(str(write_usd(tmp_path / "c.usda", rig, in_cm, weights=weights)))
    assert UsdGeom.GetStageUpAxis(from_mesh) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(from_mesh) == 0.01


def test_write_usd_empty_mesh_writes_empty_mesh(tmp_path):
    """Write an empty but well-formed bound mesh for a mesh with no vertices."""
    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), name="")
    stage = Usd.Stage.Open(str(write_usd(tmp_path / "empty.usda", _make_rig(), empty)))
    assert stage.GetDefaultPrim().GetName() == "mesh"
    assert len(_points(stage)) == 0
    assert len(UsdSkel.BindingAPI(stage.GetDefaultPrim().GetChild("Mesh")).GetJointIndicesPrimvar().Get()) == 0


def _subdivided_box() -> Mesh:
    """The test box split (each triangle into four) with the new edge-midpoint vertices numbered after the
    old ones, as trimesh's subdivide does: face corners jump between the two ranges (the vertex order
    in which USD's crate writer is slowest), and that order must come back as it was written."""
    box = _make_mesh()
    faces = np.asarray(box.faces, np.int64)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, edge_id = np.unique(edges, axis=0, return_inverse=True)
    mid = len(box.vertices) + edge_id.reshape(3, -1).T  # (F, 3): midpoints of edges ab, bc, ca
    a, b, c = faces.T
    ab, bc, ca = mid.T
    split = np.concatenate([np.stack(t, 1) for t in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])])
    vertices = np.concatenate([box.vertices, box.vertices[unique].mean(axis=1)])
    return Mesh(vertices, split, name="subdivided", up_axis="Y", meters_per_unit=None)


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_write_usd_arrays_read_back_equal_to_the_inputs(tmp_path, suffix):
    """Read back points, topology, normals and influences exactly as given, in the vertex order given."""
    from rigwarp.writing import smooth_normals

    rig, mesh = _make_rig(), _subdivided_box()
    indices_in, weights_in = _make_weights(len(mesh.vertices), seed=3)
    path = write_usd(tmp_path / f"rig{suffix}", rig, mesh, weights=(indices_in, weights_in))
    stage = Usd.Stage.Open(str(path))
    usd_mesh = UsdGeom.Mesh(stage.GetDefaultPrim().GetChild("Mesh"))
    points = usd_mesh.GetPointsAttr()
    assert points.GetTypeName() == Sdf.ValueTypeNames.Point3fArray
    np.testing.assert_array_equal(np.asarray(points.Get()), mesh.vertices.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(usd_mesh.GetFaceVertexIndicesAttr().Get()), mesh.faces.reshape(-1))
    np.testing.assert_array_equal(np.asarray(usd_mesh.GetFaceVertexCountsAttr().Get()), np.full(len(mesh.faces), 3))
    assert usd_mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_array_equal(
        np.asarray(usd_mesh.GetNormalsAttr().Get()), smooth_normals(mesh.vertices, mesh.faces).astype(np.float32)
    )
    binding = UsdSkel.BindingAPI(usd_mesh.GetPrim())
    joint_indices, joint_weights = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
    assert joint_indices.GetTypeName() == Sdf.ValueTypeNames.IntArray
    assert joint_weights.GetTypeName() == Sdf.ValueTypeNames.FloatArray
    assert joint_indices.GetElementSize() == joint_weights.GetElementSize() == INFLUENCE_COUNT
    # What UsdSkel's own normalise-and-sort gives (random weights: no ties to order).
    expected = (weights_in / weights_in.sum(axis=1, keepdims=True)).astype(np.float32)
    order = np.argsort(-expected, axis=1, kind="stable")
    np.testing.assert_array_equal(
        np.asarray(joint_indices.Get()).reshape(-1, INFLUENCE_COUNT), np.take_along_axis(indices_in, order, 1)
    )
    np.testing.assert_allclose(
        np.asarray(joint_weights.Get()).reshape(-1, INFLUENCE_COUNT),
        np.take_along_axis(expected, order, 1),
        rtol=0,
        atol=1e-7,
    )


@pytest.mark.parametrize(("suffix", "crate"), [(".usda", False), (".usdc", True), (".usd", True)])
def test_write_usd_format_follows_suffix(tmp_path, suffix, crate):
    """Write text for .usda and crate for .usdc / .usd."""
    rig, mesh = _make_rig(), _make_mesh()
    path = write_usd(tmp_path / f"rig{suffix}", rig, mesh, weights=_make_weights(len(mesh.vertices)))
    assert path.read_bytes().startswith(b"PXR-USDC") == crate
    assert Usd.Stage.Open(str(path)).GetDefaultPrim().IsA(UsdSkel.Root)


def test_write_usd_rejects_bad_targets(tmp_path):
    """Raise InputError for an unknown suffix and for a missing folder, writing nothing."""
    rig, mesh = _make_rig(), _make_mesh()
    with pytest.raises(InputError, match="suffix"):
        write_usd(tmp_path / "rig.fbx", rig, mesh)
    with pytest.raises(InputError, match="does not exist"):
        write_usd(tmp_path / "missing" / "rig.usda", rig, mesh)
    assert list(tmp_path.iterdir()) == []


def test_write_usd_rejects_bad_weights(tmp_path):
    """Raise InputError for swapped, out-of-range, mis-shaped or all-zero weights."""
    rig, mesh = _make_rig(), _make_mesh()
    indices, weights = _make_weights(len(mesh.vertices))
    zero = weights.copy()
    zero[7] = 0.0
    out_of_range = indices.copy()
    out_of_range[0, 0] = len(JOINT_NAMES)
    cases = [
        ((weights, indices), "swap"),
        ((out_of_range, weights), "span"),
        ((indices[:-1], weights[:-1]), "shape"),
        ((indices, zero), "all-zero"),
    ]
    for bad, message in cases:
        with pytest.raises(InputError, match=message):
            write_usd(tmp_path / "rig.usda", rig, mesh, weights=bad)
    with pytest.raises(InputError, match="rotations"):
        animation = _rest_animation(rig)
        animation.rotations = animation.rotations[:, :3]
        write_usd(tmp_path / "rig.usda", rig, mesh, weights=(indices, weights), animation=animation)
    assert list(tmp_path.iterdir()) == []


def test_write_usd_is_atomic_when_export_fails(tmp_path, monkeypatch):
    """Keep the existing target and leave no temporary file when the export fails half-way."""
    rig, mesh = _make_rig(), _make_mesh()
    target = tmp_path / "rig.usda"
    target.write_text("#usda 1.0\n# previous version\n")
    before = target.read_bytes()

    def failing_export(stage, path):
        path.write_text(stage.GetRootLayer().ExportToString()[:200])
        raise RuntimeError("disk full")

    monkeypatch.setattr(usdskel, "_export", failing_export)
    with pytest.raises(RuntimeError, match="disk full"):
        write_usd(target, rig, mesh, weights=_make_weights(len(mesh.vertices)))
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["rig.usda"]


# ---------------------------------------------------------------------------------------------- inspection


def test_inspect_stage_shows_every_node(tmp_path):
    """Write a sphere per end and connection node, one instance per flow node, edges and labels."""
    skeleton, mesh = _make_geometric_skeleton(), _make_mesh("scan")
    labels = {"head": 6, "left_hand": 3}
    stage = Usd.Stage.Open(str(write_inspect_stage(tmp_path / "inspect.usda", mesh, skeleton, labels=labels)))
    root = stage.GetDefaultPrim()
    usd_mesh = UsdGeom.Mesh(root.GetChild("Mesh"))
    assert not usd_mesh.GetPrim().HasAPI(UsdSkel.BindingAPI)
    assert usd_mesh.GetDisplayOpacityPrimvar().GetInterpolation() == UsdGeom.Tokens.constant
    assert list(usd_mesh.GetDisplayOpacityPrimvar().Get()) == pytest.approx([0.3])
    prims = {p.GetName(): p for p in stage.Traverse()}
    for node in skeleton.end_nodes:
        sphere = UsdGeom.Sphere(prims[f"end_{node}"])
        assert sphere
        translate = sphere.GetPrim().GetAttribute("xformOp:translate").Get()
        np.testing.assert_allclose(np.array(translate), skeleton.positions[node])
        assert sphere.GetPrim().GetAttribute("rigwarp:nodeId").Get() == node
    for tag, node in labels.items():
        prim = prims[f"end_{node}"]
        assert prim.GetAttribute("rigwarp:label").Get() == tag
        assert prim.GetCustomDataByKey("rigwarp:label") == tag
    assert not prims["end_9"].HasAttribute("rigwarp:label")
    colors = {tuple(UsdGeom.Sphere(prims[f"end_{n}"]).GetDisplayColorAttr().Get()[0]) for n in (3, 6, 9)}
    assert len(colors) == 3
    for node in skeleton.connection_nodes:
        assert (
            UsdGeom.Sphere(prims[f"connection_{node}"]).GetRadiusAttr().Get()
            > UsdGeom.Sphere(prims["end_3"]).GetRadiusAttr().Get()
        )
    flow = np.flatnonzero(skeleton.kinds == NodeKind.FLOW)
    instancers = [UsdGeom.PointInstancer(p) for p in stage.Traverse() if p.IsA(UsdGeom.PointInstancer)]
    assert len(instancers) == 1
    np.testing.assert_allclose(np.array(instancers[0].GetPositionsAttr().Get()), skeleton.positions[flow], atol=1e-6)
    assert len(instancers[0].GetPrototypesRel().GetTargets()) == 1
    assert list(instancers[0].GetProtoIndicesAttr().Get()) == [0] * len(flow)
    curves = [UsdGeom.BasisCurves(p) for p in stage.Traverse() if p.IsA(UsdGeom.BasisCurves)]
    assert len(curves) == 1
    assert curves[0].GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert sum(curves[0].GetCurveVertexCountsAttr().Get()) == 2 * (skeleton.node_count - 1)


def test_inspect_stage_rejects_label_on_non_end(tmp_path):
    """Raise InputError when a label names a flow node, writing nothing."""
    skeleton, mesh = _make_geometric_skeleton(), _make_mesh()
    with pytest.raises(InputError, match="not an end node"):
        write_inspect_stage(tmp_path / "inspect.usda", mesh, skeleton, labels={"head": 1})
    assert list(tmp_path.iterdir()) == []


def test_add_skeleton_debug_prims_in_memory():
    """Add the inspection prims under a given parent of an in-memory stage."""
    stage = Usd.Stage.CreateInMemory()
    skeleton = _make_geometric_skeleton()
    add_skeleton_debug_prims(stage, "/World/Debug", skeleton)
    ends = [p.GetName() for p in stage.GetPrimAtPath("/World/Debug/Ends").GetChildren()]
    assert sorted(ends) == sorted(f"end_{n}" for n in skeleton.end_nodes)
    assert stage.GetPrimAtPath(Sdf.Path("/World/Debug/Tree")).IsA(UsdGeom.BasisCurves)
    with pytest.raises(InputError, match="absolute prim path"):
        add_skeleton_debug_prims(stage, "relative", skeleton)


# ---------------------------------------------------------------------------------------------- the asset


def _asset_rig(tmp_path, **kwargs):
    from rigwarp.mesh_io import load_mesh
    from tests.test_mesh_io import write_asset_obj

    path, corner_uv = write_asset_obj(tmp_path, **kwargs)
    mesh = load_mesh(path, exclude_groups=["helper-*"])
    return mesh, corner_uv, _make_rig(), _make_weights(len(mesh.vertices))


def test_write_usd_keeps_parts_quads_uvs_normals_and_textured_material(tmp_path):
    """Each OBJ group a skinned Mesh prim of quads with its corner UVs, normals and the part's weight rows;
    the material a UsdPreviewSurface whose UsdUVTexture reads st from the copied texture."""
    from pxr import UsdShade

    mesh, corner_uv, rig, weights = _asset_rig(tmp_path)
    out = tmp_path / "out" / "rigged.usda"
    out.parent.mkdir()
    write_usd(out, rig, mesh, weights=weights)
    stage = Usd.Stage.Open(str(out))
    root = stage.GetDefaultPrim()
    body, arm = (UsdGeom.Mesh(root.GetChild(n)) for n in ("body", "arm"))
    uvs = []
    for usd_mesh, part in zip((body, arm), mesh.parts, strict=True):
        assert list(usd_mesh.GetFaceVertexCountsAttr().Get()) == [4] * 6
        primvar = UsdGeom.PrimvarsAPI(usd_mesh).GetPrimvar("st")
        assert primvar.GetInterpolation() == UsdGeom.Tokens.faceVarying
        uvs.append(np.asarray(primvar.ComputeFlattened()))
        normals = np.asarray(usd_mesh.GetNormalsAttr().Get())
        assert len(normals) == len(usd_mesh.GetPointsAttr().Get())
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
        binding = UsdSkel.BindingAPI(usd_mesh)
        assert binding.GetSkeletonRel().GetTargets() == [root.GetChild("Skeleton").GetPath()]
        indices = np.asarray(binding.GetJointIndicesPrimvar().Get()).reshape(-1, INFLUENCE_COUNT)
        rows = np.unique(mesh.polygon_indices[np.concatenate([np.arange(4 * p, 4 * p + 4) for p in part.polygons])])
        np.testing.assert_array_equal(np.sort(indices, axis=1), np.sort(weights[0][rows], axis=1))
        material, _ = UsdShade.MaterialBindingAPI(usd_mesh.GetPrim()).ComputeBoundMaterial()
        assert material.GetPrim().GetName() == "skin"
    np.testing.assert_allclose(np.concatenate(uvs), corner_uv, atol=1e-6)
    texture = UsdShade.Shader(stage.GetPrimAtPath(material.GetPath().AppendChild("Texture_base_color")))
    file = texture.GetInput("file").Get()
    assert file.path == "./rigged_textures/skin.png"
    assert (out.parent / "rigged_textures" / "skin.png").read_bytes() == (tmp_path / "skin.png").read_bytes()
    reader = texture.GetInput("st").GetConnectedSources()[0][0].source
    assert UsdShade.Shader(reader.GetPrim()).GetInput("varname").Get() == "st"
    errors = _usd_validation_errors(stage)
    assert errors == [], errors


def _usd_validation_errors(stage):
    try:
        from pxr import UsdValidation
    except ImportError:
        return []
    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    return [e.GetMessage() for e in context.Validate(stage)]


def test_write_usd_missing_texture_warns_and_writes_untextured(tmp_path):
    with pytest.warns(UserWarning, match="skin.png is missing"):
        mesh, _, rig, weights = _asset_rig(tmp_path, texture=False)
    out = write_usd(tmp_path / "rigged.usda", rig, mesh, weights=weights)
    stage = Usd.Stage.Open(str(out))
    assert not stage.GetPrimAtPath(stage.GetDefaultPrim().GetPath().AppendPath("Materials/skin/Texture_base_color"))


def test_write_usd_unskinned_part_stays_static(tmp_path):
    import dataclasses

    mesh, _, rig, weights = _asset_rig(tmp_path)
    parts = (mesh.parts[0], dataclasses.replace(mesh.parts[1], skinned=False))
    out = write_usd(tmp_path / "rigged.usda", rig, dataclasses.replace(mesh, parts=parts), weights=weights)
    stage = Usd.Stage.Open(str(out))
    arm = stage.GetDefaultPrim().GetChild("arm")
    assert not arm.HasAPI(UsdSkel.BindingAPI) and stage.GetDefaultPrim().GetChild("body").HasAPI(UsdSkel.BindingAPI)


def test_cesium_man_usd_keeps_texture_and_uvs(shared_data, tmp_path):
    from pxr import UsdShade

    from rigwarp.mesh_io import load_mesh

    path = shared_data / "characters" / "khronos" / "CesiumMan.glb"
    if not path.is_file():
        pytest.skip("CesiumMan.glb not in the shared data")
    mesh = load_mesh(path)
    rig = _make_rig()
    out = write_usd(tmp_path / "cesium.usda", rig, mesh, weights=_make_weights(len(mesh.vertices)))
    stage = Usd.Stage.Open(str(out))
    usd_mesh = UsdGeom.Mesh(stage.GetDefaultPrim().GetChild("Mesh"))
    st = np.asarray(UsdGeom.PrimvarsAPI(usd_mesh).GetPrimvar("st").ComputeFlattened())  # indexed where values repeat
    np.testing.assert_allclose(st, mesh.uv_sets["st"].values, atol=1e-6)
    np.testing.assert_allclose(np.asarray(usd_mesh.GetNormalsAttr().Get()), mesh.normals.values, atol=1e-6)
    material, _ = UsdShade.MaterialBindingAPI(usd_mesh.GetPrim()).ComputeBoundMaterial()
    file = UsdShade.Shader(stage.GetPrimAtPath(material.GetPath().AppendChild("Texture_base_color"))).GetInput("file")
    written = (tmp_path / file.Get().path).read_bytes()
    assert written == mesh.materials[0].base_color_texture.read_bytes()
    assert _usd_validation_errors(stage) == []
