"""Writing rigs as skinned, animated glTF 2.0 (``.glb`` binary or ``.gltf`` with an embedded buffer).

USD stays the primary format: :func:`write_gltf` takes exactly what :func:`rigwarp.usdskel.write_usd`
takes (the same :class:`~rigwarp.types.Rig`, ``(joint_indices, joint_weights)`` pair and
:class:`~rigwarp.types.JointAnimation`) and checks them with the same checks, so the two files
describe one rig and cannot drift apart.

Layout of a written asset (one scene)::

    scene.nodes = [<mesh node>, <root joint>...]
    <mesh node>     mesh + skin, no transform, at the scene root (a skinned mesh ignores its node's
                    transform and its parents', so the validator's best practice is to keep it bare)
    <root joint>    joint nodes in the rig's hierarchy, local TRS from ``rig.rest_transforms``
    skin            joints in rig order, inverseBindMatrices = inv(bind_transforms), skeleton = root
    animation       one LINEAR sampler per joint and path (translation, rotation, scale), sharing one
                    time accessor, time of frame f = f / frames_per_second [s]

Units and axes: glTF is Y-up and in metres. A mesh that says it is Z-up, or whose
``meters_per_unit`` is known and not 1, is converted here by conjugating everything with the
similarity ``C = s R`` (``s`` = metres per unit, ``R`` the rotation taking Z-up to Y-up):
vertices ``C v``, joint transforms ``C M C^-1`` (rigid again, translations in metres). A mesh whose
units are unknown is written as if they were metres (as :func:`~rigwarp.usdskel.write_usd` does).

Vertex data: POSITION (float, with min/max), NORMAL (area-weighted vertex normals, unit length),
JOINTS_n / WEIGHTS_n per group of four influences (UNSIGNED_BYTE joints for fewer than 256 joints,
else UNSIGNED_SHORT; weights FLOAT, sorted by weight, summing to 1; unused slots are joint 0 with
weight 0), indices UNSIGNED_INT. Matrices are stored column-major, which for the project's
column-vector ``(4, 4)`` matrices is ``M.T.ravel()``; quaternions are ``(x, y, z, w)`` in both.

Files are written atomically, as USD stages are: to a hidden temporary file beside the target,
then moved onto it with :func:`os.replace`.
"""

from __future__ import annotations

import base64
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from ._version import __version__
from .errors import InputError
from .transforms import decompose, quaternions
from .types import JointAnimation, Material, Mesh, Rig
from .writing import (
    check_asset,
    fan_triangles,
    plain_metadata,
    replace_atomically,
    split_parts,
    unique_rows,
    vertex_normals,
)

__all__ = ["GLTF_SUFFIXES", "accessor_array", "gltf_conversion", "read_gltf", "write_gltf"]

GLTF_SUFFIXES = (".glb", ".gltf")
"""Suffixes :func:`write_gltf` accepts: ``.glb`` binary, ``.gltf`` JSON with the buffer as a data URI."""

_MESH_COLOR = (0.8, 0.7, 0.6, 1.0)
_INFLUENCES_PER_SET = 4
_COMPONENT_DTYPES = {
    pygltflib.UNSIGNED_BYTE: np.uint8,
    pygltflib.UNSIGNED_SHORT: np.uint16,
    pygltflib.UNSIGNED_INT: np.uint32,
    pygltflib.FLOAT: np.float32,
}
_TYPE_WIDTHS = {pygltflib.SCALAR: 1, pygltflib.VEC2: 2, pygltflib.VEC3: 3, pygltflib.VEC4: 4, pygltflib.MAT4: 16}
# Z-up to Y-up: (x, y, z) -> (x, z, -y), a rotation of -90 degrees about X.
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


# ---------------------------------------------------------------------------------------------- conversion


def gltf_conversion(up_axis: str, meters_per_unit: float | None) -> tuple[float, np.ndarray]:
    """The similarity ``C = s R`` that takes mesh coordinates to glTF's Y-up metres.

    Args:
        up_axis: ``"Y"`` or ``"Z"``, the mesh's up axis.
        meters_per_unit: Metres per mesh unit; ``None`` (unknown) is taken as 1.

    Returns:
        ``(s, R)``: the scale and the (3, 3) rotation.

    Raises:
        InputError: If the axis is not Y or Z or the scale is not positive.
    """
    axis = str(up_axis).upper()
    if axis not in ("Y", "Z"):
        raise InputError(f"up_axis must be 'Y' or 'Z', got {up_axis!r}")
    scale = 1.0 if meters_per_unit is None else float(meters_per_unit)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"meters_per_unit must be positive, got {meters_per_unit}")
    return scale, (np.eye(3) if axis == "Y" else _Z_UP_TO_Y_UP.copy())


def _conjugate(transforms: np.ndarray, scale: float, rotation: np.ndarray) -> np.ndarray:
    """``C M C^-1`` for (..., 4, 4) transforms, ``C = scale * rotation``: same motion in the new frame."""
    out = np.array(transforms, dtype=np.float64, copy=True)
    out[..., :3, :3] = rotation @ out[..., :3, :3] @ rotation.T
    out[..., :3, 3] = scale * (out[..., :3, 3] @ rotation.T)
    return out


def _decompose(transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation (J, 3), unit quaternion (J, 4) xyzw and scale (J, 3) of (J, 4, 4) affine transforms.

    Raises:
        InputError: If a transform has a shear, a reflection or a zero scale (glTF TRS cannot hold it).
    """
    translations, rotations, scales = decompose(transforms)
    if np.any(scales < 1e-12):
        raise InputError("a joint transform has a zero scale; glTF joint nodes need invertible transforms")
    if np.any(np.linalg.det(rotations) < 0):
        raise InputError("a joint transform is a reflection; glTF joint nodes cannot hold a negative determinant")
    if np.abs(np.einsum("jki,jkl->jil", rotations, rotations) - np.eye(3)).max() > 1e-4:
        raise InputError("a joint transform has a shear; glTF joint nodes take translation, rotation and scale only")
    return translations, quaternions(rotations), scales


# ---------------------------------------------------------------------------------------------- buffer


class _BufferBuilder:
    """Packs arrays into one buffer, one 4-byte aligned buffer view and accessor each."""

    def __init__(self, gltf: pygltflib.GLTF2):
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.length = 0

    def add(
        self,
        values: np.ndarray,
        *,
        component_type: int,
        accessor_type: str,
        target: int | None = None,
        with_bounds: bool = False,
        normalized: bool = False,
    ) -> int:
        array = np.ascontiguousarray(values, dtype=_COMPONENT_DTYPES[component_type])
        width = _TYPE_WIDTHS[accessor_type]
        count = array.size // width
        data = array.tobytes()
        self.gltf.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=self.length, byteLength=len(data), target=target)
        )
        padding = -len(data) % 4
        self.chunks.append(data + b"\x00" * padding)
        self.length += len(data) + padding
        accessor = pygltflib.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=component_type,
            count=count,
            type=accessor_type,
            normalized=normalized or None,
        )
        if with_bounds and count:
            flat = array.reshape(count, width)
            cast = float if component_type == pygltflib.FLOAT else int
            accessor.min = [cast(v) for v in flat.min(axis=0)]
            accessor.max = [cast(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1

    def add_bytes(self, data: bytes) -> int:
        """A buffer view (no accessor) of raw bytes, such as an encoded image; returns its index."""
        self.gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=self.length, byteLength=len(data)))
        self.chunks.append(data + b"\x00" * (-len(data) % 4))
        self.length += len(data) + (-len(data) % 4)
        return len(self.gltf.bufferViews) - 1

    def blob(self) -> bytes:
        return b"".join(self.chunks)


# ---------------------------------------------------------------------------------------------- vertex data


def _influence_sets(indices: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Influences as glTF wants them: merged, sorted by weight, normalised, padded to sets of four.

    Args:
        indices: Joint indices (V, N), int.
        weights: Weights (V, N) >= 0, each row with a positive sum.

    Returns:
        ``(joints, weights)`` of shape (V, 4 k), k = ceil(N / 4): per row the distinct joints by
        decreasing weight, float32 weights summing to 1 (the rounding residue added to the largest),
        unused slots joint 0 with weight 0.
    """
    vertex_count, influence_count = indices.shape
    weights = weights.astype(np.float64)
    # A joint listed twice in a row gets one slot with the summed weight (glTF forbids duplicates).
    order = np.argsort(indices, axis=1, kind="stable")
    indices = np.take_along_axis(indices, order, axis=1)
    weights = np.take_along_axis(weights, order, axis=1)
    run_start = np.zeros(indices.shape, dtype=np.int64)  # slot of the first entry of each run of one joint
    for k in range(1, influence_count):
        repeat = indices[:, k] == indices[:, k - 1]
        run_start[:, k] = np.where(repeat, run_start[:, k - 1], k)
    merged = np.zeros_like(weights)
    rows = np.arange(vertex_count)
    for k in range(influence_count):  # no repeated (row, slot) within one column: plain indexed adds
        merged[rows, run_start[:, k]] += weights[:, k]
    weights = merged
    weights = weights / weights.sum(axis=1, keepdims=True)
    order = np.argsort(-weights, axis=1, kind="stable")
    indices = np.take_along_axis(indices, order, axis=1)
    weights = np.take_along_axis(weights, order, axis=1)
    indices = np.where(weights > 0, indices, 0)
    set_width = -(-influence_count // _INFLUENCES_PER_SET) * _INFLUENCES_PER_SET
    joints = np.zeros((vertex_count, set_width), dtype=np.int64)
    values = np.zeros((vertex_count, set_width), dtype=np.float32)
    joints[:, :influence_count] = indices
    values[:, :influence_count] = weights.astype(np.float32)
    # float32 rounding leaves sums a few ulps off 1; the validator checks the float32 sum.
    residue = 1.0 - values.astype(np.float64).sum(axis=1)
    values[:, 0] = (values[:, 0].astype(np.float64) + residue).astype(np.float32)
    order = np.argsort(-values, axis=1, kind="stable")  # the residue may reorder near-ties
    return np.take_along_axis(joints, order, axis=1), np.take_along_axis(values, order, axis=1)


def _continuous_quaternions(quats: np.ndarray) -> np.ndarray:
    """Unit quaternions (F, J, 4) with each frame's sign flipped to lie nearest the previous frame's.

    q and -q are one rotation, but glTF interpolates the stored components; keeping neighbours in
    one hemisphere makes LINEAR (slerp) take the short way round.
    """
    quats = quats / np.linalg.norm(quats, axis=-1, keepdims=True)
    out = quats.copy()
    for f in range(1, len(out)):
        flip = np.einsum("ji,ji->j", out[f], out[f - 1]) < 0
        out[f, flip] *= -1.0
    return out


# ---------------------------------------------------------------------------------------------- writing


def _node_trs(node: pygltflib.Node, translation: np.ndarray, quat: np.ndarray, scale: np.ndarray) -> None:
    """Set a node's TRS, leaving identity parts out (their defaults)."""
    if np.any(np.abs(translation) > 0):
        node.translation = [float(v) for v in translation]
    if np.abs(quat[:3]).max() > 0:
        node.rotation = [float(v) for v in quat]
    if np.abs(scale - 1.0).max() > 1e-9:
        node.scale = [float(v) for v in scale]


def write_gltf(
    path: str | os.PathLike,
    rig: Rig,
    mesh: Mesh,
    *,
    weights: tuple[np.ndarray, np.ndarray],
    animation: JointAnimation | None = None,
    metadata: Mapping | None = None,
    up_axis: str | None = None,
    meters_per_unit: float | None = None,
    animation_name: str = "motion",
) -> Path:
    """Write a rigged, skinned mesh (and optionally its animation) as a glTF 2.0 asset.

    See the module docstring for the layout, units and encodings.

    Args:
        path: Target file, ``.glb`` (binary) or ``.gltf`` (JSON, buffer embedded as a base64 data
            URI); its folder must exist. Written atomically.
        rig: The fitted rig, mesh units; ``bind_transforms`` must describe the mesh's pose and
            ``rest_transforms`` its local form (they are the joint nodes' TRS).
        mesh: The mesh the rig was fitted into.
        weights: ``(joint_indices, joint_weights)``, both shape (V, N), as for
            :func:`rigwarp.usdskel.write_usd`; normalised here, written as ceil(N / 4) JOINTS_n /
            WEIGHTS_n sets.
        animation: Local joint transforms per frame, mesh units; one glTF animation.
        metadata: Written as ``asset.extras`` (JSON-able values, as for ``write_usd``'s metadata).
        up_axis: ``"Y"`` or ``"Z"``; ``None`` uses ``mesh.up_axis``.
        meters_per_unit: Metres per mesh unit; ``None`` uses ``mesh.meters_per_unit`` (1 where unknown).
        animation_name: Name of the glTF animation.

    Returns:
        ``path``.

    Raises:
        InputError: If the suffix is not .glb/.gltf, the folder is missing, or the rig, mesh, weights
            or animation are malformed or do not match each other.
    """
    if weights is None:
        raise InputError("write_gltf needs skin weights (joint_indices, joint_weights); compute them with skin_weights")
    target, vertices, _faces, (joint_indices, joint_weights) = check_asset(
        path, GLTF_SUFFIXES, "glTF", mesh, rig, weights, animation
    )
    joint_count = rig.joint_count
    parents = np.asarray(rig.parents, dtype=np.int64)
    if any(not -1 <= p < j for j, p in enumerate(parents.tolist())):
        raise InputError("rig.parents must list parents before children with the root's parent -1")
    scale, rotation = gltf_conversion(
        mesh.up_axis if up_axis is None else up_axis,
        mesh.meters_per_unit if meters_per_unit is None else meters_per_unit,
    )

    gltf = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator=f"rigwarp {__version__}"),
        scene=0,
        scenes=[],
        nodes=[],
        meshes=[],
        skins=[],
        accessors=[],
        bufferViews=[],
        buffers=[],
        materials=[],
        animations=[],
        images=[],
        textures=[],
        samplers=[],
    )
    if metadata:
        gltf.asset.extras = plain_metadata(metadata)
    buffer = _BufferBuilder(gltf)

    positions = scale * (vertices @ rotation.T)  # glTF's frame
    mesh_nodes = _add_parts(gltf, buffer, mesh, positions, rotation, joint_indices, joint_weights, joint_count)
    joint_nodes = _add_skeleton(gltf, buffer, rig, parents, scale, rotation, mesh.name, mesh_nodes)

    if animation is not None:
        _add_animation(gltf, buffer, animation, scale, rotation, joint_nodes, animation_name)

    blob = buffer.blob()
    gltf.buffers.append(pygltflib.Buffer(byteLength=len(blob)))
    return _save_atomically(gltf, blob, target)


def _add_parts(gltf, buffer, mesh: Mesh, positions, rotation, joint_indices, joint_weights, joint_count) -> list:
    """One glTF mesh per part of ``mesh`` (one primitive per material), nodes 0..M-1.

    Vertices are split where a faceVarying primvar (OBJ ``vt``/``vn`` per corner) differs between
    corners of one vertex, since glTF keeps one value per vertex; each split copy keeps its vertex's
    skin weights. Polygons are fan-triangulated (glTF holds triangles only).

    Returns:
        ``(node index, skinned)`` per part, in order.
    """
    normals = vertex_normals(mesh)
    materials = _add_materials(gltf, buffer, mesh.materials) if mesh.materials else None
    if materials is None:
        gltf.materials.append(
            pygltflib.Material(
                name="rigwarp_skin",
                pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                    baseColorFactor=list(_MESH_COLOR), metallicFactor=0.0, roughnessFactor=0.8
                ),
                doubleSided=False,
            )
        )
    joints, influence_weights = _influence_sets(joint_indices, joint_weights)
    joint_component = pygltflib.UNSIGNED_BYTE if joint_count < 256 else pygltflib.UNSIGNED_SHORT
    uv_names = list(mesh.uv_sets)
    sets = [("uv", name, mesh.uv_sets[name]) for name in uv_names] + [("normal", "normal", normals)]
    sets += [("color", name, pv) for name, pv in mesh.color_sets.items()]
    nodes = []
    for part in split_parts(mesh):
        unique, corner_vertex = _split_corners(part, sets)
        source = unique[:, 0]  # mesh vertex of each written vertex
        attributes = pygltflib.Attributes(
            POSITION=buffer.add(
                positions[source],
                component_type=pygltflib.FLOAT,
                accessor_type=pygltflib.VEC3,
                target=pygltflib.ARRAY_BUFFER,
                with_bounds=True,
            )
        )
        _add_primvar_attributes(attributes, buffer, sets, unique, rotation)
        if part.skinned:
            _add_skin_attributes(attributes, buffer, joints[source], influence_weights[source], joint_component)
        primitives = _part_primitives(buffer, part, corner_vertex, attributes, materials)
        gltf.meshes.append(pygltflib.Mesh(name=part.name or "mesh", primitives=primitives))
        nodes.append((len(gltf.meshes) - 1, part.skinned, part.name))
    out = []
    for mesh_index, skinned, name in nodes:
        gltf.nodes.append(pygltflib.Node(name=name or "mesh", mesh=mesh_index, skin=0 if skinned else None))
        out.append((len(gltf.nodes) - 1, skinned))
    return out


def _split_corners(part, sets: list) -> tuple[np.ndarray, np.ndarray]:
    """Written vertices of a part: unique split keys (W, 1 + faceVarying sets) and each corner's vertex (C,)."""
    # Split key per corner: the vertex plus the index of each faceVarying primvar.
    columns = [part.vertex_ids[part.corners]]
    for _kind, _name, pv in sets:
        if pv.interpolation != "vertex":
            columns.append(np.asarray(pv.indices, np.int64)[part.corner_ids])
    return unique_rows(np.stack(columns, axis=1))


def _add_primvar_attributes(attributes, buffer, sets: list, unique: np.ndarray, rotation: np.ndarray) -> None:
    """Add TEXCOORD_n, NORMAL (turned by ``rotation`` (3,3)) and COLOR_n per written vertex to ``attributes``."""
    source = unique[:, 0]
    column = 1
    uv_index = color_index = 0
    for kind, _name, pv in sets:
        values = np.asarray(pv.values)[source if pv.interpolation == "vertex" else unique[:, column]]
        column += pv.interpolation != "vertex"
        if kind == "uv":
            uv = np.stack([values[:, 0], 1.0 - values[:, 1]], axis=1)  # glTF's v runs down the image
            setattr(
                attributes,
                f"TEXCOORD_{uv_index}",
                buffer.add(
                    uv, component_type=pygltflib.FLOAT, accessor_type=pygltflib.VEC2, target=pygltflib.ARRAY_BUFFER
                ),
            )
            uv_index += 1
        elif kind == "normal":
            turned = values @ rotation.T
            turned /= np.maximum(np.linalg.norm(turned, axis=1, keepdims=True), 1e-20)
            attributes.NORMAL = buffer.add(
                turned, component_type=pygltflib.FLOAT, accessor_type=pygltflib.VEC3, target=pygltflib.ARRAY_BUFFER
            )
        else:
            rgba = np.clip(values, 0.0, 1.0)
            setattr(
                attributes,
                f"COLOR_{color_index}",
                buffer.add(
                    rgba,
                    component_type=pygltflib.FLOAT,
                    accessor_type=pygltflib.VEC4 if rgba.shape[1] == 4 else pygltflib.VEC3,
                    target=pygltflib.ARRAY_BUFFER,
                ),
            )
            color_index += 1


def _add_skin_attributes(attributes, buffer, joints: np.ndarray, weights: np.ndarray, joint_component: int) -> None:
    """Add JOINTS_k/WEIGHTS_k, four influences a set, from joints and weights (W, 4 * sets) to ``attributes``."""
    for k in range(joints.shape[1] // _INFLUENCES_PER_SET):
        span = slice(k * _INFLUENCES_PER_SET, (k + 1) * _INFLUENCES_PER_SET)
        setattr(
            attributes,
            f"JOINTS_{k}",
            buffer.add(
                joints[:, span],
                component_type=joint_component,
                accessor_type=pygltflib.VEC4,
                target=pygltflib.ARRAY_BUFFER,
            ),
        )
        setattr(
            attributes,
            f"WEIGHTS_{k}",
            buffer.add(
                weights[:, span],
                component_type=pygltflib.FLOAT,
                accessor_type=pygltflib.VEC4,
                target=pygltflib.ARRAY_BUFFER,
            ),
        )


def _part_primitives(buffer, part, corner_vertex: np.ndarray, attributes, materials: list | None) -> list:
    """One triangle primitive per material of a part (one without triangles if it has none), sharing ``attributes``."""
    triangles = fan_triangles(part.counts)
    triangle_material = np.repeat(part.materials, np.maximum(part.counts - 2, 0))
    primitives = []
    for m in np.unique(triangle_material).tolist() if len(triangles) else [-1]:
        chosen = corner_vertex[triangles[triangle_material == m]] if len(triangles) else np.zeros((0, 3), int)
        index_accessor = buffer.add(
            chosen.reshape(-1),
            component_type=pygltflib.UNSIGNED_INT,
            accessor_type=pygltflib.SCALAR,
            target=pygltflib.ELEMENT_ARRAY_BUFFER,
        )
        material = 0 if materials is None else (materials[m] if 0 <= m < len(materials) else None)
        primitives.append(
            pygltflib.Primitive(
                attributes=attributes, indices=index_accessor, material=material, mode=pygltflib.TRIANGLES
            )
        )
    return primitives


def _add_materials(gltf, buffer, materials) -> list[int]:
    """glTF materials of the mesh's, their textures' images embedded in the buffer; returns their indices."""
    import warnings

    image_of: dict[int, int] = {}

    def texture_info(texture, cls=pygltflib.TextureInfo):
        if texture is None:
            return None
        if id(texture) not in image_of:
            data = texture.read_bytes()
            if data is None:
                warnings.warn(f"texture {texture.path or texture.name} is missing; written without it", stacklevel=4)
                return None
            if not gltf.samplers:
                gltf.samplers.append(pygltflib.Sampler(wrapS=pygltflib.REPEAT, wrapT=pygltflib.REPEAT))
            view = buffer.add_bytes(data)
            gltf.images.append(pygltflib.Image(name=texture.name, bufferView=view, mimeType=texture.mime_type))
            gltf.textures.append(pygltflib.Texture(sampler=0, source=len(gltf.images) - 1))
            image_of[id(texture)] = len(gltf.textures) - 1
        uv = texture.uv_set
        tex_coord = 0 if uv == "st" else int(uv[2:]) if uv[2:].isdigit() else 0
        return cls(index=image_of[id(texture)], texCoord=tex_coord or None)

    out = []
    for material in materials:
        material: Material
        gltf.materials.append(
            pygltflib.Material(
                name=material.name,
                pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                    baseColorFactor=[float(v) for v in material.base_color],
                    metallicFactor=float(material.metallic),
                    roughnessFactor=float(material.roughness),
                    baseColorTexture=texture_info(material.base_color_texture),
                    metallicRoughnessTexture=texture_info(material.metallic_roughness_texture),
                ),
                normalTexture=texture_info(material.normal_texture, pygltflib.NormalMaterialTexture),
                doubleSided=bool(material.double_sided),
            )
        )
        out.append(len(gltf.materials) - 1)
    return out


def _add_skeleton(gltf, buffer, rig: Rig, parents, scale: float, rotation, name: str, mesh_nodes) -> list[int]:
    """Joint nodes after the mesh nodes, in rig order with their rest TRS, the skin and the scene.

    Returns:
        The joints' node indices.
    """
    joint_count = rig.joint_count
    rest = _conjugate(rig.rest_transforms, scale, rotation)
    bind = _conjugate(rig.bind_transforms, scale, rotation)
    translations, quats, scales = _decompose(rest)
    first = len(gltf.nodes)
    joint_nodes = list(range(first, first + joint_count))
    for j, joint_name in enumerate(rig.joint_names):
        node = pygltflib.Node(name=str(joint_name))
        _node_trs(node, translations[j], quats[j], scales[j])
        children = np.flatnonzero(parents == j)
        if len(children):
            node.children = [int(c) + first for c in children]
        gltf.nodes.append(node)
    roots = [int(r) + first for r in np.flatnonzero(parents < 0)]

    inverse_bind = np.linalg.inv(bind)
    inverse_bind[:, 3, :] = (0.0, 0.0, 0.0, 1.0)  # exactly affine, as the validator checks
    ibm_accessor = buffer.add(
        np.transpose(inverse_bind, (0, 2, 1)).reshape(joint_count, 16),  # column-major
        component_type=pygltflib.FLOAT,
        accessor_type=pygltflib.MAT4,
    )
    gltf.skins.append(
        pygltflib.Skin(
            name="skeleton",
            inverseBindMatrices=ibm_accessor,
            joints=joint_nodes,
            skeleton=roots[0] if len(roots) == 1 else None,
        )
    )
    gltf.scenes.append(pygltflib.Scene(name=name or "scene", nodes=[n for n, _ in mesh_nodes] + roots))
    return joint_nodes


def _add_animation(
    gltf: pygltflib.GLTF2,
    buffer: _BufferBuilder,
    animation: JointAnimation,
    scale: float,
    rotation: np.ndarray,
    joint_nodes: list[int],
    name: str,
) -> None:
    """One animation: per joint a LINEAR translation, rotation and scale sampler on one time accessor."""
    frame_count = animation.frame_count
    times = np.arange(frame_count, dtype=np.float64) / float(animation.frames_per_second)
    time_accessor = buffer.add(times, component_type=pygltflib.FLOAT, accessor_type=pygltflib.SCALAR, with_bounds=True)
    translations = scale * (np.asarray(animation.translations, dtype=np.float64) @ rotation.T)
    frame_rotation = Rotation.from_matrix(rotation)
    quats = Rotation.from_quat(np.asarray(animation.rotations, dtype=np.float64).reshape(-1, 4))
    quats = (frame_rotation * quats * frame_rotation.inv()).as_quat().reshape(frame_count, -1, 4)
    quats = _continuous_quaternions(quats)
    # R diag(s) R^T is diagonal again only because R permutes axes (Y- or Z-up); |R| permutes s.
    scales = np.asarray(animation.scales, dtype=np.float64) @ np.abs(rotation).T

    samplers: list[pygltflib.AnimationSampler] = []
    channels: list[pygltflib.AnimationChannel] = []
    for j, node in enumerate(joint_nodes):
        for path, values, kind in (
            ("translation", translations[:, j], pygltflib.VEC3),
            ("rotation", quats[:, j], pygltflib.VEC4),
            ("scale", scales[:, j], pygltflib.VEC3),
        ):
            output = buffer.add(values, component_type=pygltflib.FLOAT, accessor_type=kind)
            samplers.append(pygltflib.AnimationSampler(input=time_accessor, output=output, interpolation="LINEAR"))
            channels.append(
                pygltflib.AnimationChannel(
                    sampler=len(samplers) - 1, target=pygltflib.AnimationChannelTarget(node=node, path=path)
                )
            )
    gltf.animations.append(pygltflib.Animation(name=name, samplers=samplers, channels=channels))


def _save_atomically(gltf: pygltflib.GLTF2, blob: bytes, path: Path) -> Path:
    """Serialise atomically (see :func:`rigwarp.writing.replace_atomically`)."""
    if path.suffix.lower() == ".glb":
        gltf.set_binary_blob(blob)
        data = b"".join(gltf.save_to_bytes())
    else:
        gltf.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        data = gltf.gltf_to_json().encode("utf-8")

    def write(temporary: Path) -> None:
        try:
            temporary.write_bytes(data)
        except OSError as exc:
            raise InputError(f"{path}: could not write the glTF file: {exc}") from exc

    return replace_atomically(path, write)


# ---------------------------------------------------------------------------------------------- reading


def read_gltf(path: str | os.PathLike) -> pygltflib.GLTF2:
    """Load a ``.glb`` or ``.gltf`` file with pygltflib (for checks and tests).

    Raises:
        InputError: If the file is missing or not glTF.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such glTF file")
    try:
        return pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises assorted errors for malformed files
        raise InputError(f"{path}: not a readable glTF file ({exc})") from exc


def accessor_array(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    """The values of accessor ``index`` as a numpy array of shape (count, width) (MAT4: (count, 4, 4)).

    Matrices come back in the project's column-vector form (the transpose of glTF's column-major
    storage read row by row). Reads the binary chunk of a ``.glb`` or an embedded data-URI buffer.
    """
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    buffer = gltf.buffers[view.buffer]
    data = gltf.binary_blob() if buffer.uri is None else gltf.decode_data_uri(buffer.uri)
    dtype = np.dtype(_COMPONENT_DTYPES[accessor.componentType])
    width = _TYPE_WIDTHS[accessor.type]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    stride = view.byteStride or dtype.itemsize * width
    if stride == dtype.itemsize * width:
        values = np.frombuffer(data, dtype=dtype, count=accessor.count * width, offset=start)
    else:
        rows = [np.frombuffer(data, dtype=dtype, count=width, offset=start + i * stride) for i in range(accessor.count)]
        values = np.concatenate(rows) if rows else np.zeros(0, dtype=dtype)
    if accessor.type == pygltflib.MAT4:
        return np.transpose(values.reshape(accessor.count, 4, 4), (0, 2, 1))
    return values.reshape(accessor.count, width)
