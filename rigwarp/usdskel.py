"""Writing rigs as UsdSkel, and the inspection stage used to pick limbs in usdview.

This is the only module that writes USD. Prim and property names follow the UsdSkel schema
(``joints``, ``bindTransforms``, ``restTransforms``, ``primvars:skel:jointIndices``,
``primvars:skel:jointWeights``, ``primvars:skel:geomBindTransform``, ``skel:skeleton``,
``skel:animationSource``).

Layout of a rigged stage written by :func:`write_usd` (``<root>`` is the mesh name made a valid
prim name)::

    /<root>                     SkelRoot, the stage's defaultPrim
    /<root>/Skeleton            Skeleton (joints, bindTransforms, restTransforms, jointNames)
    /<root>/Skeleton/Animation  SkelAnimation, where an animation is given
    /<root>/Mesh                Mesh with UsdSkel.BindingAPI (skel:skeleton -> Skeleton)
    /<root>/Debug               Xform with the geometric skeleton, where debug=True

Conventions (see :mod:`rigwarp.types`): the project's transforms are numpy ``(4, 4)`` matrices
acting on column vectors; ``Gf.Matrix4d`` acts on row vectors, so every matrix is transposed here
and nowhere else. Quaternions are ``(x, y, z, w)`` in numpy and ``Gf.Quatf(w, (x, y, z))`` in USD.

Files are written atomically: the stage is exported to a hidden temporary file beside the target
(same suffix, hence the same file format) and moved onto it with :func:`os.replace`, so a failed
write never leaves a half-written file and never touches an existing one.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, UsdSkel, Vt

from .errors import InputError
from .skin import nearest_bone_weights
from .types import GeometricSkeleton, JointAnimation, Material, Mesh, NodeKind, Primvar, Rig
from .writing import (
    PartGeometry,
    check_asset,
    check_mesh,
    check_output_path,
    plain_metadata,
    replace_atomically,
    split_parts,
    texture_files,
    unique_rows,
    vertex_normals,
)

__all__ = [
    "SKINNING_METHODS",
    "USD_SUFFIXES",
    "add_skeleton_debug_prims",
    "joint_paths",
    "write_inspect_stage",
    "write_usd",
]

USD_SUFFIXES = (".usd", ".usda", ".usdc")
"""Suffixes :func:`write_usd` and :func:`write_inspect_stage` accept (``.usd`` is written as crate)."""

# Sizes of the inspection prims, in voxels of the geometric skeleton's grid.
_END_RADIUS_VOXELS = 1.5
_CONNECTION_RADIUS_VOXELS = 2.5
_FLOW_CUBE_VOXELS = 0.6
_CURVE_WIDTH_VOXELS = 0.35
_INSPECT_MESH_OPACITY = 0.3

_END_COLOR = (0.9, 0.1, 0.1)
_CONNECTION_COLOR = (0.1, 0.3, 0.95)
_FLOW_COLOR = (0.75, 0.75, 0.75)
_CURVE_COLOR = (0.2, 0.2, 0.2)
_MESH_COLOR = (0.8, 0.7, 0.6)
# Labelled end nodes: one colour per usual tag, so that head, hands and feet stand apart from the red ends.
_LABEL_COLORS = {
    "head": (1.0, 0.85, 0.0),
    "left_hand": (0.1, 0.8, 0.2),
    "right_hand": (0.0, 0.8, 0.8),
    "left_foot": (0.8, 0.2, 0.9),
    "right_foot": (1.0, 0.5, 0.0),
}
_OTHER_LABEL_COLOR = (1.0, 1.0, 1.0)


# ---------------------------------------------------------------------------------------------- joints


def joint_paths(joint_names: Sequence[str], parents: np.ndarray) -> list[str]:
    """UsdSkel joint path tokens (``"Hips/Spine/Chest"``) of a joint hierarchy.

    Each path element is the joint's name made a valid prim name with ``Tf.MakeValidIdentifier``
    (``"mixamorig:Hips"`` -> ``"mixamorig_Hips"``); where two siblings end up with the same element, the
    later ones get ``_1``, ``_2``... appended, so every path is unique.

    Args:
        joint_names: Joint names, length J, parents before children.
        parents: Parent index of each joint, shape (J,), int; the root's is -1 (several roots are allowed).

    Returns:
        One path token per joint, in the given order.

    Raises:
        InputError: If the lengths differ or a parent does not come before its child.
    """
    parents = np.asarray(parents)
    if parents.ndim != 1 or len(parents) != len(joint_names):
        raise InputError(
            f"joint_names has {len(joint_names)} entries but parents has shape {parents.shape}; "
            "give one parent index per joint"
        )
    if len(parents) and not np.issubdtype(parents.dtype, np.integer):
        raise InputError(f"parents must be integer joint indices, got dtype {parents.dtype}")
    paths: list[str] = []
    taken: dict[int, set[str]] = {}  # parent index -> sibling elements already used
    for j, (name, parent) in enumerate(zip(joint_names, parents.tolist(), strict=True)):
        if not -1 <= parent < j:
            raise InputError(
                f"joint {j} ({name!r}) has parent {parent}; joints must come after their parent "
                "(parents before children, root parent -1)"
            )
        base = Tf.MakeValidIdentifier(str(name)) if str(name) else "joint"
        siblings = taken.setdefault(parent, set())
        element, suffix = base, 1
        while element in siblings:
            element, suffix = f"{base}_{suffix}", suffix + 1
        siblings.add(element)
        paths.append(element if parent < 0 else f"{paths[parent]}/{element}")
    return paths


def _up_axis_token(up_axis: str) -> str:
    axis = str(up_axis).upper()
    if axis not in ("Y", "Z"):
        raise InputError(f"up_axis must be 'Y' or 'Z', got {up_axis!r}")
    return UsdGeom.Tokens.y if axis == "Y" else UsdGeom.Tokens.z


def _prim_name(name: str) -> str:
    return Tf.MakeValidIdentifier(name) if name else "mesh"


# ---------------------------------------------------------------------------------------------- values


def _matrices(transforms: np.ndarray) -> Vt.Matrix4dArray:
    """Column-vector (J, 4, 4) numpy matrices as row-vector ``Gf.Matrix4d`` (the transpose)."""
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.transpose(transforms, (0, 2, 1)), dtype=np.float64))


def _vt_value(value):
    """A metadata value as something a USD dictionary can hold (lists become typed arrays)."""
    value = plain_metadata(value)
    if isinstance(value, dict):
        return {k: _vt_value(v) for k, v in value.items()}
    if isinstance(value, list):
        items = np.asarray(value).ravel()
        if items.dtype == np.bool_:
            return Vt.BoolArray(items.tolist())
        if np.issubdtype(items.dtype, np.integer):
            return Vt.Int64Array(items.tolist())
        if np.issubdtype(items.dtype, np.floating):
            return Vt.DoubleArray(items.tolist())
        return Vt.StringArray([str(v) for v in items.tolist()])
    return value


def _set_color(gprim: UsdGeom.Gprim, color: tuple[float, float, float], opacity: float | None = None) -> None:
    gprim.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*color)]))
    if opacity is not None:
        gprim.CreateDisplayOpacityPrimvar(UsdGeom.Tokens.constant).Set(Vt.FloatArray([opacity]))


def _author_extent(boundable: UsdGeom.Boundable) -> None:
    extent = UsdGeom.Boundable.ComputeExtentFromPlugins(boundable, Usd.TimeCode.Default())
    if extent is not None:
        boundable.CreateExtentAttr(extent)


def _define_mesh(stage: Usd.Stage, path: str, vertices: np.ndarray, faces: np.ndarray) -> UsdGeom.Mesh:
    mesh = UsdGeom.Mesh.Define(stage, path)
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(vertices, dtype=np.float32))
    mesh.CreatePointsAttr(points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(faces.ravel(), dtype=np.int32)))
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.Mesh.ComputeExtent(points))
    return mesh


def _unique_name(name: str, taken: set[str]) -> str:
    candidate, n = name, 1
    while candidate in taken:
        candidate, n = f"{name}_{n}", n + 1
    taken.add(candidate)
    return candidate


def _define_polygon_mesh(stage: Usd.Stage, path: Sdf.Path, points: np.ndarray, part: PartGeometry) -> UsdGeom.Mesh:
    """A Mesh prim of the part's polygons as the source had them (quads and n-gons kept)."""
    mesh = UsdGeom.Mesh.Define(stage, path)
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(points, dtype=np.float32))
    mesh.CreatePointsAttr(points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(part.counts, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(part.corners, dtype=np.int32)))
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.Mesh.ComputeExtent(points))
    return mesh


def _part_values(primvar: Primvar, part: PartGeometry) -> tuple[np.ndarray, np.ndarray | None, str]:
    """``(values, indices or None, interpolation)`` of a mesh primvar restricted to a part.

    Repeated values are written once and indexed (nvidia_usd_validate's IndexedPrimvarChecker asks for
    it: glTF UVs repeat wherever a seam splits a vertex); exact equality only, so nothing is lost.
    """
    if primvar.interpolation == "vertex":
        values, indices, interpolation = np.asarray(primvar.values)[part.vertex_ids], None, UsdGeom.Tokens.vertex
    else:
        used, indices = np.unique(np.asarray(primvar.indices)[part.corner_ids], return_inverse=True)
        values, interpolation = np.asarray(primvar.values)[used], UsdGeom.Tokens.faceVarying
    unique, inverse = (values, None) if len(values) == 0 else unique_rows(values)
    if len(unique) == len(values):
        return values, None if indices is None else indices.astype(np.int32), interpolation
    indices = inverse if indices is None else inverse[indices.reshape(-1)]
    return unique, indices.astype(np.int32), interpolation


def _write_primvars(usd_mesh: UsdGeom.Mesh, mesh: Mesh, part: PartGeometry, normals: Primvar) -> None:
    """UV sets (texCoord2f, indexed where faceVarying), normals (always) and colour sets of a part."""
    api = UsdGeom.PrimvarsAPI(usd_mesh.GetPrim())
    for name, uv in mesh.uv_sets.items():
        values, indices, interpolation = _part_values(uv, part)
        primvar = api.CreatePrimvar(_prim_name(name), Sdf.ValueTypeNames.TexCoord2fArray, interpolation)
        primvar.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(values, dtype=np.float32)))
        if indices is not None:
            primvar.SetIndices(Vt.IntArray.FromNumpy(indices))
    # The normals attribute takes no indices: one value per vertex or per corner, not de-duplicated.
    if normals.interpolation == "vertex":
        values, interpolation = np.asarray(normals.values)[part.vertex_ids], UsdGeom.Tokens.vertex
    else:
        values = np.asarray(normals.values)[np.asarray(normals.indices)[part.corner_ids]]
        interpolation = UsdGeom.Tokens.faceVarying
    usd_mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(values, dtype=np.float32)))
    usd_mesh.SetNormalsInterpolation(interpolation)
    for k, (name, colors) in enumerate(mesh.color_sets.items()):
        values, indices, interpolation = _part_values(colors, part)
        values = np.asarray(values, np.float32)
        if k == 0:
            primvar = usd_mesh.CreateDisplayColorPrimvar(interpolation)
            primvar.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(values[:, :3])))
            if indices is not None:
                primvar.SetIndices(Vt.IntArray.FromNumpy(indices))
            if values.shape[1] == 4 and (values[:, 3] < 1).any():
                opacity = usd_mesh.CreateDisplayOpacityPrimvar(interpolation)
                opacity.Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(values[:, 3])))
                if indices is not None:
                    opacity.SetIndices(Vt.IntArray.FromNumpy(indices))
            continue
        type_name = Sdf.ValueTypeNames.Color4fArray if values.shape[1] == 4 else Sdf.ValueTypeNames.Color3fArray
        primvar = api.CreatePrimvar(_prim_name(name), type_name, interpolation)
        array = Vt.Vec4fArray if values.shape[1] == 4 else Vt.Vec3fArray
        primvar.Set(array.FromNumpy(np.ascontiguousarray(values)))
        if indices is not None:
            primvar.SetIndices(Vt.IntArray.FromNumpy(indices))


def _define_materials(
    stage: Usd.Stage, scope_path: Sdf.Path, materials: Sequence[Material], files: Mapping[int, str]
) -> list[UsdShade.Material]:
    """One UsdPreviewSurface material per mesh material; each texture a UsdUVTexture reading its UV set
    through a UsdPrimvarReader_float2, its file at the relative path in ``files`` (``id(texture)`` keys)."""
    UsdGeom.Scope.Define(stage, scope_path)
    out, taken = [], set()
    for material in materials:
        path = scope_path.AppendChild(_unique_name(_prim_name(material.name), taken))
        usd_material = UsdShade.Material.Define(stage, path)
        surface = UsdShade.Shader.Define(stage, path.AppendChild("PreviewSurface"))
        surface.CreateIdAttr("UsdPreviewSurface")
        red, green, blue, alpha = (float(v) for v in material.base_color)
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(red, green, blue))
        surface.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(alpha)
        surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(material.metallic))
        surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(material.roughness))
        usd_material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        readers: dict[str, UsdShade.Shader] = {}
        for slot, texture in material.textures:
            if id(texture) not in files:
                continue
            uv_set = _prim_name(texture.uv_set)
            if uv_set not in readers:
                reader = UsdShade.Shader.Define(stage, path.AppendChild(f"Reader_{uv_set}"))
                reader.CreateIdAttr("UsdPrimvarReader_float2")
                reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set(uv_set)
                reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
                readers[uv_set] = reader
            shader = UsdShade.Shader.Define(stage, path.AppendChild(f"Texture_{slot}"))
            shader.CreateIdAttr("UsdUVTexture")
            shader.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(files[id(texture)]))
            shader.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
                readers[uv_set].ConnectableAPI(), "result"
            )
            for wrap in ("wrapS", "wrapT"):
                shader.CreateInput(wrap, Sdf.ValueTypeNames.Token).Set("repeat")
            shader.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(
                "sRGB" if slot == "base_color" else "raw"
            )
            if slot == "base_color":
                # The material's factor multiplies the texture, as in glTF.
                shader.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(red, green, blue, alpha))
                shader.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
                surface.GetInput("diffuseColor").ConnectToSource(shader.ConnectableAPI(), "rgb")
            elif slot == "normal":
                shader.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(2.0, 2.0, 2.0, 1.0))
                shader.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(-1.0, -1.0, -1.0, 0.0))
                shader.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
                surface.CreateInput("normal", Sdf.ValueTypeNames.Normal3f).ConnectToSource(
                    shader.ConnectableAPI(), "rgb"
                )
            else:  # glTF packs roughness in G and metalness in B
                shader.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(
                    Gf.Vec4f(1.0, float(material.roughness), float(material.metallic), 1.0)
                )
                shader.CreateOutput("g", Sdf.ValueTypeNames.Float)
                shader.CreateOutput("b", Sdf.ValueTypeNames.Float)
                surface.GetInput("roughness").ConnectToSource(shader.ConnectableAPI(), "g")
                surface.GetInput("metallic").ConnectToSource(shader.ConnectableAPI(), "b")
        out.append(usd_material)
    return out


def _bind_materials(usd_mesh: UsdGeom.Mesh, part: PartGeometry, materials: list[UsdShade.Material]) -> None:
    """Bind the part's material, or one GeomSubset (family materialBind) per material where it has several."""
    if not materials:
        return
    used = [int(m) for m in np.unique(part.materials) if 0 <= m < len(materials)]
    if not used:
        return
    binding = UsdShade.MaterialBindingAPI.Apply(usd_mesh.GetPrim())
    if len(used) == 1 and (part.materials == used[0]).all():
        binding.Bind(materials[used[0]])
        return
    for m in used:
        subset = binding.CreateMaterialBindSubset(
            f"material_{m}", Vt.IntArray.FromNumpy(np.flatnonzero(part.materials == m).astype(np.int32))
        )
        UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(materials[m])


# ---------------------------------------------------------------------------------------------- writing


def _export(stage: Usd.Stage, path: Path) -> None:
    """Write the stage's root layer to ``path`` (the format follows the suffix)."""
    if not stage.GetRootLayer().Export(str(path)):
        raise InputError(f"{path}: USD could not write the file")


def _save_atomically(stage: Usd.Stage, path: Path) -> Path:
    """Export the stage's root layer atomically (see :func:`rigwarp.writing.replace_atomically`)."""

    def export(temporary: Path) -> None:
        try:
            _export(stage, temporary)
        except Tf.ErrorException as exc:
            raise InputError(f"{path}: USD could not write the file: {exc}") from exc

    return replace_atomically(path, export)


def _new_stage(
    mesh: Mesh, schema, up_axis: str | None, meters_per_unit: float | None, metadata: Mapping | None
) -> tuple[Usd.Stage, Usd.Prim]:
    """An in-memory stage whose default prim (``schema``, named after the mesh) carries the stage metadata.

    ``up_axis`` / ``meters_per_unit`` of ``None`` take the mesh's (1.0 where it has no scale).
    """
    stage = Usd.Stage.CreateInMemory()
    root = schema.Define(stage, Sdf.Path.absoluteRootPath.AppendChild(_prim_name(mesh.name))).GetPrim()
    stage.SetDefaultPrim(root)
    UsdGeom.SetStageUpAxis(stage, _up_axis_token(mesh.up_axis if up_axis is None else up_axis))
    meters_per_unit = (mesh.meters_per_unit or 1.0) if meters_per_unit is None else meters_per_unit
    if not (np.isfinite(meters_per_unit) and meters_per_unit > 0):
        raise InputError(f"meters_per_unit must be positive, got {meters_per_unit}")
    UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
    if metadata:
        stage.GetRootLayer().customLayerData = _vt_value(metadata)
    return stage, root


SKINNING_METHODS = ("classicLinear", "dualQuaternion")
"""Values of UsdSkel's ``skel:skinningMethod`` (``UsdSkel.BindingAPI``) that :func:`write_usd` writes."""


def write_usd(
    path: str | os.PathLike,
    rig: Rig,
    mesh: Mesh,
    *,
    weights: tuple[np.ndarray, np.ndarray] | None = None,
    animation: JointAnimation | None = None,
    debug: bool = False,
    metadata: Mapping | None = None,
    up_axis: str | None = None,
    meters_per_unit: float | None = None,
    skinning_method: str = "classicLinear",
) -> Path:
    """Write a rigged, skinned mesh (and optionally its animation) as a UsdSkel stage.

    The SkelRoot ``/<name>`` (``name`` is ``mesh.name`` made a valid prim name) is the defaultPrim.
    Its ``Skeleton`` holds the rig's joints as path tokens (:func:`joint_paths`), the original names
    in ``jointNames``, ``bindTransforms`` (world) and ``restTransforms`` (local). Its ``Mesh`` is bound
    to the skeleton with vertex-interpolated ``skel:jointIndices`` / ``skel:jointWeights`` of
    ``elementSize`` N, normalised and sorted by weight (``UsdSkel.NormalizeWeights`` /
    ``UsdSkel.SortInfluences``), and an identity ``skel:geomBindTransform`` (the mesh is in bind pose).

    Args:
        path: Target file, ``.usda`` / ``.usdc`` / ``.usd``; its folder must exist. Written atomically.
        rig: The fitted rig, mesh units; ``bind_transforms`` must describe the mesh's pose.
        mesh: The mesh the rig was fitted into, written as triangles.
        weights: ``(joint_indices, joint_weights)``, both shape (V, N): int joint indices into the rig
            and float weights >= 0 (each row with a positive sum; normalised here). ``None`` binds
            every vertex rigidly to the joint driving its nearest bone, a placeholder for rigs
            written without a skinning step.
        animation: Local joint transforms per frame; written as ``Skeleton/Animation``, bound with
            ``skel:animationSource``, and sets the stage's start/end time codes and
            timeCodesPerSecond = framesPerSecond = ``animation.frames_per_second``.
        debug: Also write the geometric skeleton (``rig.geometric``) under ``/<name>/Debug`` with
            :func:`add_skeleton_debug_prims` (labels from ``rig.limb_nodes``) and make the mesh
            translucent. The debug prims are plain, unskinned Xform descendants.
        metadata: Written as the layer's ``customLayerData`` (e.g. ``{"rigwarp:skinning": ...}``);
            values may be numbers, strings, bools, lists of one of those, or nested mappings.
        up_axis: ``"Y"`` or ``"Z"``; ``None`` uses ``mesh.up_axis``.
        meters_per_unit: Stage scale; ``None`` uses ``mesh.meters_per_unit``, and 1.0 (metres)
            where the mesh does not know its units either.
        skinning_method: One of :data:`SKINNING_METHODS`. ``"dualQuaternion"`` is authored as
            ``skel:skinningMethod`` on every skinned mesh: it asks UsdSkel (and the tools that read
            it) for dual-quaternion skinning, which keeps a twisting joint's volume where linear
            blending collapses it ("candy wrapper"). ``"classicLinear"``, UsdSkel's fallback, is
            left unauthored.

    Returns:
        ``path``.

    Raises:
        InputError: If the suffix is not a USD one, the folder is missing, the skinning method is
            unknown, or the rig, mesh, weights or animation are malformed or do not match each other.
    """
    if skinning_method not in SKINNING_METHODS:
        raise InputError(f"skinning method must be one of {', '.join(SKINNING_METHODS)}, got {skinning_method!r}")
    target, vertices, _faces, checked = check_asset(path, USD_SUFFIXES, "USD", mesh, rig, weights, animation)
    tokens = joint_paths(rig.joint_names, np.asarray(rig.parents))
    # Without weights, a rigid placeholder binding, so a rig written without them still deforms.
    joint_indices, joint_weights = nearest_bone_weights(rig, mesh, influences=1) if checked is None else checked

    stage, root = _new_stage(mesh, UsdSkel.Root, up_axis, meters_per_unit, metadata)
    root_path = root.GetPath()

    skeleton = UsdSkel.Skeleton.Define(stage, root_path.AppendChild("Skeleton"))
    skeleton.CreateJointsAttr(Vt.TokenArray(tokens))
    skeleton.CreateJointNamesAttr(Vt.TokenArray([str(n) for n in rig.joint_names]))
    skeleton.CreateBindTransformsAttr(_matrices(rig.bind_transforms))
    skeleton.CreateRestTransformsAttr(_matrices(rig.rest_transforms))

    parts = split_parts(mesh)
    normals = vertex_normals(mesh)
    materials = []
    if mesh.materials:
        materials = _define_materials(
            stage, root_path.AppendChild("Materials"), mesh.materials, texture_files(mesh, target)
        )
    taken = {"Skeleton", "Materials", "Debug"}
    for part in parts:
        name = "Mesh" if len(parts) == 1 else _unique_name(_prim_name(part.name), taken)
        usd_mesh = _define_polygon_mesh(stage, root_path.AppendChild(name), vertices[part.vertex_ids], part)
        _write_primvars(usd_mesh, mesh, part, normals)
        if not mesh.materials and not mesh.color_sets:
            _set_color(usd_mesh, _MESH_COLOR, _INSPECT_MESH_OPACITY if debug else None)
        elif debug:
            usd_mesh.CreateDisplayOpacityPrimvar(UsdGeom.Tokens.constant).Set(Vt.FloatArray([_INSPECT_MESH_OPACITY]))
        _bind_materials(usd_mesh, part, materials)
        if not part.skinned:
            continue  # an unskinned prop of the source stays a static mesh in place, bound to no joint
        binding = UsdSkel.BindingAPI.Apply(usd_mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
        influence_count = joint_indices.shape[1]
        rows = part.vertex_ids
        flat_indices = Vt.IntArray.FromNumpy(np.ascontiguousarray(joint_indices[rows].ravel()))
        flat_weights = Vt.FloatArray.FromNumpy(np.ascontiguousarray(joint_weights[rows].ravel()))
        if not (
            UsdSkel.NormalizeWeights(flat_weights, influence_count)
            and UsdSkel.SortInfluences(flat_indices, flat_weights, influence_count)
        ):
            raise InputError("UsdSkel could not normalise or sort the joint weights")
        binding.CreateJointIndicesPrimvar(False, influence_count).Set(flat_indices)
        binding.CreateJointWeightsPrimvar(False, influence_count).Set(flat_weights)
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        if skinning_method != "classicLinear":
            binding.CreateSkinningMethodAttr().Set(skinning_method)

    if animation is not None:
        _define_animation(stage, skeleton, tokens, animation)

    if debug:
        if rig.geometric is None:
            warnings.warn("debug=True but the rig has no geometric skeleton; no debug prims written", stacklevel=2)
        else:
            add_skeleton_debug_prims(
                stage, str(root_path.AppendChild("Debug")), rig.geometric, labels=dict(rig.limb_nodes)
            )

    return _save_atomically(stage, target)


def _define_animation(
    stage: Usd.Stage, skeleton: UsdSkel.Skeleton, tokens: list[str], animation: JointAnimation
) -> UsdSkel.Animation:
    anim = UsdSkel.Animation.Define(stage, skeleton.GetPath().AppendChild("Animation"))
    anim.CreateJointsAttr(Vt.TokenArray(tokens))
    translations = np.asarray(animation.translations, dtype=np.float32)
    rotations = np.asarray(animation.rotations, dtype=np.float64)
    # Gf.Quatf's memory layout is (imaginary x, y, z, real w): the project's (x, y, z, w) order.
    rotations = (rotations / np.linalg.norm(rotations, axis=-1, keepdims=True)).astype(np.float32)
    scales = np.asarray(animation.scales, dtype=np.float16)
    translation_attr, rotation_attr, scale_attr = (
        anim.CreateTranslationsAttr(),
        anim.CreateRotationsAttr(),
        anim.CreateScalesAttr(),
    )
    start = int(animation.start_frame)
    for frame in range(animation.frame_count):
        time = Usd.TimeCode(start + frame)
        translation_attr.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(translations[frame])), time)
        rotation_attr.Set(Vt.QuatfArray.FromNumpy(np.ascontiguousarray(rotations[frame])), time)
        scale_attr.Set(Vt.Vec3hArray.FromNumpy(np.ascontiguousarray(scales[frame])), time)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + animation.frame_count - 1)
    stage.SetTimeCodesPerSecond(float(animation.frames_per_second))
    stage.SetFramesPerSecond(float(animation.frames_per_second))
    return anim


# ---------------------------------------------------------------------------------------------- inspection


def _check_labels(skeleton: GeometricSkeleton, labels: Mapping[str, int] | None) -> dict[int, str]:
    """End node id -> tag, after checking every labelled id is an end node."""
    by_node: dict[int, str] = {}
    for tag, node in (labels or {}).items():
        node = int(node)
        if not 0 <= node < skeleton.node_count or skeleton.kinds[node] != NodeKind.END:
            ends = skeleton.end_nodes.tolist()
            raise InputError(f"label {tag!r} names node {node}, which is not an end node; end nodes are {ends}")
        if node in by_node:
            raise InputError(f"labels {by_node[node]!r} and {tag!r} both name end node {node}")
        by_node[node] = str(tag)
    return by_node


def _define_node_sphere(
    stage: Usd.Stage, path: Sdf.Path, node: int, skeleton: GeometricSkeleton, radius: float, color
) -> UsdGeom.Sphere:
    sphere = UsdGeom.Sphere.Define(stage, path)
    sphere.CreateRadiusAttr(radius)
    sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-radius), Gf.Vec3f(radius)]))
    sphere.AddTranslateOp().Set(Gf.Vec3d(*skeleton.positions[node].tolist()))
    _set_color(sphere, color)
    prim = sphere.GetPrim()
    prim.CreateAttribute("rigwarp:nodeId", Sdf.ValueTypeNames.Int, custom=True).Set(int(node))
    prim.CreateAttribute("rigwarp:thickness", Sdf.ValueTypeNames.Double, custom=True).Set(
        float(skeleton.thickness[node])
    )
    return sphere


def add_skeleton_debug_prims(
    stage: Usd.Stage, parent_path: str, skeleton: GeometricSkeleton, *, labels: Mapping[str, int] | None = None
) -> None:
    """Add prims that show a geometric skeleton in usdview, for picking limbs by clicking.

    Under the Xform ``parent_path`` (created if missing):

    * ``Ends/end_<id>``: a red sphere (radius 1.5 voxels) per end node, so that a click in usdview
      shows the node id; labelled ends get a colour per tag and a ``rigwarp:label`` attribute (and
      customData entry) holding the tag. Every sphere carries ``rigwarp:nodeId`` and ``rigwarp:thickness``.
    * ``Connections/connection_<id>``: a larger blue sphere (radius 2.5 voxels) per connection node.
    * ``FlowNodes``: a PointInstancer of one Cube prototype (edge 0.6 voxels), one instance per flow node.
    * ``Tree``: linear BasisCurves, one two-point curve per parent -> child edge (width 0.35 voxels).

    Args:
        stage: The stage to add to.
        parent_path: Absolute prim path of the Xform that will hold the prims.
        skeleton: The geometric skeleton, mesh units.
        labels: Tag -> end node id (``{"head": 12, ...}``), as picked so far.

    Raises:
        InputError: If ``parent_path`` is not an absolute prim path or a label names a node that is
            not an end node.
    """
    parent = Sdf.Path(str(parent_path)) if Sdf.Path.IsValidPathString(str(parent_path)) else Sdf.Path.emptyPath
    if not (parent.IsAbsolutePath() and parent.IsPrimPath()):
        raise InputError(f"parent_path must be an absolute prim path like '/Debug', got {parent_path!r}")
    by_node = _check_labels(skeleton, labels)
    UsdGeom.Xform.Define(stage, parent)
    voxel = float(skeleton.voxel_length)
    positions = np.asarray(skeleton.positions, dtype=np.float64)

    ends = parent.AppendChild("Ends")
    UsdGeom.Scope.Define(stage, ends)
    for node in skeleton.end_nodes.tolist():
        tag = by_node.get(node)
        color = _END_COLOR if tag is None else _LABEL_COLORS.get(tag, _OTHER_LABEL_COLOR)
        sphere = _define_node_sphere(
            stage, ends.AppendChild(f"end_{node}"), node, skeleton, _END_RADIUS_VOXELS * voxel, color
        )
        if tag is not None:
            prim = sphere.GetPrim()
            prim.CreateAttribute("rigwarp:label", Sdf.ValueTypeNames.String, custom=True).Set(tag)
            prim.SetCustomDataByKey("rigwarp:label", tag)

    connections = parent.AppendChild("Connections")
    UsdGeom.Scope.Define(stage, connections)
    for node in skeleton.connection_nodes.tolist():
        _define_node_sphere(
            stage,
            connections.AppendChild(f"connection_{node}"),
            node,
            skeleton,
            _CONNECTION_RADIUS_VOXELS * voxel,
            _CONNECTION_COLOR,
        )

    flow_nodes = np.flatnonzero(np.asarray(skeleton.kinds) == NodeKind.FLOW)
    instancer = UsdGeom.PointInstancer.Define(stage, parent.AppendChild("FlowNodes"))
    # Prototypes beneath their instancer are drawn only through it.
    cube = UsdGeom.Cube.Define(stage, instancer.GetPath().AppendChild("Prototypes").AppendChild("Cube"))
    half = 0.5 * _FLOW_CUBE_VOXELS * voxel
    cube.CreateSizeAttr(2.0 * half)
    cube.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-half), Gf.Vec3f(half)]))
    _set_color(cube, _FLOW_COLOR)
    instancer.CreatePrototypesRel().SetTargets([cube.GetPath()])
    instancer.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(np.zeros(len(flow_nodes), dtype=np.int32)))
    instancer.CreatePositionsAttr(
        Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(positions[flow_nodes], dtype=np.float32))
    )
    instancer.GetPrim().CreateAttribute("rigwarp:nodeIds", Sdf.ValueTypeNames.IntArray, custom=True).Set(
        Vt.IntArray.FromNumpy(flow_nodes.astype(np.int32))
    )
    if len(flow_nodes):
        _author_extent(instancer)

    children = np.flatnonzero(np.asarray(skeleton.parents) >= 0)
    curves = UsdGeom.BasisCurves.Define(stage, parent.AppendChild("Tree"))
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(children), 2, dtype=np.int32)))
    edge_points = np.stack([positions[skeleton.parents[children]], positions[children]], axis=1).reshape(-1, 3)
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(edge_points, dtype=np.float32)))
    curves.CreateWidthsAttr(Vt.FloatArray([_CURVE_WIDTH_VOXELS * voxel]))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    _set_color(curves, _CURVE_COLOR)
    if len(children):
        _author_extent(curves)


def write_inspect_stage(
    path: str | os.PathLike,
    mesh: Mesh,
    skeleton: GeometricSkeleton,
    *,
    labels: Mapping[str, int] | None = None,
    up_axis: str | None = None,
    meters_per_unit: float | None = None,
) -> Path:
    """Write the stage used to pick limbs in usdview: the translucent mesh and its geometric skeleton.

    ``/<name>`` (an Xform, the defaultPrim) holds ``Mesh``, a plain unskinned UsdGeom.Mesh with
    ``primvars:displayOpacity`` 0.3, and ``Skeleton``, the prims of :func:`add_skeleton_debug_prims`
    (clicking an ``end_<id>`` sphere shows the end node id to tag).

    Args:
        path: Target file, ``.usda`` / ``.usdc`` / ``.usd``; its folder must exist. Written atomically.
        mesh: The mesh, mesh units.
        skeleton: Its geometric skeleton, mesh units.
        labels: Tag -> end node id of the ends picked so far.
        up_axis: ``"Y"`` or ``"Z"``; ``None`` uses ``mesh.up_axis``.
        meters_per_unit: Stage scale; ``None`` uses ``mesh.meters_per_unit``, else 1.0.

    Returns:
        ``path``.

    Raises:
        InputError: If the suffix is not a USD one, the folder is missing, the mesh is malformed or
            a label names a node that is not an end node.
    """
    target = check_output_path(path, USD_SUFFIXES, "USD")
    vertices, faces = check_mesh(mesh)
    stage, root = _new_stage(mesh, UsdGeom.Xform, up_axis, meters_per_unit, None)
    root_path = root.GetPath()
    usd_mesh = _define_mesh(stage, str(root_path.AppendChild("Mesh")), vertices, faces)
    _set_color(usd_mesh, _MESH_COLOR, _INSPECT_MESH_OPACITY)
    add_skeleton_debug_prims(stage, str(root_path.AppendChild("Skeleton")), skeleton, labels=labels)
    return _save_atomically(stage, target)
