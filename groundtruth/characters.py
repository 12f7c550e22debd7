"""Ground-truth rigged characters from ``../shared/data/characters`` (see its ``MANIFEST.md``).

Each loader returns a :class:`Character`: the closed body mesh, its true joint hierarchy and rest
positions, and its own skin weights, so benchmarks can pose it with linear blend skinning and compare
a fitted rig against known joints.

Conventions (those of :mod:`rigwarp.types`): Y up, joints ordered parents before children with the
root's parent ``-1``, transforms as numpy (4, 4) column-vector matrices. Every character faces +Z,
so its own left side is +X. Units are the file's: MakeHuman in decimetres, the glTF characters in
metres.

The data is third-party and never copied into the repository: every loader takes the data folder
(``../shared/data`` beside the checkout by default, or ``$RIGWARP_DATA``) and raises
:class:`FileNotFoundError` where the files are absent.
"""

from __future__ import annotations

import functools
import json
import os
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rigwarp.mesh_io import as_mesh
from rigwarp.types import Mesh

__all__ = [
    "ALL_CHARACTERS",
    "LIMB_TAGS",
    "MAJOR_JOINT_NAMES",
    "MAJOR_JOINT_TAGS",
    "MAKEHUMAN_TARGETS",
    "MESH2MOTION",
    "QUATERNIUS_MORE",
    "Character",
    "default_data_dir",
    "extremities",
    "limb_owner_joints",
    "load_cesiumman",
    "load_makehuman",
    "load_mesh2motion",
    "load_quaternius",
    "load_quaternius_more",
    "major_joint_table",
    "major_joints",
    "subtree",
]

MAKEHUMAN_TARGETS = (
    "caucasian-female-young",
    "caucasian-male-young",
    "african-female-young",
    "asian-male-young",
    "caucasian-male-old",
    "caucasian-female-child",
    "universal-male-young-maxmuscle-maxweight",
    "universal-female-young-minmuscle-minweight",
    "height-male-young-averagemuscle-averageweight-maxheight",
)
"""MakeHuman macro targets (``characters/makehuman/targets/``) that :func:`load_makehuman` can apply."""

MAJOR_JOINT_TAGS = (
    "hips",
    "spine",
    "chest",
    "neck",
    "head",
    *(f"{side}_{part}" for side in ("left", "right") for part in ("shoulder", "elbow", "wrist")),
    *(f"{side}_{part}" for side in ("left", "right") for part in ("upper_leg", "knee", "ankle")),
)
"""Tags of the joints every character names, mapped to its own joints by :func:`major_joints`."""

LIMB_TAGS = ("head", "left_hand", "right_hand", "left_foot", "right_foot")
"""Tags of the five extremities, as the limb picks use them."""


def major_joint_table(torso: Sequence[str], limbs: Sequence[str], pattern: str, sides: Sequence[str]) -> dict[str, str]:
    """Tag of :data:`MAJOR_JOINT_TAGS` -> joint name, for a naming that spells both sides' limb joints alike.

    Args:
        torso: The names of the hips, spine, chest, neck and head joints.
        limbs: The names, without their side, of the shoulder, elbow, wrist, upper leg, knee and ankle.
        pattern: A limb joint's name from ``{side}`` and ``{name}``, e.g. ``"{side}{name}"`` or ``"{name}.{side}"``.
        sides: How the naming spells left and right, e.g. ``("Left", "Right")`` or ``("L", "R")``.
    """
    table = dict(zip(("hips", "spine", "chest", "neck", "head"), torso, strict=True))
    for tag_side, side in zip(("left", "right"), sides, strict=True):
        for part, name in zip(("shoulder", "elbow", "wrist", "upper_leg", "knee", "ankle"), limbs, strict=True):
            table[f"{tag_side}_{part}"] = pattern.format(side=side, name=name)
    return table


@dataclass
class Character:
    """A rigged character in its rest (bind) pose.

    Attributes:
        name: Label of the character (``"makehuman"``, ``"makehuman-caucasian-female-young"``...).
        mesh: The closed body mesh, Y up, in the file's units ("mesh units").
        joint_names: Joint names as the file spells them, length J, parents before children.
        parents: Parent index of each joint, shape (J,), int64; the root's is -1.
        joint_positions [mesh units]: World rest position of each joint (a bone's head), shape (J, 3).
        bind_transforms [mesh units]: World rest transform of each joint, shape (J, 4, 4), column-vector
            convention. From the glTF skins these are the true joint frames; MakeHuman's rig gives only
            head and tail points, so its frames carry the translation and an identity rotation (enough
            for linear blend skinning, which only needs the bind and posed frames to agree).
        skin_indices: Joint index of each influence of each vertex of ``mesh``, shape (V, N), int64.
        skin_weights: Weight of each influence, shape (V, N), float64, >= 0, each row summing to 1
            (unused influence slots hold index 0 and weight 0).
        height [mesh units]: Vertical (Y) extent of ``mesh``.
        tail_positions [mesh units]: World rest position of each bone's tail, shape (J, 3), where the
            rig defines tails (MakeHuman), else ``None``.
        full_mesh: Every primitive of the file merged (eyes, eyebrows...), where it has more than the
            body, else ``None``.
    """

    name: str
    mesh: Mesh
    joint_names: list[str]
    parents: np.ndarray
    joint_positions: np.ndarray
    bind_transforms: np.ndarray
    skin_indices: np.ndarray
    skin_weights: np.ndarray
    height: float
    tail_positions: np.ndarray | None = None
    full_mesh: Mesh | None = None

    @property
    def joint_count(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        return self.joint_names.index(name)

    def dense_weights(self) -> np.ndarray:
        """Skin weights as a dense matrix, shape (V, J), float64, rows summing to 1."""
        dense = np.zeros((len(self.mesh.vertices), self.joint_count))
        rows = np.repeat(np.arange(len(self.skin_indices)), self.skin_indices.shape[1])
        np.add.at(dense, (rows, self.skin_indices.reshape(-1)), self.skin_weights.reshape(-1))
        return dense


def default_data_dir() -> Path:
    """The shared data folder: ``$RIGWARP_DATA`` where set, else ``../shared/data`` beside the checkout."""
    override = os.environ.get("RIGWARP_DATA")
    if override:
        return Path(override)
    return Path(__file__).resolve().parents[2] / "shared" / "data"


# --------------------------------------------------------------------------------------------------
# MakeHuman (OBJ base mesh + MPFB2 CMU rig)
# --------------------------------------------------------------------------------------------------


def load_makehuman(
    data_dir: str | os.PathLike | None = None,
    *,
    target: str | None = None,
    targets: Sequence[tuple[str, float]] | None = None,
    name: str | None = None,
) -> Character:
    """Load the MakeHuman base mesh (group ``body``) with the 31-bone CMU rig of MPFB2.

    The OBJ is parsed directly: vertex indexing is the file's own (welded, shared by every group);
    the body's vertices are the file's first 13,380, so its faces index them unchanged. Quads are
    split along their 0-2 diagonal. Joint heads and tails follow the rig's strategy: ``CUBE`` is the
    centre of the named ``joint-*`` cube group's vertices, ``MEAN`` the mean of ``vertex_indices``.

    Args:
        data_dir: The shared data folder; ``None`` uses :func:`default_data_dir`.
        target: ``None`` for the base mesh, or one of :data:`MAKEHUMAN_TARGETS`, applied at weight 1
            to every vertex (joint cubes included) before the joints are computed.
        targets: Several targets as ``(name, weight)``, summed in order on top of ``target`` (an
            ethnic/age target with a ``universal-*`` weight/muscle target, the height target at 0.5).
        name: The character's name (default ``makehuman-<target>`` or ``makehuman``).

    Returns:
        The character in decimetres, A pose, facing +Z.

    Raises:
        FileNotFoundError: If the MakeHuman files are absent.
        ValueError: If ``target`` is unknown.
    """
    folder = _character_dir(data_dir) / "makehuman"
    applied = ([] if target is None else [(target, 1.0)]) + list(targets or [])
    for t, _ in applied:
        if t not in MAKEHUMAN_TARGETS:
            raise ValueError(f"unknown MakeHuman target {t!r}; use one of {', '.join(MAKEHUMAN_TARGETS)}")
    obj_path = _require(folder / "base.obj")
    rig_path = _require(folder / "rigs" / "rig.cmu_mb.json")
    weights_path = _require(folder / "rigs" / "weights.cmu_mb.json")
    vertices, groups = _read_obj_groups(obj_path)
    for t, weight in applied:
        offsets = np.loadtxt(_require(folder / "targets" / f"{t}.target"), comments="#", ndmin=2)
        vertices[offsets[:, 0].astype(np.int64)] += weight * offsets[:, 1:4]
    if name is None:
        name = "makehuman" if target is None else f"makehuman-{target}"

    body_faces = groups["body"]
    body_vertex_count = int(body_faces.max()) + 1
    if len(np.unique(body_faces)) != body_vertex_count:
        raise ValueError(f"{obj_path}: group 'body' does not use a leading block of the vertices")
    mesh = as_mesh(
        vertices[:body_vertex_count],
        body_faces,
        name=name,
        meters_per_unit=0.1,
        source=obj_path,
    )

    rig = json.loads(rig_path.read_text())
    joint_names = _parents_first(rig)
    parents = np.array([joint_names.index(rig[n]["parent"]) if rig[n]["parent"] else -1 for n in joint_names])

    def locate(end: dict) -> np.ndarray:
        if end["strategy"] == "CUBE":
            cube = groups[end["cube_name"]]
            return vertices[np.unique(cube)].mean(axis=0)
        if end["strategy"] == "MEAN":
            return vertices[np.asarray(end["vertex_indices"], dtype=np.int64)].mean(axis=0)
        raise ValueError(f"{rig_path}: unknown joint strategy {end['strategy']!r}")

    heads = np.array([locate(rig[n]["head"]) for n in joint_names])
    tails = np.array([locate(rig[n]["tail"]) for n in joint_names])
    bind = np.tile(np.eye(4), (len(joint_names), 1, 1))
    bind[:, :3, 3] = heads

    weights_by_bone = json.loads(weights_path.read_text())["weights"]
    skin_indices, skin_weights = _sparse_weights(
        [
            (joint_names.index(bone), np.asarray(pairs, dtype=np.float64))
            for bone, pairs in weights_by_bone.items()
            if bone in joint_names and len(pairs)
        ],
        body_vertex_count,
    )
    return Character(
        name=name,
        mesh=mesh,
        joint_names=joint_names,
        parents=parents,
        joint_positions=heads,
        bind_transforms=bind,
        skin_indices=skin_indices,
        skin_weights=skin_weights,
        height=_height(mesh),
        tail_positions=tails,
    )


def _read_obj_groups(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """All ``v`` lines (V, 3) float64 and each ``g`` group's faces as triangles (0-based, int64)."""
    vertex_lines: list[str] = []
    faces_by_group: dict[str, list[list[int]]] = {}
    current = faces_by_group.setdefault("default", [])
    with open(path) as handle:
        for line in handle:
            if line.startswith("v "):
                vertex_lines.append(line[2:])
            elif line.startswith("g "):
                current = faces_by_group.setdefault(line.split(maxsplit=1)[1].strip(), [])
            elif line.startswith("f "):
                corners = [int(token.split("/", 1)[0]) for token in line.split()[1:]]
                # Negative OBJ indices count back from the latest vertex.
                corners = [c - 1 if c > 0 else len(vertex_lines) + c for c in corners]
                current.extend([corners[0], corners[i], corners[i + 1]] for i in range(1, len(corners) - 1))
    vertices = np.loadtxt(vertex_lines, dtype=np.float64, ndmin=2)[:, :3]
    groups = {name: np.asarray(faces, dtype=np.int64).reshape(-1, 3) for name, faces in faces_by_group.items() if faces}
    return vertices, groups


def _parents_first(rig: dict) -> list[str]:
    """Bone names in depth-first order from the root, children in the file's order."""
    children: dict[str, list[str]] = {}
    for name, bone in rig.items():
        children.setdefault(bone["parent"], []).append(name)
    roots = children.get("", [])
    if len(roots) != 1:
        raise ValueError(f"the rig must have exactly one root bone, found {roots}")
    order, stack = [], [roots[0]]
    while stack:
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(children.get(name, [])))
    if len(order) != len(rig):
        raise ValueError("the rig's parent links do not form one tree")
    return order


# --------------------------------------------------------------------------------------------------
# glTF characters (Quaternius, CesiumMan)
# --------------------------------------------------------------------------------------------------


def load_quaternius(data_dir: str | os.PathLike | None = None, *, as_shipped: bool = False) -> Character:
    """Load Quaternius' "Superhero Male" (65-joint UE-style rig, T pose, metres).

    ``mesh`` is the body primitive only (12,566 triangles); ``full_mesh`` adds the eyes and eyebrows.
    With ``as_shipped`` ``mesh`` is every skinned primitive merged (body, eyes and eyebrows, all on the
    one skin: 14,318 triangles) as a user loading the file gets it, named ``superhero``.
    The skin's rest pose is its bind pose (every joint's world transform times its inverse bind
    matrix is the identity), so the vertices are used as stored.

    Raises:
        FileNotFoundError: If the glTF or its ``.bin`` is absent.
    """
    path = _require(_character_dir(data_dir) / "quaternius" / "Superhero_Male_FullBody.gltf")
    if as_shipped:
        return _load_gltf_character(path, name="superhero", body_mesh=None, skinned_parts=True)
    return _load_gltf_character(path, name="quaternius", body_mesh="Sphere.005_Retopology.004")


QUATERNIUS_MORE = {
    "ual2-mannequin-f": "quaternius_UAL2_Mannequin_F.glb",
    "spacesuit": "quaternius_UMM_Spacesuit.gltf",
    "witch": "quaternius_UMW_Witch.gltf",
    "zombie-chubby": "quaternius_Zombie_Chubby.gltf",
}
"""Characters of ``characters/quaternius/more/``: label -> file."""

MESH2MOTION = {
    "m2m-mannequin-male": "m2m_quaternius_mannequin_male.glb",
    "m2m-kenney-zombie": "m2m_kenney_zombie.glb",
}
"""Characters of ``characters/mesh2motion/``: label -> file."""

# The modular packs' IK rig: feet and knee pole targets hang off the root, not the legs.
_MODULAR_FEET = {"Foot.L": "LowerLeg.L", "Foot.R": "LowerLeg.R"}
_MODULAR_POLES = ("PT.L", "PT.R", "PoleTarget.L", "PoleTarget.R")


def load_quaternius_more(label: str, data_dir: str | os.PathLike | None = None) -> Character:
    """Load one character of ``characters/quaternius/more/`` as it ships (T pose, Y up, metres).

    ``mesh`` merges every primitive skinned to the file's one skin, as a user loading the file gets
    it: the UAL2 mannequin's two primitives; the Spacesuit's body, feet, head (helmet) and legs
    meshes; the Witch's body, feet, head (with the hat and hair) and legs meshes; the zombie's body,
    face and tongue. These files hold no unskinned props. The modular packs (Spacesuit, Witch,
    zombie) store an animation frame in their nodes: the bind pose comes from the inverse bind
    matrices. Their feet are IK joints under the root: they are moved under the shins (where a
    forward-kinematics skeleton has them) and the weightless knee pole targets are dropped. The
    zombie has no wrist joint (its fingers hang off the forearm): a joint ``Wrist.L``/``Wrist.R`` is
    added under the forearm at the mean of the finger roots (thumb excluded), carrying the fingers
    and no weight of its own.

    Args:
        label: A key of :data:`QUATERNIUS_MORE`.
        data_dir: The shared data folder.

    Raises:
        FileNotFoundError: If the file is absent.
        ValueError: If ``label`` is unknown.
    """
    path = _labelled_file(QUATERNIUS_MORE, label, data_dir, "quaternius", "more")
    character = _load_gltf_character(path, name=label, body_mesh=None, skinned_parts=True)
    if label == "ual2-mannequin-f":
        return character
    character = _restructured(character, reparent=_MODULAR_FEET, drop=_MODULAR_POLES)
    if label == "zombie-chubby":
        for s in ("L", "R"):
            roots = [f"{f}1.{s}" for f in ("Index", "Middle", "Pinky")]
            position = np.mean([character.joint_positions[character.index(r)] for r in roots], axis=0)
            character = _restructured(
                character,
                add=(f"Wrist.{s}", f"LowerArm.{s}", position),
                reparent=dict.fromkeys([f"{f}1.{s}" for f in ("Index", "Middle", "Pinky", "Thumb")], f"Wrist.{s}"),
            )
    return character


def load_mesh2motion(label: str, data_dir: str | os.PathLike | None = None) -> Character:
    """Load one character of ``characters/mesh2motion/`` as it ships (one skinned mesh each, T pose, metres).

    Args:
        label: A key of :data:`MESH2MOTION`.
        data_dir: The shared data folder.

    Raises:
        FileNotFoundError: If the file is absent.
        ValueError: If ``label`` is unknown.
    """
    path = _labelled_file(MESH2MOTION, label, data_dir, "mesh2motion")
    return _load_gltf_character(path, name=label, body_mesh=None, skinned_parts=True)


def load_cesiumman(data_dir: str | os.PathLike | None = None) -> Character:
    """Load Khronos' CesiumMan (19 joints, 5 leaves, metres).

    The file is Z up; its root node's matrix (with the armature's) turns it Y up, and both the mesh
    and the joints are returned in that Y-up world frame.

    Raises:
        FileNotFoundError: If the ``.glb`` is absent.
    """
    path = _require(_character_dir(data_dir) / "khronos" / "CesiumMan.glb")
    return _load_gltf_character(path, name="cesiumman", body_mesh=None)


_GLTF_COMPONENT_TYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_GLTF_COMPONENT_COUNTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def _load_gltf_character(
    path: Path, *, name: str, body_mesh: str | None, skinned_parts: bool = False, reparent: dict | None = None
) -> Character:
    """Body mesh, skin joints and weights of a glTF file with one skin, placed in the world rest pose.

    A skinned vertex is placed by ``sum_j w_j * world_j @ inverse_bind_j @ v``; in the rest pose every
    ``world_j @ inverse_bind_j`` is the same matrix (checked), which places the whole mesh.
    Vertices that share a position (UV seams) are welded so the body is closed by index.

    ``skinned_parts``: merge every primitive of every node skinned to the skin into ``mesh`` (the file
    as a user loads it: head, body, legs, feet, hat... as one mesh, welded where positions coincide);
    primitives of nodes without the skin (props) are left out. ``reparent``: joint name -> new parent
    name, for IK-style joints hanging off the root (see :func:`load_quaternius_more`).
    """
    gltf, buffers = _read_gltf(path)
    skins = gltf.get("skins", [])
    if len(skins) != 1:
        raise ValueError(f"{path}: expected one skin, found {len(skins)}")
    skin = skins[0]
    world, node_parent = _node_world_transforms(gltf)
    joint_nodes = list(skin["joints"])
    joint_names = [gltf["nodes"][n].get("name", f"joint{n}") for n in joint_nodes]
    parents = np.array(
        [joint_nodes.index(node_parent[n]) if node_parent.get(n) in joint_nodes else -1 for n in joint_nodes]
    )
    if (parents >= np.arange(len(parents))).any():
        raise ValueError(f"{path}: the skin's joints are not ordered parents before children")
    bind = np.array([world[n] for n in joint_nodes])
    inverse_bind = _accessor(gltf, buffers, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    placements = bind @ inverse_bind
    placement = placements[0].astype(np.float64)
    if np.abs(placements - placements[0]).max() > 1e-4:
        # The nodes hold another pose than the bind pose (Quaternius' modular packs store a frame of
        # an animation): the bind pose is the inverse of each inverse bind matrix, placed in the world
        # as the first joint is (its node and bind transforms agree).
        bind = placement @ np.linalg.inv(inverse_bind)

    parts = []
    for node in gltf["nodes"]:
        if "mesh" not in node:
            continue
        mesh_spec = gltf["meshes"][node["mesh"]]
        for primitive in mesh_spec["primitives"]:
            if primitive.get("mode", 4) != 4:
                continue
            attributes = primitive["attributes"]
            positions = _accessor(gltf, buffers, attributes["POSITION"]).astype(np.float64)
            if "skin" in node:
                positions = positions @ placement[:3, :3].T + placement[:3, 3]
            else:
                node_index = gltf["nodes"].index(node)
                positions = positions @ world[node_index][:3, :3].T + world[node_index][:3, 3]
            faces = _accessor(gltf, buffers, primitive["indices"]).astype(np.int64).reshape(-1, 3)
            joints = _accessor(gltf, buffers, attributes["JOINTS_0"]).astype(np.int64)
            weights = _accessor(gltf, buffers, attributes["WEIGHTS_0"])
            weights = _normalized_accessor(weights, gltf["accessors"][attributes["WEIGHTS_0"]])
            parts.append((mesh_spec.get("name", ""), positions, faces, joints, weights, "skin" in node))
    if not parts:
        raise ValueError(f"{path}: no triangle primitive found")
    if skinned_parts:
        body = [p for p in parts if p[5]]
        offsets = np.cumsum([0] + [len(p[1]) for p in body[:-1]])
        merged = (
            "skinned",
            np.concatenate([p[1] for p in body]),
            np.concatenate([p[2] + o for p, o in zip(body, offsets, strict=True)]),
            np.concatenate([p[3] for p in body]),
            np.concatenate([p[4] for p in body]),
            True,
        )
        body = [merged]
    else:
        body = [p for p in parts if body_mesh is None or p[0] == body_mesh]
    if len(body) != 1:
        raise ValueError(f"{path}: expected one body primitive named {body_mesh!r}, found {len(body)}")
    _, positions, faces, joints, weights, _ = body[0]
    positions, faces, first_of = _weld(positions, faces)
    skin_weights = weights[first_of].astype(np.float64)
    skin_weights /= skin_weights.sum(axis=1, keepdims=True)
    skin_indices = np.where(skin_weights > 0, joints[first_of], 0)
    mesh = as_mesh(positions, faces, name=name, meters_per_unit=1.0, source=path)

    full_mesh = None
    if len(parts) > 1:
        offsets = np.cumsum([0] + [len(p[1]) for p in parts[:-1]])
        full_mesh = as_mesh(
            np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] + o for p, o in zip(parts, offsets, strict=True)]),
            name=f"{name}-full",
            meters_per_unit=1.0,
            source=path,
        )
    character = Character(
        name=name,
        mesh=mesh,
        joint_names=joint_names,
        parents=parents,
        joint_positions=bind[:, :3, 3].copy(),
        bind_transforms=bind,
        skin_indices=skin_indices,
        skin_weights=skin_weights,
        height=_height(mesh),
        full_mesh=None if skinned_parts else full_mesh,
    )
    return _restructured(character, reparent=reparent) if reparent else character


def _restructured(
    character: Character,
    *,
    reparent: dict[str, str] | None = None,
    drop: Sequence[str] = (),
    add: tuple[str, str, np.ndarray] | None = None,
) -> Character:
    """The character with joints moved, dropped or added, reordered parents before children.

    Args:
        reparent: Joint name -> new parent name (absent names are ignored).
        drop: Names of weightless leaf joints to remove (absent names are ignored).
        add: ``(name, parent name, rest position (3,))`` of a new weightless joint (frame: identity
            rotation at that position).

    Joints keep their rest positions and frames; skin indices follow the new order.

    Raises:
        ValueError: If a dropped joint carries weight or has children, or the result is not one tree.
    """
    names = list(character.joint_names)
    parents = list(int(p) for p in character.parents)
    positions = list(character.joint_positions)
    frames = list(character.bind_transforms)
    tails = None if character.tail_positions is None else list(character.tail_positions)
    if add is not None:
        new_name, parent_name, position = add
        names.append(new_name)
        parents.append(names.index(parent_name))
        positions.append(np.asarray(position, dtype=np.float64))
        frame = np.eye(4)
        frame[:3, 3] = position
        frames.append(frame)
        if tails is not None:
            tails.append(np.asarray(position, dtype=np.float64))
    for child, parent in (reparent or {}).items():
        if child in names and parent in names:
            parents[names.index(child)] = names.index(parent)
    weighted = np.zeros(len(names), dtype=bool)
    weighted[np.unique(character.skin_indices[character.skin_weights > 0])] = True
    keep = np.ones(len(names), dtype=bool)
    for name in drop:
        if name in names:
            j = names.index(name)
            if weighted[j] or j in parents:
                raise ValueError(f"{character.name}: joint {name} carries weight or children; it cannot be dropped")
            keep[j] = False
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        if keep[j]:
            children.setdefault(p, []).append(j)
    order, stack = [], list(reversed(children.get(-1, [])))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children.get(j, [])))
    if len(order) != int(keep.sum()):
        raise ValueError(f"{character.name}: the restructured joints do not form one tree")
    rank = np.full(len(names), -1, dtype=np.int64)
    rank[order] = np.arange(len(order))
    return Character(
        name=character.name,
        mesh=character.mesh,
        joint_names=[names[j] for j in order],
        parents=np.array([rank[parents[j]] if parents[j] >= 0 else -1 for j in order], dtype=np.int64),
        joint_positions=np.array([positions[j] for j in order]),
        bind_transforms=np.array([frames[j] for j in order]),
        skin_indices=rank[character.skin_indices],
        skin_weights=character.skin_weights,
        height=character.height,
        tail_positions=None if tails is None else np.array([tails[j] for j in order]),
        full_mesh=character.full_mesh,
    )


def _read_gltf(path: Path) -> tuple[dict, list[bytes]]:
    """The glTF JSON and its binary buffers, from a ``.gltf`` (+ external ``.bin``) or a ``.glb``."""
    if path.suffix.lower() == ".glb":
        data = path.read_bytes()
        magic, _version, length = struct.unpack_from("<4sII", data, 0)
        if magic != b"glTF" or length > len(data):
            raise ValueError(f"{path}: not a binary glTF file")
        chunks, offset = {}, 12
        while offset + 8 <= length:
            chunk_length, chunk_type = struct.unpack_from("<I4s", data, offset)
            chunks.setdefault(chunk_type, data[offset + 8 : offset + 8 + chunk_length])
            offset += 8 + chunk_length
        gltf = json.loads(chunks[b"JSON"])
        buffers = [chunks.get(b"BIN\x00", b"")]
        for extra in gltf.get("buffers", [])[1:]:
            buffers.append(_buffer_bytes(path, extra["uri"]))
        return gltf, buffers
    gltf = json.loads(path.read_text())
    buffers = [_buffer_bytes(path, spec["uri"]) for spec in gltf.get("buffers", [])]
    return gltf, buffers


def _buffer_bytes(path: Path, uri: str) -> bytes:
    """A buffer's bytes: an embedded ``data:...;base64,`` URI (Quaternius' modular packs) or a file beside ``path``."""
    if uri.startswith("data:"):
        import base64

        header, _, payload = uri.partition(",")
        if not header.endswith(";base64"):
            raise ValueError(f"{path}: only base64 data URIs are supported, got {header[:40]!r}")
        return base64.b64decode(payload)
    return _require(path.parent / uri).read_bytes()


def _accessor(gltf: dict, buffers: list[bytes], index: int) -> np.ndarray:
    """An accessor's elements, shape (count, components), in the stored dtype (sparse accessors unsupported)."""
    spec = gltf["accessors"][index]
    if "sparse" in spec or "bufferView" not in spec:
        raise ValueError(f"accessor {index}: sparse or view-less accessors are not supported")
    view = gltf["bufferViews"][spec["bufferView"]]
    dtype = np.dtype(_GLTF_COMPONENT_TYPES[spec["componentType"]]).newbyteorder("<")
    components = _GLTF_COMPONENT_COUNTS[spec["type"]]
    element_size = dtype.itemsize * components
    stride = view.get("byteStride") or element_size
    start = view.get("byteOffset", 0) + spec.get("byteOffset", 0)
    count = spec["count"]
    raw = np.frombuffer(
        buffers[view["buffer"]], dtype=np.uint8, count=stride * (count - 1) + element_size, offset=start
    )
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, element_size), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, components)


def _normalized_accessor(values: np.ndarray, spec: dict) -> np.ndarray:
    """Float values of an accessor, mapping normalised integer components to [0, 1]."""
    if np.issubdtype(values.dtype, np.integer) and spec.get("normalized", False):
        return values.astype(np.float64) / np.iinfo(values.dtype).max
    return values.astype(np.float64)


def _node_local_transform(node: dict) -> np.ndarray:
    """A node's local transform (4, 4), column vectors, from ``matrix`` or TRS."""
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # glTF stores column-major
    local = np.eye(4)
    local[:3, :3] = Rotation.from_quat(node.get("rotation", [0, 0, 0, 1])).as_matrix() * np.asarray(
        node.get("scale", [1, 1, 1]), dtype=np.float64
    )
    local[:3, 3] = node.get("translation", [0, 0, 0])
    return local


def _node_world_transforms(gltf: dict) -> tuple[list[np.ndarray], dict[int, int]]:
    """World rest transform of every node, and each child's parent node."""
    nodes = gltf["nodes"]
    parent = {child: i for i, node in enumerate(nodes) for child in node.get("children", [])}
    world: list[np.ndarray | None] = [None] * len(nodes)
    for start in range(len(nodes)):
        chain = [start]
        while chain[-1] in parent and world[chain[-1]] is None:
            chain.append(parent[chain[-1]])
        for n in reversed(chain):
            if world[n] is None:
                above = world[parent[n]] if n in parent else np.eye(4)
                world[n] = above @ _node_local_transform(nodes[n])
    return world, parent


def _weld(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge vertices at identical positions; returns vertices, remapped faces, and each kept vertex's first source."""
    unique, first_of, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    # Keep the file's vertex order (by first occurrence) rather than np.unique's sorted order.
    order = np.argsort(first_of, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces], first_of[order]


# --------------------------------------------------------------------------------------------------
# Every rigged human of the shared data
# --------------------------------------------------------------------------------------------------


def _load_makehuman_as(data_dir: str | os.PathLike | None, *, target: str, name: str) -> Character:
    return load_makehuman(data_dir, target=target, name=name)


ALL_CHARACTERS: dict[str, Callable[[str | os.PathLike | None], Character]] = {
    "makehuman": lambda d: load_makehuman(d),
    **{
        f"makehuman-{short}": functools.partial(_load_makehuman_as, target=target, name=f"makehuman-{short}")
        for short, target in (
            ("female", "caucasian-female-young"),
            ("male", "caucasian-male-young"),
            ("african-female", "african-female-young"),
            ("asian-male", "asian-male-young"),
            ("old-male", "caucasian-male-old"),
            ("child", "caucasian-female-child"),
        )
    },
    "makehuman-male-heavy": lambda d: load_makehuman(
        d,
        target="caucasian-male-young",
        targets=[("universal-male-young-maxmuscle-maxweight", 1.0)],
        name="makehuman-male-heavy",
    ),
    "makehuman-female-thin": lambda d: load_makehuman(
        d,
        target="african-female-young",
        targets=[("universal-female-young-minmuscle-minweight", 1.0)],
        name="makehuman-female-thin",
    ),
    "makehuman-tall": lambda d: load_makehuman(
        d,
        target="asian-male-young",
        targets=[("height-male-young-averagemuscle-averageweight-maxheight", 0.5)],
        name="makehuman-tall",
    ),
    "superhero": lambda d: load_quaternius(d, as_shipped=True),
    **{label: (lambda lab: lambda d: load_quaternius_more(lab, d))(label) for label in QUATERNIUS_MORE},
    **{label: (lambda lab: lambda d: load_mesh2motion(lab, d))(label) for label in MESH2MOTION},
    "cesiumman": lambda d: load_cesiumman(d),
}
"""Every rigged human character of ``../shared/data/characters`` as it ships, by label: MakeHuman's
base mesh alone and with each ethnic/age target, the two ``universal-*`` weight/muscle targets each on
top of an ethnic/age target (heavy muscular caucasian male, thin african female), the height target at
weight 0.5 on the asian male; Superhero Male with its eyes and eyebrows; the four of
``quaternius/more``; the two of ``mesh2motion``; CesiumMan. (The Fox is not human: left out.)"""


# --------------------------------------------------------------------------------------------------
# Joint tags and extremities
# --------------------------------------------------------------------------------------------------

MAJOR_JOINT_NAMES = {
    "cmu": {
        "hips": "Hips",
        "spine": "Spine",
        "chest": "Spine1",
        "neck": "Neck",
        "head": "Head",
        "left_shoulder": "LeftArm",
        "left_elbow": "LeftForeArm",
        "left_wrist": "LeftHand",
        "right_shoulder": "RightArm",
        "right_elbow": "RightForeArm",
        "right_wrist": "RightHand",
        "left_upper_leg": "LeftUpLeg",
        "left_knee": "LeftLeg",
        "left_ankle": "LeftFoot",
        "right_upper_leg": "RightUpLeg",
        "right_knee": "RightLeg",
        "right_ankle": "RightFoot",
    },
    "ue": {
        "hips": "pelvis",
        "spine": "spine_01",
        "chest": "spine_03",
        "neck": "neck_01",
        "head": "Head",
        "left_shoulder": "upperarm_l",
        "left_elbow": "lowerarm_l",
        "left_wrist": "hand_l",
        "right_shoulder": "upperarm_r",
        "right_elbow": "lowerarm_r",
        "right_wrist": "hand_r",
        "left_upper_leg": "thigh_l",
        "left_knee": "calf_l",
        "left_ankle": "foot_l",
        "right_upper_leg": "thigh_r",
        "right_knee": "calf_r",
        "right_ankle": "foot_r",
    },
    "cesium": {
        "hips": "Skeleton_torso_joint_1",
        "spine": "Skeleton_torso_joint_2",
        "chest": "torso_joint_3",
        "neck": "Skeleton_neck_joint_1",
        "head": "Skeleton_neck_joint_2",
        "left_shoulder": "Skeleton_arm_joint_L__4_",
        "left_elbow": "Skeleton_arm_joint_L__3_",
        "left_wrist": "Skeleton_arm_joint_L__2_",
        "right_shoulder": "Skeleton_arm_joint_R",
        "right_elbow": "Skeleton_arm_joint_R__2_",
        "right_wrist": "Skeleton_arm_joint_R__3_",
        "left_upper_leg": "leg_joint_L_1",
        "left_knee": "leg_joint_L_2",
        "left_ankle": "leg_joint_L_3",
        "right_upper_leg": "leg_joint_R_1",
        "right_knee": "leg_joint_R_2",
        "right_ankle": "leg_joint_R_3",
    },
}
# mesh2motion's UE-style skeleton spells the head joint in lower case.
MAJOR_JOINT_NAMES["ue-m2m"] = {**MAJOR_JOINT_NAMES["ue"], "head": "head"}
# Quaternius' modular packs (Ultimate Modular Men/Women, Zombie Apocalypse Kit): Blender-style ``.L``/``.R``.
MAJOR_JOINT_NAMES["umm"] = major_joint_table(
    ("Hips", "Abdomen", "Chest", "Neck", "Head"),
    ("UpperArm", "LowerArm", "Wrist", "UpperLeg", "LowerLeg", "Foot"),
    "{name}.{side}",
    ("L", "R"),
)
# The zombie has no Chest (Torso is its top spine joint) and no wrist (see load_quaternius_more).
MAJOR_JOINT_NAMES["umm-zombie"] = {**MAJOR_JOINT_NAMES["umm"], "chest": "Torso"}

# Per naming: the distal joint of each limb (foot direction) and the "joint" extremity of each limb,
# as candidates tried in order (Kenney's zombie has an index finger only; the modular packs no toes).
_TOE_NAMES = {
    "cmu": {"left": ("LeftToeBase",), "right": ("RightToeBase",)},
    "ue": {"left": ("ball_l",), "right": ("ball_r",)},
    "ue-m2m": {"left": ("ball_l",), "right": ("ball_r",)},
    "cesium": {"left": ("leg_joint_L_5",), "right": ("leg_joint_R_5",)},
    "umm": {"left": (), "right": ()},
    "umm-zombie": {"left": (), "right": ()},
}
_FINGER_NAMES = {
    "cmu": {"left": ("LeftHandFinger1",), "right": ("RightHandFinger1",)},
    "ue": {"left": ("middle_04_leaf_l",), "right": ("middle_04_leaf_r",)},
    "ue-m2m": {"left": ("middle_04_leaf_l", "index_04_leaf_l"), "right": ("middle_04_leaf_r", "index_04_leaf_r")},
    "cesium": {"left": ("Skeleton_arm_joint_L__2_",), "right": ("Skeleton_arm_joint_R__3_",)},
    "umm": {"left": ("Middle4.L",), "right": ("Middle4.R",)},
    "umm-zombie": {"left": ("Middle3.L",), "right": ("Middle3.R",)},
}


def _first_present(character: Character, names: tuple[str, ...]) -> int | None:
    return next((character.index(n) for n in names if n in character.joint_names), None)


def _naming(character: Character) -> str:
    for naming, table in MAJOR_JOINT_NAMES.items():
        if all(name in character.joint_names for name in table.values()):
            return naming
    raise ValueError(f"{character.name}: joint names match no known naming ({', '.join(MAJOR_JOINT_NAMES)})")


def major_joints(character: Character) -> dict[str, int]:
    """Index of each joint of :data:`MAJOR_JOINT_TAGS` in the character's own naming.

    ``*_shoulder`` is the shoulder (glenohumeral) joint, not the clavicle; ``*_wrist`` the hand joint;
    ``*_upper_leg`` the hip joint at the top of the thigh; ``*_ankle`` the foot joint.

    Raises:
        ValueError: If the joint names are of no known rig (CMU/MakeHuman, UE/Quaternius, CesiumMan).
    """
    table = MAJOR_JOINT_NAMES[_naming(character)]
    return {tag: character.index(table[tag]) for tag in MAJOR_JOINT_TAGS}


def limb_owner_joints(character: Character) -> dict[str, int]:
    """The joint that owns each limb's body part: the head, each wrist, each ankle (and all below)."""
    major = major_joints(character)
    return {
        "head": major["head"],
        "left_hand": major["left_wrist"],
        "right_hand": major["right_wrist"],
        "left_foot": major["left_ankle"],
        "right_foot": major["right_ankle"],
    }


def extremities(character: Character, *, method: str = "surface") -> dict[str, np.ndarray]:
    """True extremity point of each limb tag of :data:`LIMB_TAGS`, for limb picking.

    Args:
        character: A loaded character.
        method: ``"surface"``: the body vertex farthest along the limb's last bone, among the vertices
            skinned mostly to that limb's end (the head above the neck, the hand below the wrist,
            the foot below the ankle): the head top, the tip of the longest finger, the toe tip.
            The bone directions are neck -> head, elbow -> wrist, ankle -> toe joint.
            ``"joint"``: a rig point instead: MakeHuman's Head / LeftHandFinger1 / LeftToeBase tails;
            Quaternius' Head joint, middle-finger leaf and ball leaf; CesiumMan's five leaf joints.

    Returns:
        Point [mesh units], shape (3,), float64, for each tag.

    Raises:
        ValueError: If ``method`` is unknown or the naming is not recognised.
    """
    if method not in ("surface", "joint"):
        raise ValueError(f"method must be 'surface' or 'joint', got {method!r}")
    naming = _naming(character)
    major = major_joints(character)
    toe = {side: _first_present(character, names) for side, names in _TOE_NAMES[naming].items()}
    if method == "joint":
        return _joint_extremities(character, naming, toe)

    position = character.joint_positions
    # tag -> (bone start, bone end, joint whose subtree owns the extremity's vertices)
    limbs = {
        "head": (major["neck"], major["head"], major["head"]),
        **{f"{s}_hand": (major[f"{s}_elbow"], major[f"{s}_wrist"], major[f"{s}_wrist"]) for s in ("left", "right")},
        **{f"{s}_foot": (major[f"{s}_ankle"], toe[s], major[f"{s}_ankle"]) for s in ("left", "right")},
    }
    dominant = character.skin_indices[np.arange(len(character.skin_indices)), np.argmax(character.skin_weights, axis=1)]
    vertices = character.mesh.vertices
    tips = {}
    for tag, (proximal, distal, owner) in limbs.items():
        candidates = np.flatnonzero(np.isin(dominant, subtree(character.parents, owner)))
        if not len(candidates):
            raise ValueError(f"{character.name}: no vertex is skinned to the {tag} ({character.joint_names[owner]})")
        if distal is None:  # no toe joint (modular packs): the foot points from the ankle to its vertices' mean
            direction = vertices[candidates].mean(axis=0) - position[proximal]
        else:
            direction = position[distal] - position[proximal]
        reach = vertices[candidates] @ (direction / np.linalg.norm(direction))
        tips[tag] = vertices[candidates[np.argmax(reach)]].copy()
    return tips


def _joint_extremities(character: Character, naming: str, toe: dict[str, int]) -> dict[str, np.ndarray]:
    finger = {side: _first_present(character, names) for side, names in _FINGER_NAMES[naming].items()}
    toe = {side: major_joints(character)[f"{side}_ankle"] if j is None else j for side, j in toe.items()}
    head = major_joints(character)["head"]
    if naming == "cmu":
        tails = character.tail_positions
        points = {"head": tails[head]}
        points.update({f"{s}_hand": tails[finger[s]] for s in ("left", "right")})
        points.update({f"{s}_foot": tails[toe[s]] for s in ("left", "right")})
    else:
        position = character.joint_positions
        leaf_toe = {s: _deepest_leaf(character.parents, toe[s]) for s in ("left", "right")}
        points = {"head": position[head]}
        points.update({f"{s}_hand": position[finger[s]] for s in ("left", "right")})
        points.update({f"{s}_foot": position[leaf_toe[s]] for s in ("left", "right")})
    return {tag: np.asarray(points[tag], dtype=np.float64).copy() for tag in LIMB_TAGS}


def subtree(parents: np.ndarray, joint: int) -> np.ndarray:
    """Indices of ``joint`` and all its descendants (parents are ordered before children)."""
    inside = np.zeros(len(parents), dtype=bool)
    inside[joint] = True
    for j in range(joint + 1, len(parents)):
        if parents[j] >= 0 and inside[parents[j]]:
            inside[j] = True
    return np.flatnonzero(inside)


def _deepest_leaf(parents: np.ndarray, joint: int) -> int:
    """The leaf below ``joint`` reached by always following the first child."""
    while True:
        children = np.flatnonzero(parents == joint)
        if not len(children):
            return int(joint)
        joint = int(children[0])


# --------------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------------


def _character_dir(data_dir: str | os.PathLike | None) -> Path:
    root = default_data_dir() if data_dir is None else Path(data_dir)
    folder = root / "characters"
    if not folder.is_dir():
        raise FileNotFoundError(
            f"character data not found at {folder}; put the shared data beside the checkout (../shared/data) "
            "or set RIGWARP_DATA"
        )
    return folder


def _labelled_file(files: dict[str, str], label: str, data_dir: str | os.PathLike | None, *folder: str) -> Path:
    """The file of ``label`` in ``files`` (label -> file name) under ``characters/<folder>``.

    Raises:
        ValueError: If ``label`` is not a key of ``files``.
        FileNotFoundError: If the file is absent.
    """
    if label not in files:
        raise ValueError(f"unknown character {label!r}; use one of {', '.join(files)}")
    return _require(_character_dir(data_dir).joinpath(*folder, files[label]))


def _require(path: Path) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; see ../shared/data/MANIFEST.md for where it comes from")
    return path


def _sparse_weights(per_joint: list[tuple[int, np.ndarray]], vertex_count: int) -> tuple[np.ndarray, np.ndarray]:
    """(V, N) joint indices and normalised weights from per-joint ``[[vertex, weight], ...]`` lists.

    Vertices beyond ``vertex_count`` are dropped; N is the largest influence count of any vertex,
    influences sorted by decreasing weight.

    Raises:
        ValueError: If some vertex has no positive weight.
    """
    joint_ids = np.concatenate([np.full(len(pairs), j, dtype=np.int64) for j, pairs in per_joint])
    vertex_ids = np.concatenate([pairs[:, 0].astype(np.int64) for _, pairs in per_joint])
    weights = np.concatenate([pairs[:, 1] for _, pairs in per_joint])
    keep = (vertex_ids < vertex_count) & (weights > 0)
    joint_ids, vertex_ids, weights = joint_ids[keep], vertex_ids[keep], weights[keep]
    order = np.lexsort((-weights, vertex_ids))
    joint_ids, vertex_ids, weights = joint_ids[order], vertex_ids[order], weights[order]
    counts = np.bincount(vertex_ids, minlength=vertex_count)
    if (counts == 0).any():
        raise ValueError(f"vertex {int(np.flatnonzero(counts == 0)[0])} has no skin weight")
    slot = np.arange(len(vertex_ids)) - np.repeat(np.cumsum(counts) - counts, counts)
    indices = np.zeros((vertex_count, int(counts.max())), dtype=np.int64)
    dense = np.zeros((vertex_count, int(counts.max())), dtype=np.float64)
    indices[vertex_ids, slot] = joint_ids
    dense[vertex_ids, slot] = weights
    return indices, dense / dense.sum(axis=1, keepdims=True)


def _height(mesh: Mesh) -> float:
    lo, hi = mesh.bounds
    return float(hi[1] - lo[1])
