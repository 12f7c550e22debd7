"""Tests for rigwarp.hands: the hand's fine tree, finger labels and placement, joints kept inside."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from rigwarp.hands import box_solid, finger_chains, hand_tree, place_fingers
from rigwarp.types import LogicSkeleton, Mesh

trimesh = pytest.importorskip("trimesh")

# A synthetic left hand along +x, palm in the x-z plane, wrist at the origin [cm]: finger
# (base, direction, length, radius); the thumb leaves the palm near the wrist, pointing sideways.
_FINGERS = {
    "thumb": ((2.0, 0.0, 4.2), (1.0, 0.0, 1.0), 5.0, 0.9),
    "index": ((8.0, 0.0, 3.0), (1.0, 0.0, 0.08), 6.5, 0.8),
    "middle": ((8.0, 0.0, 1.0), (1.0, 0.0, 0.0), 7.0, 0.8),
    "ring": ((8.0, 0.0, -1.0), (1.0, 0.0, -0.04), 6.5, 0.75),
    "pinky": ((8.0, 0.0, -3.0), (1.0, 0.0, -0.1), 5.0, 0.7),
}


def _capsule(start, direction, length, radius):
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    capsule = trimesh.creation.capsule(height=length, radius=radius, count=[12, 12])
    capsule.apply_translation((0.0, 0.0, length / 2))  # from z = 0 to z = length (caps beyond)
    align = trimesh.geometry.align_vectors((0.0, 0.0, 1.0), direction)
    capsule.apply_transform(align)
    capsule.apply_translation(start)
    return capsule


def _hand_mesh(fingers: dict | None = None, *, mitten: bool = False) -> Mesh:
    """Palm box + forearm stub + one capsule per finger (or one slab for the four, ``mitten``), overlapping shells."""
    parts = [
        trimesh.creation.box(extents=(9.0, 2.2, 8.6), transform=trimesh.transformations.translation_matrix((4.0, 0, 0)))
    ]
    parts.append(_capsule((-6.0, 0.0, 0.0), (1.0, 0.0, 0.0), 6.0, 1.8))
    for name, (base, direction, length, radius) in (fingers or _FINGERS).items():
        if mitten and name != "thumb":
            continue
        parts.append(_capsule(base, direction, length, radius))
    if mitten:
        parts.append(
            trimesh.creation.box(
                extents=(7.0, 1.8, 8.4), transform=trimesh.transformations.translation_matrix((11.0, 0, 0))
            )
        )
    mesh = trimesh.util.concatenate(parts)
    return Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), name="hand")


def _hand_skeleton(named: bool = True) -> tuple[LogicSkeleton, dict[str, list[int]]]:
    """A hand joint at the origin and four joints per finger along each capsule's axis (knuckle .. tip)."""
    names, parents, positions, chains = ["hand"], [-1], [np.zeros(3)], {}
    for f, (base, direction, length, _) in _FINGERS.items():
        direction = np.asarray(direction, float) / np.linalg.norm(direction)
        chains[f] = []
        for k, t in enumerate((0.0, 0.45, 0.75, 1.0)):
            names.append(f"{f}_0{k + 1}_l" if named else f"joint{len(names)}")
            parents.append(0 if k == 0 else len(names) - 2)
            positions.append(np.asarray(base) + t * length * direction)
            chains[f].append(len(names) - 1)
    positions = np.asarray(positions)
    parents = np.asarray(parents, dtype=np.int64)
    local = np.tile(np.eye(4), (len(names), 1, 1))
    local[:, :3, 3] = positions - np.where(parents[:, None] >= 0, positions[np.maximum(parents, 0)], 0.0)
    return LogicSkeleton(names, parents, local, np.zeros(len(names), bool), None, source="synthetic"), chains


def _fit_synthetic(mesh: Mesh, named: bool):
    logic, truth_chains = _hand_skeleton(named)
    rest = logic.world_rest_transforms()[:, :3, 3]
    wrist, end = np.zeros(3), rest[truth_chains["middle"][-1]]
    # Wrist radius 1.8 cm: 8 voxels per radius as fit_hands chooses (rigwarp.hands.HAND_VOXELS_PER_RADIUS).
    tree = hand_tree(mesh, wrist, end, 1.25 * 16.0, 1.8 / 8.0, 1.8, device="cpu")
    return logic, rest, truth_chains, tree, place_fingers(logic, rest, 0, finger_chains(logic, 0), wrist, tree)


@pytest.mark.parametrize("named", [True, False])
def test_synthetic_hand_finds_five_fingers_and_labels_the_thumb(named):
    """Find five finger branches of a box-and-capsules hand and put each chain, thumb included, on its own finger."""
    logic, rest, chains, tree, placed = _fit_synthetic(_hand_mesh(), named)
    assert tree is not None and len(tree.tips) == 5
    assert placed is not None
    for finger, joints in chains.items():
        tip = placed[joints[-1]]
        # Each tip within a finger radius of its own finger's tip (the tips are >= 2 cm apart).
        assert np.linalg.norm(tip - rest[joints[-1]]) < 1.0, finger
        # Every joint on the finger's axis: within its radius of the capsule's axis line.
        base, direction, _, radius = _FINGERS[finger]
        direction = np.asarray(direction) / np.linalg.norm(direction)
        for j in joints[1:]:
            offset = placed[j] - np.asarray(base)
            assert np.linalg.norm(offset - (offset @ direction) * direction) < radius, (finger, logic.joint_names[j])


def test_mitten_hand_is_not_separated():
    """Return None for a hand whose four fingers are one slab (fewer branches than fingers)."""
    *_, placed = _fit_synthetic(_hand_mesh(mitten=True), True)
    assert placed is None


def test_box_solid_fills_a_sub_box_like_the_whole_mesh():
    """Fill a sub-box of a box mesh with the parity of the whole mesh (crossings below the box counted)."""
    box = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    mesh = Mesh(np.asarray(box.vertices, float), np.asarray(box.faces, np.int64), name="box")
    grid = box_solid(mesh, np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 3.0]), 0.25, device="cpu")
    assert grid.occupancy.shape == (8, 8, 12)
    # Inside up to z = 2 (8 layers of 0.25), empty above.
    assert grid.occupancy[:, :, :8].all() and not grid.occupancy[:, :, 8:].any()


def test_shortest_arc_is_align_directions_for_one_pair():
    """The hand's orientation walk uses the closed form: scipy's single-pair answer within round-off,
    through parallel, perpendicular, nearly opposite (scipy's pick) and zero-length pairs."""
    from rigwarp.transforms import align_directions, shortest_arc

    rng = np.random.default_rng(17)
    pairs = [(rng.normal(size=3) * rng.uniform(0.01, 10.0), rng.normal(size=3)) for _ in range(200)]
    pairs += [(a, a + 1e-7 * rng.normal(size=3)) for a, _ in pairs[:50]]  # nearly parallel
    pairs += [(a, -a + s * rng.normal(size=3)) for (a, _), s in zip(pairs[:60], [0.3, 0.05, 1e-3] * 20, strict=True)]
    pairs += [(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])), (np.zeros(3), np.ones(3))]
    for target, source in pairs:
        rotation = shortest_arc(target, source)
        assert np.abs(rotation - align_directions(target, source)).max() < 1e-12
        assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    unit = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    assert np.allclose(shortest_arc(unit, np.array([0.0, 0.0, 2.0])) @ np.array([0.0, 0.0, 1.0]), unit, atol=1e-12)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_shared_character_fingers_inside_and_close(shared_data):
    """Fit the Superhero's own skeleton at rest: every finger joint inside the mesh, the thumbs right, errors small."""
    from benchmarks.bench_broad import _own_skeleton
    from benchmarks.bench_hands import FINE_JUDGE
    from benchmarks.bench_hands import finger_chains as true_chains
    from groundtruth.characters import load_quaternius
    from groundtruth.judging import end_body_parts, outside_solid, true_end_nodes
    from groundtruth.posing import generate_character_cases
    from rigwarp.fit import fit
    from rigwarp.pipeline import extract_skeleton
    from rigwarp.voxelize import voxelize_mesh

    character = load_quaternius(shared_data, as_shipped=True)
    case = generate_character_cases(character, {}, poses=["rest"])[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        geometric = extract_skeleton(case.mesh, device="cpu")
        fine = voxelize_mesh(case.mesh, voxel_size=FINE_JUDGE, device="cpu")
    logic, _, limb_joints = _own_skeleton(character)
    ends = true_end_nodes(end_body_parts(character, case.mesh, geometric), geometric, case.extremities)
    rig = fit(logic, geometric, limbs=ends, limb_joints=limb_joints, mesh=case.mesh)
    chains = true_chains(logic.joint_names)
    fingers = [j for c in chains.values() for j in c]
    assert rig.diagnostics["hands_fitted"] == 2
    assert not outside_solid(fine, rig.positions[fingers]).any()
    errors = np.linalg.norm(rig.positions[fingers] - case.joint_positions[fingers], axis=1) / case.height
    # Measured 0.72 % mean / 1.7 % max here (bench_hands, superhero/rest); carried rigidly 1.55 / 4.1 %.
    # Over the benchmark's poses but hands_on_hips the hand fit reaches 0.7 % mean: 1 % leaves room.
    assert errors.mean() < 0.01 and errors.max() < 0.025
    for side in ("left", "right"):
        thumb_tip = chains[side, "thumb"][-1]
        others = [chains[side, f][-1] for f in ("index", "middle", "ring", "pinky")]
        tip = rig.positions[thumb_tip]
        assert np.linalg.norm(tip - case.joint_positions[thumb_tip]) < min(
            np.linalg.norm(tip - case.joint_positions[o]) for o in others
        )


def test_rig_without_hands_carries_the_fingers(shared_data):
    """rig(hands=False) carries the fingers of the character's own skeleton; the default refits them."""
    from rigwarp.pipeline import rig

    mesh = shared_data / "characters" / "quaternius" / "Superhero_Male_FullBody.gltf"
    if not mesh.is_file():
        pytest.skip("shared Quaternius superhero missing")
    on, off = rig(mesh, mesh), rig(mesh, mesh, hands=False)  # its own skeleton, with fingers
    assert on.diagnostics["hands_fitted"] > 0
    assert off.diagnostics.get("hands_fitted", 0) == 0
    assert not np.allclose(on.positions, off.positions)
