"""Tests of geodesic voxel binding skin weights and the Euclidean baselines."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from rigwarp.errors import InputError
from rigwarp.mesh_io import as_mesh
from rigwarp.skin import (
    SKINNING_METHOD,
    bone_segments,
    inverse_distance_weights,
    nearest_bone_weights,
    skin_weights,
)
from rigwarp.types import LogicSkeleton, Mesh, Rig, VoxelGrid

try:
    from rigwarp.voxelize import voxelize_mesh
except ImportError:  # the voxelizer is optional here; trimesh's stands in
    voxelize_mesh = None


def make_rig(positions, parents) -> Rig:
    """A rig with identity joint orientations at ``positions``; joints without children are End Sites."""
    positions = np.asarray(positions, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    count = len(parents)
    bind = np.tile(np.eye(4), (count, 1, 1))
    bind[:, :3, 3] = positions
    rest = bind.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            rest[j, :3, 3] = positions[j] - positions[p]
    names = [f"joint{j}" for j in range(count)]
    is_end_site = np.array([not np.any(parents == j) for j in range(count)])
    logic = LogicSkeleton(names, parents, rest, is_end_site)
    return Rig(names, parents, bind, rest, logic, None, {}, {})


def voxelize(mesh: Mesh, voxel_length: float) -> VoxelGrid:
    """Solid grid of ``mesh`` from the project's voxelizer, or trimesh's where it is absent."""
    if voxelize_mesh is not None:
        return voxelize_mesh(mesh, voxel_length=voxel_length, device="cpu")
    solid = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).voxelized(voxel_length).fill()
    return VoxelGrid(solid.matrix.astype(np.uint8), solid.transform[:3, 3] - 0.5 * voxel_length, voxel_length)


def capsule_along_z(length: float = 8.0, radius: float = 1.0, x: float = 0.0) -> trimesh.Trimesh:
    capsule = trimesh.creation.capsule(height=length, radius=radius, count=[16, 16])
    capsule.apply_translation([x, 0.0, 0.0])
    return capsule


@pytest.fixture(scope="module")
def chain_case():
    """A straight capsule along z (length 8 + caps, radius 1) with a two-bone chain along its axis."""
    capsule = capsule_along_z()
    mesh = as_mesh(capsule.vertices, capsule.faces)
    rig = make_rig([[0, 0, -4], [0, 0, 0], [0, 0, 4]], [-1, 0, 1])
    return rig, mesh, voxelize(mesh, 0.25)


@pytest.fixture(scope="module")
def u_case():
    """A "U": two parallel capsules 1.2 apart (about 5 voxels) joined by a bar at the bottom; one bone per arm."""
    left, right = capsule_along_z(x=-1.6), capsule_along_z(x=1.6)
    bridge = trimesh.creation.box(extents=[5.2, 2.0, 2.0])
    bridge.apply_translation([0.0, 0.0, -4.0])
    parts = trimesh.util.concatenate([left, right, bridge])
    mesh = as_mesh(parts.vertices, parts.faces)
    # joint0 (bar centre) drives bar->left and bar->right; joint1 drives the left arm, joint3 the right.
    rig = make_rig([[0, 0, -4], [-1.6, 0, -3], [-1.6, 0, 4], [1.6, 0, -3], [1.6, 0, 4]], [-1, 0, 1, 0, 3])
    left_upper = np.flatnonzero(mesh.vertices[: len(left.vertices), 2] > 0.0)
    return rig, mesh, voxelize(mesh, 0.25), left_upper


def joint_weight(indices: np.ndarray, weights: np.ndarray, joint: int) -> np.ndarray:
    """Weight of ``joint`` in each row (0 where absent)."""
    return np.where(indices == joint, weights, 0.0).sum(axis=1)


def check_rows(indices: np.ndarray, weights: np.ndarray, vertex_count: int, influences: int, joint_count: int):
    assert indices.shape == weights.shape == (vertex_count, influences)
    assert indices.dtype == np.int32 and weights.dtype == np.float32
    assert np.all(weights >= 0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-5)
    assert np.all(np.diff(weights, axis=1) <= 0), "rows must be sorted by weight, descending"
    assert np.all((indices >= 0) & (indices < joint_count))


def test_bone_segments_follow_parents():
    """Give one segment per parented joint, from the parent to the joint, driven by the parent."""
    rig = make_rig([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], [-1, 0, 1, 0])
    starts, ends, joint = bone_segments(rig)
    np.testing.assert_array_equal(joint, [0, 1, 0])
    np.testing.assert_array_equal(starts, rig.positions[[0, 1, 0]])
    np.testing.assert_array_equal(ends, rig.positions[[1, 2, 3]])


def test_skin_weights_are_valid_rows(chain_case, device):
    """Give non-negative, sorted rows summing to 1 with at most N non-zero entries."""
    rig, mesh, grid = chain_case
    for influences in (1, 2, 4):
        indices, weights = skin_weights(rig, mesh, grid, influences=influences, device=device)
        check_rows(indices, weights, len(mesh.vertices), influences, rig.joint_count)
    assert SKINNING_METHOD == "geodesic-voxel-binding"


def test_chain_far_end_follows_far_bone(chain_case, device):
    """Bind the far end of a capsule to the joint driving the far bone, the near end to the root."""
    rig, mesh, grid = chain_case
    indices, weights = skin_weights(rig, mesh, grid, device=device)
    z = mesh.vertices[:, 2]
    assert joint_weight(indices, weights, 1)[z > 3.0].min() > 0.9
    assert joint_weight(indices, weights, 0)[z < -3.0].min() > 0.9
    assert np.all(joint_weight(indices, weights, 2) == 0), "a leaf joint drives no bone"
    middle = np.abs(z) < 0.3
    assert np.all(np.abs(joint_weight(indices, weights, 0)[middle] - 0.5) < 0.2), "weights blend at the joint"


def test_u_shape_geodesic_ignores_bone_across_gap(u_case, device):
    """Keep the right arm's bone off the left arm, which Euclidean inverse distance does not."""
    rig, mesh, grid, left_upper = u_case
    indices, weights = skin_weights(rig, mesh, grid, device=device)
    geodesic = joint_weight(indices, weights, 3)[left_upper]
    euclidean = joint_weight(*inverse_distance_weights(rig, mesh), 3)[left_upper]
    assert geodesic.max() < 0.03
    assert euclidean.max() > 0.1 and euclidean.mean() > 5 * geodesic.mean()
    assert joint_weight(indices, weights, 1)[left_upper].min() > 0.9


def test_falloff_stiffens_binding(chain_case):
    """Make a narrower falloff concentrate weight on the strongest joint more than a wide one."""
    rig, mesh, grid = chain_case
    soft = skin_weights(rig, mesh, grid, falloff=0.1, device="cpu")[1][:, 0]
    stiff = skin_weights(rig, mesh, grid, falloff=0.005, device="cpu")[1][:, 0]
    assert np.all(stiff >= soft - 1e-6) and np.mean(stiff - soft) > 1e-3


def test_vertices_outside_grid_take_nearest_solid_voxel(chain_case):
    """Give a vertex beyond the grid the weights of the solid voxel nearest to it."""
    rig, _mesh, grid = chain_case
    top = grid.centers(np.array(grid.shape) - 1)[2]
    beyond = np.array([[0.0, 0.0, top + 20.0], [0.0, 0.0, top + 40.0], [0.0, 0.0, 4.9]])  # the last inside
    probe = Mesh(beyond, np.zeros((0, 3), np.int64))
    indices, weights = skin_weights(rig, probe, grid, device="cpu")
    np.testing.assert_array_equal(indices[0], indices[1])
    np.testing.assert_array_equal(weights[0], weights[1])
    assert indices[0, 0] == indices[2, 0] == 1
    assert weights[0, 0] > 0.9


def test_vertex_off_any_bone_solid_falls_back_to_nearest_bone(chain_case):
    """Bind a vertex whose solid piece holds no bone to its Euclidean-nearest bone, weight 1."""
    rig, _mesh, grid = chain_case
    occupancy = grid.occupancy.copy()
    assert not occupancy[:2, :2, :2].any(), "the grid's corner lies away from the capsule"
    occupancy[0, 0, 0] = 1  # a lone solid voxel, no bone inside
    cut = VoxelGrid(occupancy, grid.origin, grid.voxel_length)
    probe = Mesh(grid.centers(np.zeros((1, 3))), np.zeros((0, 3), np.int64))
    indices, weights = skin_weights(rig, probe, cut, device="cpu")
    expected = nearest_bone_weights(rig, probe)
    np.testing.assert_array_equal(indices, expected[0])
    np.testing.assert_array_equal(weights, expected[1])


def test_influences_parameter_is_respected(u_case):
    """Return exactly N columns, and N=1 gives one-hot rows."""
    rig, mesh, grid, _ = u_case
    for influences in (1, 3, 5):
        indices, weights = skin_weights(rig, mesh, grid, influences=influences, device="cpu")
        check_rows(indices, weights, len(mesh.vertices), influences, rig.joint_count)
        assert np.all(np.count_nonzero(weights, axis=1) <= influences)
        assert np.all([len(set(row)) == influences for row in indices[:50].tolist()]), "joints are distinct"
    np.testing.assert_array_equal(skin_weights(rig, mesh, grid, influences=1, device="cpu")[1], 1.0)


def test_skin_weights_are_deterministic(u_case, device):
    """Give bit-identical results on two runs."""
    rig, mesh, grid, _ = u_case
    first = skin_weights(rig, mesh, grid, device=device)
    second = skin_weights(rig, mesh, grid, device=device)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_bone_outside_solid_seeds_nearest_voxels(chain_case):
    """Seed a bone that lies wholly outside the solid at its nearest solid voxels (a lost finger)."""
    rig, mesh, grid = chain_case
    positions = np.concatenate([rig.positions, [[0.0, 0.0, 5.5], [0.0, 0.0, 7.0]]])  # beyond the tip
    finger = make_rig(positions, [-1, 0, 1, 2, 3])
    # A wide blend, so that a bone whose seed is a little farther than the parent's still shows.
    indices, weights = skin_weights(finger, mesh, grid, falloff=0.05, device="cpu")
    check_rows(indices, weights, len(mesh.vertices), 4, finger.joint_count)
    tip = mesh.vertices[:, 2] > 4.8
    finger_weight = joint_weight(indices, weights, 3)
    # Unseeded, the finger would reach no voxel and weigh 0 everywhere; seeded, it reaches the tip.
    assert finger_weight[tip].min() > 1e-3, "the finger's seed at the tip binds the tip"
    assert finger_weight[mesh.vertices[:, 2] < 0.0].max() < 0.2 * finger_weight[tip].min(), "nor far from it"


def test_baselines_behave(u_case):
    """Make nearest_bone_weights one-hot on the nearest bone and inverse distance weights valid rows."""
    rig, mesh, _, left_upper = u_case
    indices, weights = nearest_bone_weights(rig, mesh)
    check_rows(indices, weights, len(mesh.vertices), 4, rig.joint_count)
    np.testing.assert_array_equal(weights[:, 0], 1.0)
    np.testing.assert_array_equal(weights[:, 1:], 0.0)
    assert np.all(indices[left_upper, 0] == 1)
    idw_indices, idw_weights = inverse_distance_weights(rig, mesh, influences=3, power=1.0)
    check_rows(idw_indices, idw_weights, len(mesh.vertices), 3, rig.joint_count)
    np.testing.assert_array_equal(idw_indices[:, 0], indices[:, 0])


def test_empty_mesh_gives_empty_weights(chain_case):
    """Return (0, N) arrays for a mesh without vertices."""
    rig, _, grid = chain_case
    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    indices, weights = skin_weights(rig, empty, grid, device="cpu")
    assert indices.shape == weights.shape == (0, 4)


def test_device_occupancy_gives_the_same_weights(u_case, device):
    """Give the same weights from a device copy of the solid as from the grid's host occupancy."""
    import warp as wp

    rig, mesh, grid, _ = u_case
    occupancy = wp.array(grid.occupancy.astype(np.uint8), dtype=wp.uint8, device=device)
    placeholder = VoxelGrid(np.zeros_like(grid.occupancy), grid.origin, grid.voxel_length)  # not read
    from_device = skin_weights(rig, mesh, placeholder, occupancy_device=occupancy)
    from_host = skin_weights(rig, mesh, grid, device=device)
    np.testing.assert_array_equal(from_device[0], from_host[0])
    np.testing.assert_array_equal(from_device[1], from_host[1])


def test_skin_weights_rejects_a_mismatched_device_occupancy(chain_case):
    """Reject a device occupancy whose shape differs from the grid's."""
    import warp as wp

    rig, mesh, grid = chain_case
    wrong = wp.zeros((2, 2, 2), dtype=wp.uint8, device="cpu")
    with pytest.raises(InputError, match="occupancy_device"):
        skin_weights(rig, mesh, grid, occupancy_device=wrong, device="cpu")


def test_empty_grid_falls_back_to_nearest_bone(chain_case):
    """Bind every vertex rigidly to its nearest bone when the grid holds no solid voxel."""
    rig, mesh, grid = chain_case
    empty = VoxelGrid(np.zeros_like(grid.occupancy), grid.origin, grid.voxel_length)
    got = skin_weights(rig, mesh, empty, device="cpu")
    expected = nearest_bone_weights(rig, mesh)
    np.testing.assert_array_equal(got[0], expected[0])
    np.testing.assert_array_equal(got[1], expected[1])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"influences": 0}, "influences"), ({"falloff": 0.0}, "falloff"), ({"falloff": -0.1}, "falloff")],
)
def test_skin_weights_rejects_bad_options(chain_case, kwargs, match):
    """Raise InputError naming the bad option."""
    rig, mesh, grid = chain_case
    with pytest.raises(InputError, match=match):
        skin_weights(rig, mesh, grid, device="cpu", **kwargs)


def test_inverse_distance_rejects_bad_power(chain_case):
    """Raise InputError for a non-positive power."""
    rig, mesh, _ = chain_case
    with pytest.raises(InputError, match="power"):
        inverse_distance_weights(rig, mesh, power=0.0)


@pytest.mark.filterwarnings("ignore:.*boundary edges")  # the base mesh has holes (eyes, helpers)
def test_makehuman_binding_is_valid_and_fast(shared_data):
    """Bind the MakeHuman base mesh with a 35-joint rig at 1 % voxels into valid rows, in seconds."""
    from rigwarp.mesh_io import load_mesh

    folder = shared_data / "characters" / "makehuman"
    mesh = load_mesh(folder / "base.obj")
    skeleton = json.loads((folder / "default.mhskel").read_text())
    chain = ["root", "spine05", "spine03", "spine01", "neck01", "head",
             "upperleg01.L", "lowerleg01.L", "foot.L", "upperleg01.R", "lowerleg01.R", "foot.R",
             "upperarm01.L", "lowerarm01.L", "wrist.L", "upperarm01.R", "lowerarm01.R", "wrist.R"]  # fmt: skip

    # The skeleton's joints are means of OBJ vertices, numbered as in the file (before any welding).
    with open(folder / "base.obj") as obj:
        file_vertices = np.array([line.split()[1:4] for line in obj if line.startswith("v ")], dtype=np.float64)

    def joint_position(name: str) -> np.ndarray:
        return file_vertices[skeleton["joints"][name]].mean(axis=0)

    names, parents, positions = [], [], []
    for name in chain:
        parent = skeleton["bones"][name]["parent"]
        while parent is not None and parent not in names:
            parent = skeleton["bones"][parent]["parent"]
        names.append(name)
        parents.append(names.index(parent) if parent else -1)
        positions.append(joint_position(skeleton["bones"][name]["head"]))
    for name in ["head", "foot.L", "foot.R", "wrist.L", "wrist.R"]:
        names.append(name + "_end")
        parents.append(names.index(name))
        positions.append(joint_position(skeleton["bones"][name]["tail"]))
    rig = make_rig(positions, parents)
    grid = voxelize(mesh, 0.01 * mesh.extent)
    indices, weights = skin_weights(rig, mesh, grid, device="cpu")
    check_rows(indices, weights, len(mesh.vertices), 4, rig.joint_count)
    # The left hand's vertices (beyond the left wrist) follow the left wrist more than anything else.
    wrist = names.index("wrist.L")
    side = np.sign(rig.positions[wrist, 0] - rig.positions[0, 0])
    hand = side * (mesh.vertices[:, 0] - rig.positions[wrist, 0]) > 0.3
    assert np.mean(indices[hand, 0] == wrist) > 0.8


def test_pruned_spreading_keeps_nearest_bones_exact(u_case):
    """Give the same strongest joints, renormalised, with N=1 or 2 as with every bone spreading everywhere."""
    rig, mesh, grid, _ = u_case
    full_indices, full_weights = skin_weights(rig, mesh, grid, influences=3, device="cpu")  # 3 bones: no pruning
    for influences in (1, 2):
        indices, weights = skin_weights(rig, mesh, grid, influences=influences, device="cpu")
        np.testing.assert_array_equal(indices, full_indices[:, :influences])
        top = full_weights[:, :influences]
        np.testing.assert_allclose(weights, top / top.sum(axis=1, keepdims=True), rtol=1e-5)


def test_blend_weights_kernel_matches_the_formula_and_fills_rows_like_finish_rows():
    """exp(-(total - nearest) / width) normalised, holes filled with the lowest unused joints (weight 0)."""
    import warp as wp

    from rigwarp import skin as skin_module
    from rigwarp.kernels import skin as skin_kernels

    rng = np.random.default_rng(4)
    vertex_count, slots, bone_count, joint_count = 300, 4, 6, 9
    solid_ijk = rng.integers(0, 20, (50, 3)).astype(np.int32)
    vertex_voxel = rng.integers(0, 50, vertex_count).astype(np.int32)
    points = solid_ijk[vertex_voxel] + rng.uniform(-0.5, 1.5, (vertex_count, 3))
    reached_count = rng.integers(1, slots + 1, vertex_count)
    bones = np.full((vertex_count, slots), -1, np.int32)
    distances = np.full((vertex_count, slots), skin_kernels.DISTANCE_INFINITY, np.int32)
    for v in range(vertex_count):
        bones[v, : reached_count[v]] = rng.choice(bone_count, reached_count[v], replace=False)
        distances[v, : reached_count[v]] = np.sort(rng.integers(0, 20 * skin_kernels.DISTANCE_SCALE, reached_count[v]))
    bone_joint = np.array([1, 2, 4, 5, 7, 8], np.int32)
    width, cap = 3.0, 0.5 * np.sqrt(3.0)
    indices = wp.empty((vertex_count, slots), dtype=wp.int32, device="cpu")
    weights = wp.empty((vertex_count, slots), dtype=wp.float32, device="cpu")
    wp.launch(
        skin_kernels.blend_weights_kernel,
        dim=vertex_count,
        inputs=[
            wp.array(points, dtype=wp.vec3d, device="cpu"),
            wp.array(vertex_voxel, dtype=wp.int32, device="cpu"),
            wp.array(solid_ijk, dtype=wp.vec3i, device="cpu"),
            wp.array(bones, dtype=wp.int32, device="cpu"),
            wp.array(distances, dtype=wp.int32, device="cpu"),
            wp.array(bone_joint, dtype=wp.int32, device="cpu"),
            wp.float64(width),
            wp.float64(cap),
            joint_count,
        ],
        outputs=[indices, weights],
        device="cpu",
    )
    reached = bones >= 0
    offset = np.minimum(np.linalg.norm(points - (solid_ijk[vertex_voxel] + 0.5), axis=1), cap)
    total = np.where(reached, distances / skin_kernels.DISTANCE_SCALE + offset[:, None], 1.0)
    raw = np.where(reached, np.exp(-(total - total[:, :1]) / width), 0.0)
    expected_indices, expected_weights = skin_module._finish_rows(
        np.where(reached, bone_joint[np.maximum(bones, 0)], -1), raw / raw.sum(axis=1, keepdims=True), joint_count
    )
    np.testing.assert_array_equal(indices.numpy(), expected_indices)
    np.testing.assert_allclose(weights.numpy(), expected_weights, atol=1e-6)
    np.testing.assert_allclose(weights.numpy().sum(axis=1), 1.0, atol=1e-6)
    assert (np.diff(weights.numpy(), axis=1) <= 1e-7).all()


def test_owner_keys_match_the_one_influence_pair_relaxation(device):
    """Find every voxel's nearest bone and distance by packed keys exactly as the (voxel, bone) relaxation does."""
    import warp as wp

    from rigwarp.kernels import skin as skin_kernels
    from rigwarp.skin import _index_solid, _voxel_owners, _voxel_owners_by_pairs

    rng = np.random.default_rng(11)
    occupancy = (rng.random((14, 12, 10)) < 0.7).astype(np.uint8)
    voxel_index, solid_ijk = _index_solid(wp.array(occupancy, dtype=wp.uint8, device=device), device)
    solid_count, bone_count = len(solid_ijk), 5
    # Seeds on random voxels, several bones on some voxels, equal values for ties between bones.
    voxels = rng.choice(solid_count, size=12, replace=False)
    pairs = np.unique(voxels[:, None] * bone_count + rng.integers(0, bone_count, size=(12, 2))).astype(np.int32)
    values = (rng.integers(0, 3, size=len(pairs)) * 512).astype(np.int32)
    args = (pairs, values, solid_ijk, voxel_index, bone_count, solid_count * bone_count, device)
    owner, distance = _voxel_owners(*args)
    expected_owner, expected_distance = _voxel_owners_by_pairs(*args)
    np.testing.assert_array_equal(owner.numpy(), expected_owner.numpy())
    np.testing.assert_array_equal(distance.numpy(), expected_distance.numpy())
    # Pieces of solid without a seed stay unreached: owner 0, infinite distance.
    unreached = expected_distance.numpy() == skin_kernels.DISTANCE_INFINITY
    assert (owner.numpy()[unreached] == 0).all()


def test_solid_voxels_of_gathers_the_listed_grid_indices(device):
    """The seed voxels' grid indices are gathered on the device, equal to indexing the whole solid list."""
    import warp as wp

    from rigwarp.skin import _index_solid, _solid_voxels_of

    rng = np.random.default_rng(3)
    occupancy = (rng.random((9, 7, 5)) < 0.4).astype(np.uint8)
    _, solid_ijk = _index_solid(wp.array(occupancy, dtype=wp.uint8, device=device), device)
    listed = solid_ijk.numpy()
    np.testing.assert_array_equal(listed, np.argwhere(occupancy))  # ids in C order of the grid
    ids = rng.integers(0, len(listed), size=40)
    np.testing.assert_array_equal(_solid_voxels_of(ids, solid_ijk, device), listed[ids])
    assert _solid_voxels_of(np.zeros(0, np.int64), solid_ijk, device).shape == (0, 3)


@pytest.fixture(scope="module")
def touching_case():
    """Two parallel capsules that touch along their length (like thighs), one bone each off a common root."""
    left, right = capsule_along_z(x=-0.95), capsule_along_z(x=0.95)
    parts = trimesh.util.concatenate([left, right])
    mesh = as_mesh(parts.vertices, parts.faces)
    # joint0 (above, between them) drives the two short links; joint1 the left capsule, joint2 the right.
    rig = make_rig([[0, 0, 4.5], [-0.95, 0, 4], [0.95, 0, 4], [-0.95, 0, -4], [0.95, 0, -4]], [-1, 0, 0, 1, 2])
    return rig, mesh, voxelize(mesh, 0.25)


def test_part_limit_keeps_a_bone_out_of_a_touching_limb(touching_case):
    """Give the left capsule's outer half no weight of the right bone with the part limit, some without it."""
    rig, mesh, grid = touching_case
    # Below the top, where the root's part (which both bones may cross) lies.
    outer_left = (mesh.vertices[:, 0] < -1.0) & (mesh.vertices[:, 2] < 3.0)
    limited = skin_weights(rig, mesh, grid, smoothing=0.0, device="cpu")
    free = skin_weights(rig, mesh, grid, smoothing=0.0, part_limit=False, device="cpu")
    assert joint_weight(*limited, 2)[outer_left].max() == 0.0
    assert joint_weight(*free, 2)[outer_left].max() > 0.0
    smoothed = skin_weights(rig, mesh, grid, device="cpu")
    check_rows(*smoothed, len(mesh.vertices), 4, rig.joint_count)
    assert joint_weight(*smoothed, 2)[outer_left].max() == 0.0


def test_smoothing_blends_the_joint_between_two_bones(chain_case):
    """Widen the band where the chain's two bones share weight when smoothing over the surface."""
    rig, _, grid = chain_case
    vertices, faces = trimesh.remesh.subdivide_to_size(capsule_along_z().vertices, capsule_along_z().faces, 0.3)
    mesh = as_mesh(vertices, faces)  # the capsule's side has vertices only at its ends otherwise
    sharp = skin_weights(rig, mesh, grid, smoothing=0.0, device="cpu")
    smooth = skin_weights(rig, mesh, grid, smoothing=0.05, device="cpu")
    check_rows(*smooth, len(mesh.vertices), 4, rig.joint_count)

    def blended(rows):
        w = joint_weight(*rows, 0)
        return int(((w > 0.05) & (w < 0.95)).sum())

    assert blended(smooth) > blended(sharp)


def test_nested_dissection_smoothing_matches_minimum_degree(chain_case, monkeypatch):
    """Give the same smoothed weights with the large-mesh nested-dissection order as with SuperLU's own (MMD)."""
    import rigwarp.skin as skin

    rig, _, grid = chain_case
    capsule = capsule_along_z()
    vertices, faces = trimesh.remesh.subdivide_to_size(capsule.vertices, capsule.faces, 0.1)
    mesh = as_mesh(vertices, faces)
    assert len(mesh.vertices) > 8 * skin._DISSECTION_LEAF  # several levels of dissection
    order = skin._nested_dissection(mesh.vertices, skin._heat_system(mesh.vertices, mesh.faces, 1.0)[0])
    assert np.array_equal(np.sort(order), np.arange(len(mesh.vertices)))  # a permutation
    minimum_degree = skin_weights(rig, mesh, grid, smoothing=0.05, device="cpu")
    monkeypatch.setattr(skin, "_DISSECTION_VERTICES", 0)
    dissected = skin_weights(rig, mesh, grid, smoothing=0.05, device="cpu")
    assert np.array_equal(dissected[0], minimum_degree[0])
    np.testing.assert_allclose(dissected[1], minimum_degree[1], rtol=0, atol=1e-6)


def test_rigid_head_core_on_a_knob(device):
    """Bind a ball on a thin stalk wholly to the head joint, beyond a band at the neck."""
    torso = trimesh.creation.box(extents=[4.0, 2.0, 6.0])
    neck = trimesh.creation.cylinder(radius=0.5, height=2.0)
    neck.apply_translation([0, 0, 3.9])
    ball = trimesh.creation.icosphere(subdivisions=3, radius=2.0)
    ball.apply_translation([0, 0, 6.5])
    union = trimesh.boolean.union([torso, neck, ball]) if trimesh.boolean.engines_available else None
    parts = union if union is not None else trimesh.util.concatenate([torso, neck, ball])
    mesh = as_mesh(parts.vertices, parts.faces)
    # hips 0 -> chest 1 -> neck 2 -> head 3 -> head end 4; chest -> left 5 / right 6 hands (short stubs).
    rig = make_rig(
        [[0, 0, -2], [0, 0, 2], [0, 0, 3.2], [0, 0, 5.0], [0, 0, 8.0], [1.5, 0, 2.2], [-1.5, 0, 2.2]],
        [-1, 0, 1, 2, 3, 1, 1],
    )
    rig.limb_joints = {"head": 3, "left_hand": 5, "right_hand": 6}
    grid = voxelize(mesh, 0.2)
    indices, weights = skin_weights(rig, mesh, grid, device=device)
    check_rows(indices, weights, len(mesh.vertices), 4, rig.joint_count)
    top_of_ball = mesh.vertices[:, 2] > 5.5
    np.testing.assert_allclose(joint_weight(indices, weights, 3)[top_of_ball], 1.0, atol=1e-6)
    plain = skin_weights(rig, mesh, grid, rigid_head=False, device=device)
    assert joint_weight(*plain, 3)[top_of_ball].min() < joint_weight(indices, weights, 3)[top_of_ball].min()


def test_usd_skinning_method_is_authored(chain_case, tmp_path):
    """write_usd authors skel:skinningMethod = dualQuaternion when asked, nothing by default; bad names fail."""
    from pxr import Usd, UsdSkel

    from rigwarp.usdskel import write_usd

    rig, mesh, grid = chain_case
    weights = skin_weights(rig, mesh, grid, device="cpu")

    def method_of(path):
        stage = Usd.Stage.Open(str(path))
        meshes = [p for p in stage.Traverse() if p.HasAPI(UsdSkel.BindingAPI) and p.GetTypeName() == "Mesh"]
        assert len(meshes) == 1
        attribute = UsdSkel.BindingAPI(meshes[0]).GetSkinningMethodAttr()
        return attribute.Get() if attribute.HasAuthoredValue() else None

    path = write_usd(tmp_path / "dqs.usda", rig, mesh, weights=weights, skinning_method="dualQuaternion")
    assert method_of(path) == "dualQuaternion"
    assert method_of(write_usd(tmp_path / "lbs.usda", rig, mesh, weights=weights)) is None
    assert not list(tmp_path.glob(".*tmp*"))  # written once, through the temporary file
    with pytest.raises(InputError, match="skinning method"):
        write_usd(tmp_path / "bad.usda", rig, mesh, weights=weights, skinning_method="spline")
    assert not (tmp_path / "bad.usda").exists()
