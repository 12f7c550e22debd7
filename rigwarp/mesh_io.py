"""Reading triangle meshes from files: OBJ, PLY, STL, OFF, glTF/GLB (via trimesh) and USD.

OBJ and glTF/GLB are read by rigwarp itself so that the asset survives to the writers: polygons,
UV sets, normals, vertex colours, materials with their textures and the source's parts (OBJ groups,
glTF mesh nodes, USD Mesh prims) ride along on the :class:`~rigwarp.types.Mesh`, while the stages
see the merged triangles only. Where that reader meets anything it does not expect, the file is
read by the plain trimesh path instead (geometry only), whose checks name the bad line.

Edge facts of a mesh (welding, holes, winding) are in :mod:`rigwarp.mesh_topology`.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from .errors import InputError
from .types import Material, Mesh, MeshPart, Primvar, Texture
from .writing import fan_triangles, smooth_normals

__all__ = [
    "HELPER_GROUP_PATTERNS",
    "MESH_SUFFIXES",
    "as_mesh",
    "load_mesh",
    "open_usd_stage",
]

_TRIMESH_SUFFIXES = {".obj", ".ply", ".stl", ".off", ".glb", ".gltf"}
_USD_SUFFIXES = {".usd", ".usda", ".usdc", ".usdz"}
MESH_SUFFIXES = tuple(sorted(_TRIMESH_SUFFIXES | _USD_SUFFIXES))

HELPER_GROUP_PATTERNS = ("helper-*", "joint-*")
"""Group names of proxy geometry left out by default: MakeHuman's fitting helpers (``helper-skirt``,
``helper-tights``, hair, eyelashes...) and its 125 ``joint-*`` marker cubes. They are not the body:
the skirt helper alone fuses the legs, putting the hips at the knees."""


def load_mesh(
    path: str | os.PathLike,
    *,
    groups: list[str] | tuple[str, ...] | None = None,
    exclude_groups: list[str] | tuple[str, ...] | None = None,
) -> Mesh:
    """Read a triangle mesh; every component of the file is kept, helper groups excepted.

    glTF/GLB: all primitives are merged with their node transforms applied; each mesh node is a
    part; skins and animations are ignored. USD: every ``UsdGeom.Mesh`` on the stage is
    triangulated (fan) and placed with its world transform. OBJ: each group (``g``, else ``o``) is a
    part; groups named like :data:`HELPER_GROUP_PATTERNS` are left out, and so are groups with no
    vertex shared with the largest group that lie inside it (left out of ``faces`` only, so the
    extraction does not see them, but written with the rest); each left-out group is named in one
    warning. Polygons of other formats are triangulated by trimesh.

    Args:
        path: File with one of the suffixes in :data:`MESH_SUFFIXES`.
        groups: Keep only the parts (OBJ groups, glTF mesh nodes or meshes, USD prim names) matching
            one of these names or shell patterns (``"body"``, ``"helper-*"``); turns off the
            automatic helper detection.
        exclude_groups: Leave out the parts matching one of these names or patterns.

    Returns:
        The mesh in the file's units, vertices (V, 3) float64 and faces (F, 3) int64, with the
        asset's polygons, UVs, normals, colours, materials and parts where the reader keeps them.

    Raises:
        InputError: If the file is missing or unreadable, of an unknown format, holds no
            triangles (or none in the chosen groups), has out-of-range indices, non-finite
            coordinates, or zero extent.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such mesh file")
    suffix = path.suffix.lower()
    asset = None
    if suffix in _USD_SUFFIXES:
        vertices, faces, up_axis, meters_per_unit, asset = _read_usd(path)
    elif suffix in _TRIMESH_SUFFIXES:
        up_axis, meters_per_unit = "Y", None
        asset = _read_asset(path)
        if asset is None:
            vertices, faces = _read_trimesh(path)
    else:
        raise InputError(
            f"{path}: unknown mesh format {suffix or '(no suffix)'!r}; use one of {', '.join(MESH_SUFFIXES)}"
        )
    if asset is not None:
        asset = _choose_parts(asset, path, groups, exclude_groups, detect_helpers=suffix == ".obj")
        vertices, faces = asset.pop("vertices"), asset.pop("faces")
    elif groups or exclude_groups:
        warnings.warn(f"{path}: the file has no groups to choose from; --groups/--exclude-groups ignored", stacklevel=2)
    mesh = as_mesh(vertices, faces, name=path.stem, up_axis=up_axis, meters_per_unit=meters_per_unit, source=path)
    return dataclasses.replace(mesh, **asset) if asset else mesh


def as_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    name: str = "mesh",
    up_axis: str = "Y",
    meters_per_unit: float | None = None,
    source: str | os.PathLike | None = None,
) -> Mesh:
    """Check arrays and wrap them as a :class:`Mesh`.

    Args:
        vertices [mesh units]: Shape (V, 3), any real dtype.
        faces: Shape (F, 3), integer indices into ``vertices``.
        source: Where the arrays came from, for messages.

    Raises:
        InputError: If shapes, indices or coordinates are invalid, or the mesh has zero extent.
    """
    where = f"{source}: " if source is not None else ""
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(f"{where}vertices must have shape (V, 3), got {vertices.shape}")
    if faces.size == 0:
        raise InputError(f"{where}the mesh has no triangles (a point cloud or an empty file?)")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"{where}faces must have shape (F, 3), got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise InputError(f"{where}face indices must be integers, got dtype {faces.dtype}")
    faces = faces.astype(np.int64)
    bad = np.flatnonzero((faces < 0).any(axis=1) | (faces >= len(vertices)).any(axis=1))
    if len(bad):
        raise InputError(
            f"{where}triangle {bad[0]} has vertex index {faces[bad[0]].tolist()} outside 0..{len(vertices) - 1} "
            f"({len(bad)} such triangles)"
        )
    vertices = vertices.astype(np.float64)
    finite = np.isfinite(vertices).all(axis=1)
    if not finite[np.unique(faces)].all():
        first = int(np.flatnonzero(~finite)[0])
        raise InputError(f"{where}vertex {first} has a non-finite coordinate {vertices[first].tolist()}")
    mesh = Mesh(vertices=vertices, faces=faces, name=name, up_axis=up_axis, meters_per_unit=meters_per_unit)
    if not mesh.extent > 0:
        raise InputError(f"{where}all vertices coincide: the mesh has zero extent")
    return mesh


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    suffix = path.suffix.lower()
    # trimesh accepts some broken files silently (OBJ index 0, PLY counts that disagree with the
    # data) and names no line where it fails. The PLY header check is cheap and runs first; the OBJ
    # line scan is slow (seconds per million faces), so it runs only where trimesh failed or the
    # file has what trimesh would misread, to name the first bad line.
    if suffix == ".ply":
        _check_ply(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        if suffix == ".obj":
            _check_obj(path)
        detail = " ".join(str(exc).split()) or type(exc).__name__
        if suffix == ".ply" and "unexpected length" in detail:
            detail = "the binary data is shorter or longer than the header's element counts declare (truncated?)"
        raise InputError(f"{path}: cannot read the file as {suffix[1:].upper()}: {detail}") from None
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InputError(f"{path}: the file holds no mesh")
        try:
            loaded = loaded.to_geometry()
        except Exception as exc:
            raise InputError(f"{path}: cannot merge the file's meshes: {exc}") from None
    if suffix == ".obj" and (not isinstance(loaded, trimesh.Trimesh) or _obj_looks_misread(path, loaded)):
        _check_obj(path)
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{path}: the file holds no triangles (found {type(loaded).__name__})")
    return np.asarray(loaded.vertices), np.asarray(loaded.faces)


# Bytes of OBJ face lines mapped to classes: whitespace -> " ", "/" kept, zero and signs -> "0",
# newline kept, everything else -> "x"; a face corner with vertex index 0 is then " 0...0" before
# " ", "/" or a newline, and one with no vertex index " /".
_ZERO_CLASSES = bytes(
    32 if c in b" \t\r" else 47 if c == 47 else 48 if c in b"0+-" else 10 if c == 10 else 120 for c in range(256)
)


def _obj_may_have_zero_index(data: bytes) -> bool:
    """Whether a face line of ``data`` references vertex 0 or none (trimesh reads them as other vertices).

    Uses only C-speed bytes operations after one pass that picks the face lines (about 1 s per
    million faces), so it can run on every file.
    """
    faces = b"\n".join(
        line for line in data.split(b"\n") if line[:2] in (b"f ", b"f\t") or line.lstrip()[:2] in (b"f ", b"f\t")
    )
    if not faces:
        return False
    classes = b" " + faces.translate(_ZERO_CLASSES) + b"\n"
    while b"00" in classes:
        classes = classes.replace(b"00", b"0")
    return any(pattern in classes for pattern in (b" 0 ", b" 0\n", b" 0/", b" /"))


def _obj_looks_misread(path: Path, loaded) -> bool:
    """Whether trimesh's OBJ result may hide a malformed line: an index 0, or vertices not (V, 3)."""
    vertices = np.asarray(loaded.vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(loaded.faces) == 0:
        return True
    if not np.isfinite(vertices).all():
        return True
    try:
        return _obj_may_have_zero_index(path.read_bytes())
    except OSError:
        return False


_OBJ_VERTEX_INDEX = re.compile(rb"^[+-]?\d+$")


def _check_obj(path: Path) -> None:
    """Raise an :class:`InputError` naming the first malformed ``v`` or ``f`` line of an OBJ file.

    Checks: a vertex has at least three finite numbers; a face has at least three corners whose
    vertex index is a non-zero integer (1-based, negative = relative to the vertices so far) that
    names an existing vertex. Other statements (``vt``, ``vn``, ``o``, ``g``, ``usemtl``...) are
    left to trimesh.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    vertex_count = 0
    forward: tuple[int, int] | None = None  # (line, index) of the largest positive index seen
    for number, raw in enumerate(data.split(b"\n"), start=1):
        line = raw.strip()
        if not line or line[:1] == b"#":
            continue
        head, _, rest = line.partition(b" ") if b" " in line else line.partition(b"\t")
        if head == b"v":
            values = rest.split()
            if len(values) < 3:
                raise InputError(f"{path}:{number}: vertex needs 3 coordinates, found {len(values)}")
            for token in values[:3]:
                try:
                    ok = math.isfinite(float(token))
                except ValueError:
                    ok = False
                if not ok:
                    raise InputError(f"{path}:{number}: vertex coordinate {_show(token)} is non-finite or not a number")
            vertex_count += 1
        elif head == b"f":
            corners = rest.split()
            if len(corners) < 3:
                raise InputError(f"{path}:{number}: a face needs at least 3 vertices, found {len(corners)}")
            for corner in corners:
                token = corner.split(b"/", 1)[0]
                if not _OBJ_VERTEX_INDEX.match(token):
                    raise InputError(f"{path}:{number}: face vertex {_show(corner)} is not an integer index")
                index = int(token)
                if index == 0:
                    raise InputError(f"{path}:{number}: face vertex index 0 is invalid (OBJ indices start at 1)")
                if index < 0 and -index > vertex_count:
                    raise InputError(
                        f"{path}:{number}: relative face vertex index {index} reaches before the first vertex "
                        f"({vertex_count} defined so far)"
                    )
                if index > 0 and (forward is None or index > forward[1]):
                    forward = (number, index)
    if forward is not None and forward[1] > vertex_count:
        raise InputError(
            f"{path}:{forward[0]}: face vertex index {forward[1]} is out of range: the file has {vertex_count} vertices"
        )


def _check_ply(path: Path) -> None:
    """Raise an :class:`InputError` naming the header line or element where a PLY file is malformed.

    The header must start with ``ply`` and hold ``format`` and ``end_header``; each ``element``
    needs a non-negative count. An ASCII body must hold exactly one line per declared element,
    and in an element whose only list property is the last one (``element face`` with
    ``property list uchar int vertex_indices``), each line's list length must match its values.
    A binary body is left to trimesh, which checks its length.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    end = head.find(b"end_header")
    lines = head[: end if end >= 0 else len(head)].decode("latin-1").splitlines()
    if not lines or lines[0].strip() != "ply":
        raise InputError(f"{path}:1: not a PLY file: the first line must be 'ply'")
    if end < 0:
        raise InputError(f"{path}: the PLY header has no 'end_header' line (truncated or not a PLY file?)")
    fmt = None
    elements: list[list] = []  # [name, count, header line, scalar property count, has trailing list, list count]
    for number, text in enumerate(lines[1:], start=2):
        words = text.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1] if len(words) > 1 else ""
        elif words[0] == "element":
            if len(words) != 3 or not (words[2].isascii() and words[2].isdigit()):
                raise InputError(f"{path}:{number}: 'element' needs a name and a non-negative count, found {text!r}")
            elements.append([words[1], int(words[2]), number, 0, False, 0])
        elif words[0] == "property":
            if not elements:
                raise InputError(f"{path}:{number}: 'property' before any 'element'")
            if len(words) >= 2 and words[1] == "list":
                elements[-1][5] += 1
                elements[-1][4] = True
            else:
                if elements[-1][4]:
                    elements[-1][4] = False  # a scalar after the list: line lengths are not checked
                elements[-1][3] += 1
        else:
            raise InputError(f"{path}:{number}: unknown PLY header line {text!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"{path}: PLY format must be ascii, binary_little_endian or binary_big_endian, got {fmt!r}")
    if fmt != "ascii":
        return
    header_lines = len(lines) + 1
    body = path.read_bytes()[end + len(b"end_header") :].split(b"\n")[1:]
    rows = [(number, row.split()) for number, row in enumerate(body, start=header_lines + 1) if row.strip()]
    declared = sum(e[1] for e in elements)
    if len(rows) != declared:
        counts = ", ".join(f"{e[1]} {e[0]}" for e in elements)
        raise InputError(
            f"{path}: the header declares {declared} element lines ({counts}) but the body has {len(rows)}"
            + (" (truncated?)" if len(rows) < declared else "")
        )
    at = 0
    for name, count, _line, scalars, trailing_list, list_count in elements:
        if trailing_list and list_count == 1:
            for index in range(count):
                number, values = rows[at + index]
                size = values[scalars] if len(values) > scalars else b""
                if not size.isdigit() or len(values) != scalars + 1 + int(size):
                    raise InputError(
                        f"{path}:{number}: element {name} {index}: the list says {_show(size)} values but the line "
                        f"has {max(len(values) - scalars - 1, 0)}"
                    )
        at += count


def _show(token: bytes) -> str:
    return repr(token.decode("utf-8", "replace")[:40])


def _usd_error_text(exc: Exception) -> str:
    """The first quoted message of a pxr error, on one line, without pxr's internal namespace."""
    try:
        text = str(exc)
    except UnicodeDecodeError:  # pxr's message quotes the file's bytes, which need not be UTF-8
        return "the file holds bytes that are not UTF-8 text"
    quoted = re.findall(r" : '(.*?)'\s*(?:\n|$)", text, flags=re.S)
    message = quoted[0] if quoted else text
    message = re.sub(r"pxrInternal_v[\d_]+__pxrReserved__(?:::|_)", "", message)
    return " ".join(message.split()) or type(exc).__name__


def open_usd_stage(path: str | os.PathLike):
    """Open a USD file for reading, or raise one :class:`InputError` line saying why it cannot be.

    Every USD reader of rigwarp (meshes, skeletons, pictures) opens its file here, so a missing or
    unparsable file gets the same message, stripped of pxr's internal names.
    """
    from pxr import Usd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such USD file")
    if path.suffix.lower() not in _USD_SUFFIXES:
        raise InputError(f"{path}: not a USD file; give one ending in {', '.join(sorted(_USD_SUFFIXES))}")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as exc:  # pxr raises Tf.ErrorException, not a stable type
        raise InputError(f"{path}: cannot open the USD stage: {_usd_error_text(exc)}") from None
    if stage is None:
        raise InputError(f"{path}: cannot open the USD stage")
    return stage


def _read_usd(path: Path) -> tuple[None, None, str, float | None, dict]:
    """Every UsdGeom.Mesh of the stage in world space, as an asset: one part per prim, its polygons,
    its UV primvars (``texCoord2f``) and normals per corner (faceVarying, whatever the source's
    interpolation, so that prims of different kinds merge), displayColor per vertex where authored so."""
    from pxr import Tf

    stage = open_usd_stage(path)
    try:
        return _read_usd_stage(path, stage)
    except Tf.ErrorException as exc:  # a corrupt value in a crate file fails only when it is read
        raise InputError(f"{path}: cannot read the USD stage: {_usd_error_text(exc)}") from None
    except InputError as exc:
        if str(path) in str(exc):
            raise
        raise InputError(f"{path}: {exc}") from None  # the value helpers below do not know the file


def _usd_array(value, width: int | None, what, dtype=np.float64) -> np.ndarray:
    """A Vt array value as numpy, shape (N,) (``width`` None) or (N, width).

    Raises:
        InputError: Naming ``what`` (an attribute or its path), where the value is not an array of
            numbers of that shape: a layer may give an attribute any type name, even an unknown one.
    """
    try:
        array = np.asarray(value, dtype)
    except (TypeError, ValueError):
        array = None
    shaped = array is not None and (array.ndim == 1 if width is None else array.ndim == 2 and array.shape[1] == width)
    if not shaped:
        kind = "numbers" if width is None else f"{width}-vectors"
        raise InputError(f"{what} does not hold an array of {kind} (got a {type(value).__name__})")
    return array


def _read_usd_stage(path: Path, stage) -> tuple[None, None, str, float | None, dict]:
    from pxr import Usd, UsdGeom

    vertices_list, counts_list, corners_list, parts, offset, polygon_at = [], [], [], [], 0, 0
    corner_values: dict[str, list] = {}  # primvar name -> per prim (C_prim, k) or None
    normal_values, color_values = [], []
    time = Usd.TimeCode.Default()
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        mesh = UsdGeom.Mesh(prim)
        arrays = _usd_mesh_arrays(path, prim, mesh, time)
        if arrays is None:
            continue
        points, counts, indices, world = arrays
        prim_index = len(vertices_list)
        api = UsdGeom.PrimvarsAPI(prim)
        for name, values in _usd_uv_values(api, indices, counts, time):
            corner_values.setdefault(name, [None] * prim_index)
            corner_values[name].append(values)
        for table in corner_values.values():
            table.extend([None] * (prim_index + 1 - len(table)))
        normal_values.append(_usd_normals(mesh, api, points, counts, indices, world, time))
        color_values.append(_usd_vertex_colors(mesh, points, time))
        vertices_list.append(points)
        counts_list.append(counts)
        corners_list.append(indices + offset)
        parts.append(MeshPart(prim.GetName(), np.arange(polygon_at, polygon_at + len(counts), dtype=np.int64)))
        offset += len(points)
        polygon_at += len(counts)
    if not vertices_list:
        raise InputError(f"{path}: the stage holds no UsdGeom.Mesh with triangles")
    up_axis = str(UsdGeom.GetStageUpAxis(stage))
    if up_axis not in ("Y", "Z"):
        raise InputError(f"{path}: the stage's upAxis is {up_axis!r}; USD allows 'Y' or 'Z'")
    meters = UsdGeom.GetStageMetersPerUnit(stage) if stage.HasAuthoredMetadata("metersPerUnit") else None
    corner_total = sum(len(c) for c in corners_list)

    def merged(tables: list, width: int) -> Primvar:
        values = np.concatenate(
            [t if t is not None else np.zeros((len(c), width)) for t, c in zip(tables, corners_list, strict=True)]
        )
        return Primvar(values, "faceVarying", np.arange(corner_total, dtype=np.int64))

    color_sets = {}
    if all(c is not None for c in color_values):
        color_sets["displayColor"] = Primvar(np.concatenate(color_values), "vertex")
    asset = dict(
        vertices=np.concatenate(vertices_list),
        polygon_counts=np.concatenate(counts_list),
        polygon_indices=np.concatenate(corners_list),
        uv_sets={name: merged(tables, 2) for name, tables in corner_values.items()},
        normals=merged(normal_values, 3) if any(n is not None for n in normal_values) else None,
        color_sets=color_sets,
        materials=(),
        polygon_materials=None,
        parts=tuple(parts),
    )
    return None, None, up_axis, meters, asset


def _usd_mesh_arrays(path: Path, prim, mesh, time) -> tuple[np.ndarray, ...] | None:
    """A mesh prim's world points (V,3), counts (F,), indices (C,) and Gf world matrix (4,4), or None if empty."""
    from pxr import UsdGeom

    points = mesh.GetPointsAttr().Get(time)
    counts = mesh.GetFaceVertexCountsAttr().Get(time)
    indices = mesh.GetFaceVertexIndicesAttr().Get(time)
    if not points or not counts or not indices:
        return None
    points = _usd_array(points, 3, mesh.GetPointsAttr().GetPath())
    counts = _usd_array(counts, None, mesh.GetFaceVertexCountsAttr().GetPath(), np.int64)
    indices = _usd_array(indices, None, mesh.GetFaceVertexIndicesAttr().GetPath(), np.int64)
    if counts.sum() != len(indices) or (counts < 3).any():
        raise InputError(f"{path}: {prim.GetPath()}: faceVertexCounts do not match faceVertexIndices")
    if indices.min() < 0 or indices.max() >= len(points):
        raise InputError(f"{path}: {prim.GetPath()}: a face vertex index is outside 0..{len(points) - 1}")
    world = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time), dtype=np.float64)
    points = points @ world[:3, :3] + world[3, :3]  # Gf matrices act on row vectors
    return points, counts, indices, world


def _usd_uv_values(api, indices: np.ndarray, counts: np.ndarray, time) -> list[tuple[str, np.ndarray]]:
    """(name, values per corner (C,2)) of each UV primvar (texCoord2f or float2) of a prim, in prim order."""
    from pxr import Sdf

    found = []
    for primvar in api.GetPrimvars():
        if primvar.GetTypeName() not in (Sdf.ValueTypeNames.TexCoord2fArray, Sdf.ValueTypeNames.Float2Array):
            continue
        values = _usd_corner_values(primvar, indices, counts, time, 2)
        if values is not None:
            found.append((primvar.GetPrimvarName(), values))
    return found


def _usd_normals(mesh, api, points, counts, indices, world, time) -> np.ndarray | None:
    """A mesh prim's unit world normals per corner (C,3), from the normals primvar or attribute, or None."""
    normals = None
    normals_primvar = api.GetPrimvar("normals")
    if normals_primvar and normals_primvar.HasAuthoredValue():
        normals = _usd_corner_values(normals_primvar, indices, counts, time, 3)
    elif mesh.GetNormalsAttr().HasAuthoredValue():
        raw = _usd_array(mesh.GetNormalsAttr().Get(time), 3, mesh.GetNormalsAttr().GetPath())
        interp = mesh.GetNormalsInterpolation()
        normals = (
            raw[indices]
            if interp in ("vertex", "varying") and len(raw) == len(points)
            else (raw if interp == "faceVarying" and len(raw) == len(indices) else None)
        )
    if normals is not None:
        normals = normals @ np.linalg.inv(world[:3, :3])  # row vectors: n' = n M^-T
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
    return normals


def _usd_vertex_colors(mesh, points: np.ndarray, time) -> np.ndarray | None:
    """A mesh prim's displayColor per vertex (V,3) where authored per vertex, else None."""
    color = mesh.GetDisplayColorPrimvar()
    if color and color.HasAuthoredValue() and color.GetInterpolation() in ("vertex", "varying"):
        raw = color.ComputeFlattened(time)
        values = None if raw is None else _usd_array(raw, 3, color.GetAttr().GetPath())
        if values is not None and len(values) == len(points):
            return values
    return None


def _usd_corner_values(primvar, indices: np.ndarray, counts: np.ndarray, time, width: int) -> np.ndarray | None:
    """A primvar's values per face corner (C, width), or ``None`` for interpolations that carry none per corner."""
    raw = primvar.ComputeFlattened(time)
    if raw is None:
        return None
    values = _usd_array(raw, width, primvar.GetAttr().GetPath())
    interpolation = primvar.GetInterpolation()
    if interpolation == "faceVarying" and len(values) == len(indices):
        return values
    if interpolation in ("vertex", "varying") and len(values) > indices.max():
        return values[indices]
    if interpolation == "uniform" and len(values) == len(counts):
        return np.repeat(values, counts, axis=0)
    return None


# ---------------------------------------------------------------------------------------------- the asset

# An "asset" is a dict of the Mesh's asset fields plus "vertices" and "extract" (P,) bool, polygons
# whose triangles go to ``faces``; readers fill it, _choose_parts filters it and builds ``faces``.


class _Unexpected(Exception):
    """The asset reader met something it does not handle; the plain trimesh path reads the file."""


def _read_asset(path: Path) -> dict | None:
    """The OBJ or glTF asset of ``path``, or ``None`` where the plain path must read it (other formats,
    or a file the asset reader does not understand: the plain path then names what is wrong)."""
    suffix = path.suffix.lower()
    reader = {".obj": _read_obj_asset, ".glb": _read_gltf_asset, ".gltf": _read_gltf_asset}.get(suffix)
    if reader is None:
        return None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            asset = reader(path)
    except (
        _Unexpected,
        InputError,
        ValueError,
        TypeError,
        KeyError,
        IndexError,
        OverflowError,
        OSError,
        AttributeError,
        MemoryError,
        UnicodeDecodeError,
    ):
        return None  # warnings of a failed read are dropped with it
    except Exception:  # pygltflib and json raise assorted types on malformed files
        return None
    for item in caught:
        warnings.warn(item.message, stacklevel=4)
    return asset


def _matches(name: str, patterns) -> bool:
    return any(fnmatch.fnmatchcase(name, p) or name == p for p in patterns)


def _choose_parts(asset: dict, path: Path, groups, exclude_groups, *, detect_helpers: bool) -> dict:
    """Drop the parts not wanted (helpers, ``exclude_groups``, outside ``groups``), compact the
    vertices to those kept, and build the extraction's triangles. Warns once, naming the groups left out."""
    parts: list[MeshPart] = list(asset["parts"])
    names = [p.name for p in parts]
    if groups:
        missing = [g for g in groups if not any(_matches(n, [g]) for n in names)]
        if missing:
            raise InputError(
                f"{path}: no group matches {', '.join(map(repr, missing))}; the file's groups are "
                f"{', '.join(sorted(set(names))[:40])}"
            )
        dropped = [p for p in parts if not _matches(p.name, groups)]
    else:
        dropped = [p for p in parts if detect_helpers and _matches(p.name, HELPER_GROUP_PATTERNS)]
    if exclude_groups:
        dropped += [p for p in parts if _matches(p.name, exclude_groups) and p not in dropped]
    kept = [p for p in parts if all(p is not d for d in dropped)]
    if not kept:
        raise InputError(
            f"{path}: every group was left out ({', '.join(sorted(set(names))[:40])}); choose with --groups"
        )
    counts, corners = asset["polygon_counts"], asset["polygon_indices"]
    extract = np.ones(len(counts), bool)
    inside = _inside_groups(asset["vertices"], counts, corners, kept) if detect_helpers and not groups else []
    reported = [p for p in dropped if not groups or _matches(p.name, exclude_groups or ())]
    if reported:  # parts outside an explicit --groups were asked for: no warning
        shown = sorted({p.name for p in reported})
        listed = ", ".join(_compress_names(shown))
        warnings.warn(
            f"{path}: left out {len(shown)} helper/excluded groups: {listed} (choose with --groups)", stacklevel=3
        )
    if inside:
        for part in inside:
            extract[part.polygons] = False
        warnings.warn(
            f"{path}: groups {', '.join(p.name for p in inside)} are apart from and inside the body: left out of the "
            "skeleton extraction, written with the rest",
            stacklevel=3,
        )
    # Compact: keep the polygons of the kept parts, in part order, and the vertices they use.
    keep_polygons = np.concatenate([p.polygons for p in kept]).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    new_counts = counts[keep_polygons]
    # Corner ids of the kept polygons, in order: each polygon's start repeated, plus 0..count-1.
    local = np.arange(int(new_counts.sum())) - np.repeat(np.cumsum(new_counts) - new_counts, new_counts)
    corner_ids = np.repeat(starts[keep_polygons], new_counts) + local
    old_corners = corners[corner_ids]
    used, new_corners = np.unique(old_corners, return_inverse=True)
    renumber = np.full((len(keep_polygons) and int(keep_polygons.max()) + 1) or 1, -1, np.int64)
    renumber[keep_polygons] = np.arange(len(keep_polygons))
    new_parts, at = [], 0
    for part in kept:
        new_parts.append(MeshPart(part.name, np.arange(at, at + len(part.polygons), dtype=np.int64), part.skinned))
        at += len(part.polygons)

    def primvar(pv: Primvar) -> Primvar:
        if pv.interpolation == "vertex":
            return Primvar(pv.values[used], "vertex")
        return Primvar(pv.values, "faceVarying", np.asarray(pv.indices, np.int64)[corner_ids])

    triangles = fan_triangles(new_counts)
    tri_polygon = np.repeat(np.arange(len(new_counts)), np.maximum(np.asarray(new_counts, np.int64) - 2, 0))
    faces = new_corners[triangles].reshape(-1, 3)
    faces = faces[extract[keep_polygons][tri_polygon]] if not extract.all() else faces
    materials = asset.get("polygon_materials")
    return dict(
        vertices=asset["vertices"][used],
        faces=faces,
        polygon_counts=new_counts,
        polygon_indices=new_corners.astype(np.int64),
        uv_sets={k: primvar(v) for k, v in asset["uv_sets"].items()},
        normals=None if asset.get("normals") is None else primvar(asset["normals"]),
        color_sets={k: primvar(v) for k, v in asset["color_sets"].items()},
        materials=tuple(asset["materials"]),
        polygon_materials=None if materials is None else np.asarray(materials, np.int64)[keep_polygons],
        parts=tuple(new_parts),
        excluded_groups=tuple(sorted({p.name for p in dropped})),
    )


def _compress_names(names: list[str]) -> list[str]:
    """``joint-a, joint-b, ...`` shown as ``joint-* (125)`` so that the warning stays one readable line."""
    out, by_prefix = [], {}
    for name in names:
        by_prefix.setdefault(name.split("-")[0] if "-" in name else name, []).append(name)
    for prefix, members in by_prefix.items():
        out.extend(members if len(members) <= 3 else [f"{prefix}-* ({len(members)}: {members[0]}, ...)"])
    return out


def _winding_numbers(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013) of points (n, 3) for triangles (F, 3, 3): ~1 inside."""
    out = np.zeros(len(points))
    for start in range(0, len(points), 64):
        a = triangles[None, :, 0] - points[start : start + 64, None]
        b = triangles[None, :, 1] - points[start : start + 64, None]
        c = triangles[None, :, 2] - points[start : start + 64, None]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("...i,...i", a, np.cross(b, c))
        div = (
            la * lb * lc
            + np.einsum("...i,...i", a, b) * lc
            + np.einsum("...i,...i", b, c) * la
            + np.einsum("...i,...i", c, a) * lb
        )
        out[start : start + 64] = np.arctan2(det, div).sum(axis=1) / (2 * np.pi)
    return out


def _inside_groups(vertices, counts, corners, parts: list[MeshPart]) -> list[MeshPart]:
    """Parts that share no vertex with the largest part and lie inside it (winding number > 0.5 at
    90 % of a sample of their vertices): helper or inner geometry the skeleton should not see."""
    if len(parts) < 2:
        return []
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

    def part_vertices(part):
        return np.unique(np.concatenate([corners[starts[i] : starts[i] + counts[i]] for i in part.polygons.tolist()]))

    body = max(parts, key=lambda p: len(p.polygons))
    body_vertices = part_vertices(body)
    triangles = fan_triangles(counts[body.polygons])
    flat = np.concatenate([corners[starts[i] : starts[i] + counts[i]] for i in body.polygons.tolist()])
    body_triangles = vertices[flat[triangles]]
    if len(body_triangles) > 200_000:
        return []  # the test costs points x triangles; big meshes are left as they are
    lo, hi = vertices[body_vertices].min(axis=0), vertices[body_vertices].max(axis=0)
    inside = []
    for part in parts:
        if part is body:
            continue
        mine = part_vertices(part)
        if np.intersect1d(mine, body_vertices, assume_unique=True).size:
            continue
        points = vertices[mine]
        if (points < lo).any() or (points > hi).any():
            continue
        sample = points[:: max(1, len(points) // 32)]
        if np.mean(_winding_numbers(sample, body_triangles) > 0.5) >= 0.9:
            inside.append(part)
    return inside


def _texture_or_warn(name: str, file: Path | None, data: bytes | None, mime: str, uv_set: str, source: Path):
    """A :class:`Texture`, or ``None`` with a warning naming the file where it is missing."""
    if data is None and (file is None or not file.is_file()):
        warnings.warn(
            f"{source}: texture {file if file is not None else name} is missing; the material is written without it",
            stacklevel=2,
        )
        return None
    return Texture(name=name, path=file, data=data, mime_type=mime, uv_set=uv_set)


def _mime(name: str) -> str:
    return "image/jpeg" if name.lower().endswith((".jpg", ".jpeg")) else "image/png"


# ---------------------------------------------------------------------------------------------- OBJ


def _obj_index(token: bytes, count: int) -> int:
    index = int(token)
    if index == 0 or index > count or -index > count:
        raise _Unexpected
    return index - 1 if index > 0 else count + index


@dataclasses.dataclass
class _ObjTables:
    """An OBJ's lines as read: per-vertex, per-corner (index or -1) and per-polygon lists, names in first-use order."""

    positions: list  # per vertex [x, y, z]
    colors: list  # per vertex [r, g, b] or None
    uvs: list  # per vt [u, v]
    normals: list  # per vn [x, y, z]
    counts: list  # per polygon: its corner count
    corner_v: list  # per corner: vertex index
    corner_t: list  # per corner: vt index or -1
    corner_n: list  # per corner: vn index or -1
    polygon_group: list  # per polygon: group index
    polygon_material: list  # per polygon: material index or -1
    group_ids: dict[str, int]
    material_ids: dict[str, int]
    libraries: list[str]  # mtllib file names
    has_t: bool  # any corner has a vt
    has_n: bool  # any corner has a vn


def _read_obj_tables(path: Path) -> _ObjTables:
    """The OBJ's lines as lists (no arrays built yet); raises ``_Unexpected`` on a line it cannot read."""
    data = path.read_bytes()
    positions, colors, uvs, normals = [], [], [], []
    counts, corner_v, corner_t, corner_n, polygon_group, polygon_material = [], [], [], [], [], []
    group_ids: dict[str, int] = {}
    material_ids: dict[str, int] = {}
    libraries: list[str] = []
    obj_name = group = None
    current_group = -1
    current_material = -1
    has_t = has_n = False
    for raw in data.split(b"\n"):
        line = raw.strip()
        if not line or line[:1] == b"#":
            continue
        head, _, rest = line.partition(b" ") if b" " in line else line.partition(b"\t")
        rest = rest.strip()
        if head == b"v":
            values = [float(x) for x in rest.split()]
            if len(values) < 3:
                raise _Unexpected
            positions.append(values[:3])
            colors.append(values[3:6] if len(values) >= 6 else None)
        elif head == b"vt":
            values = [float(x) for x in rest.split()]
            if not values:
                raise _Unexpected
            uvs.append([*values, 0.0][:2])
        elif head == b"vn":
            values = [float(x) for x in rest.split()]
            if len(values) < 3:
                raise _Unexpected
            normals.append(values[:3])
        elif head == b"f":
            corners = rest.split()
            if len(corners) < 3:
                raise _Unexpected
            if current_group < 0:
                name = group or obj_name or path.stem
                current_group = group_ids.setdefault(name, len(group_ids))
            for corner in corners:
                fields = corner.split(b"/")
                corner_v.append(_obj_index(fields[0], len(positions)))
                t = _obj_index(fields[1], len(uvs)) if len(fields) > 1 and fields[1] else -1
                n = _obj_index(fields[2], len(normals)) if len(fields) > 2 and fields[2] else -1
                has_t |= t >= 0
                has_n |= n >= 0
                corner_t.append(t)
                corner_n.append(n)
            counts.append(len(corners))
            polygon_group.append(current_group)
            polygon_material.append(current_material)
        elif head in (b"g", b"o"):
            name = rest.decode("utf-8", "replace") or None
            if head == b"g":
                group = name
            else:
                obj_name, group = name, None
            current_group = -1
        elif head == b"usemtl":
            current_material = material_ids.setdefault(rest.decode("utf-8", "replace"), len(material_ids))
        elif head == b"mtllib":
            libraries.append(rest.decode("utf-8", "replace"))
    return _ObjTables(
        positions=positions,
        colors=colors,
        uvs=uvs,
        normals=normals,
        counts=counts,
        corner_v=corner_v,
        corner_t=corner_t,
        corner_n=corner_n,
        polygon_group=polygon_group,
        polygon_material=polygon_material,
        group_ids=group_ids,
        material_ids=material_ids,
        libraries=libraries,
        has_t=has_t,
        has_n=has_n,
    )


def _read_obj_asset(path: Path) -> dict:
    """Read an OBJ with its groups, ``vt``/``vn`` per corner, vertex colours and MTL materials.

    Raises:
        _Unexpected: On any line the plain reader should judge (it names the problem).
    """
    t = _read_obj_tables(path)
    if not t.counts or not t.positions:
        raise _Unexpected
    vertices = np.asarray(t.positions, np.float64)
    if not np.isfinite(vertices).all():
        raise _Unexpected
    polygon_group = np.asarray(t.polygon_group, np.int64)
    names = list(t.group_ids)
    parts = tuple(MeshPart(names[g], np.flatnonzero(polygon_group == g)) for g in range(len(names)))
    uv_sets = {"st": _obj_face_varying(t.uvs, t.corner_t, 2)} if t.has_t else {}
    normal_pv = None
    if t.has_n:
        normal_pv = _obj_face_varying(t.normals, t.corner_n, 3)
        lengths = np.linalg.norm(normal_pv.values, axis=1, keepdims=True)
        normal_pv = Primvar(
            np.where(lengths > 1e-20, normal_pv.values / np.maximum(lengths, 1e-20), 0.0),
            "faceVarying",
            normal_pv.indices,
        )
    color_sets = {}
    if t.colors and all(c is not None for c in t.colors):
        color_sets["displayColor"] = Primvar(np.asarray(t.colors, np.float64), "vertex")
    materials = _read_mtl(path, t.libraries, list(t.material_ids))
    return dict(
        vertices=vertices,
        polygon_counts=np.asarray(t.counts, np.int64),
        polygon_indices=np.asarray(t.corner_v, np.int64),
        uv_sets=uv_sets,
        normals=normal_pv,
        color_sets=color_sets,
        materials=materials,
        polygon_materials=np.asarray(t.polygon_material, np.int64) if t.material_ids else None,
        parts=parts,
    )


def _obj_face_varying(table: list, corner_ids: list, width: int) -> Primvar:
    """A faceVarying primvar from per-element rows (N, width) and per-corner ids (C,), -1 meaning none."""
    values = np.asarray(table, np.float64).reshape(-1, width)
    ids = np.asarray(corner_ids, np.int64)
    if (ids < 0).any():  # corners without a value get an added zero row
        values = np.vstack([values, np.zeros((1, width))])
        ids = np.where(ids < 0, len(values) - 1, ids)
    return Primvar(values, "faceVarying", ids)


def _read_mtl(path: Path, libraries: list[str], names: list[str]) -> tuple[Material, ...]:
    """The materials ``names`` (in usemtl order) from the OBJ's MTL files; a plain grey one where not found."""
    found: dict[str, dict] = {}
    for library in libraries:
        file = path.parent / library
        if not file.is_file():
            warnings.warn(f"{path}: material library {file} is missing; its materials are written plain", stacklevel=2)
            continue
        current = None
        for raw in file.read_text("utf-8", "replace").splitlines():
            words = raw.strip().split()
            if not words or words[0].startswith("#"):
                continue
            key = words[0]
            if key == "newmtl":
                current = found.setdefault(" ".join(words[1:]), {})
            elif current is None:
                continue
            elif key == "Kd" and len(words) >= 4:
                current["kd"] = [float(x) for x in words[1:4]]
            elif key == "d" and len(words) >= 2:
                current["alpha"] = float(words[1])
            elif key == "Tr" and len(words) >= 2:
                current["alpha"] = 1.0 - float(words[1])
            elif key == "Ns" and len(words) >= 2:
                # Phong exponent to roughness, the Blender/three.js convention sqrt(2 / (Ns + 2)).
                current.setdefault("roughness", math.sqrt(2.0 / (max(float(words[1]), 0.0) + 2.0)))
            elif key == "Pr" and len(words) >= 2:
                current["roughness"] = float(words[1])
            elif key == "Pm" and len(words) >= 2:
                current["metallic"] = float(words[1])
            elif key in ("map_Kd", "map_Bump", "map_bump", "bump", "norm") and len(words) >= 2:
                slot = "base" if key == "map_Kd" else "normal"
                current[slot] = file.parent / words[-1]  # options (-bm 1 ...) come before the file name
    materials = []
    for name in names:
        entry = found.get(name, {})
        textures = {}
        for slot in ("base", "normal"):
            if slot in entry:
                textures[slot] = _texture_or_warn(
                    entry[slot].name, entry[slot], None, _mime(entry[slot].name), "st", path
                )
        kd = entry.get("kd", [0.8, 0.8, 0.8])
        materials.append(
            Material(
                name=name,
                base_color=(*[float(np.clip(v, 0, 1)) for v in kd], float(np.clip(entry.get("alpha", 1.0), 0, 1))),
                metallic=float(np.clip(entry.get("metallic", 0.0), 0, 1)),
                roughness=float(np.clip(entry.get("roughness", 0.5), 0, 1)),
                base_color_texture=textures.get("base"),
                normal_texture=textures.get("normal"),
            )
        )
    return tuple(materials)


# ---------------------------------------------------------------------------------------------- glTF

_GLTF_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_GLTF_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class _Json:
    """Attribute access to a glTF JSON object (``node.mesh``), ``None`` for absent keys; lists wrapped alike.

    pygltflib's typed load takes ~35 s for a 3.7 MB .gltf of animations (dataclass decoding); the
    mesh reader needs plain JSON access only.
    """

    def __init__(self, data: dict):
        if not isinstance(data, dict):
            raise _Unexpected
        self._data = data

    def __getattr__(self, name: str):
        value = self._data.get(name)
        if isinstance(value, dict):
            return _Json(value)
        if isinstance(value, list):
            return [_Json(v) if isinstance(v, dict) else v for v in value]
        return value


def _gltf_json(path: Path) -> tuple[_Json, bytes | None]:
    """The glTF JSON and the GLB binary chunk (``None`` for .gltf)."""
    import json
    import struct

    data = path.read_bytes()
    blob = None
    if data[:4] == b"glTF":
        at, chunks = 12, {}
        while at + 8 <= len(data):
            length, kind = struct.unpack_from("<I4s", data, at)
            chunks.setdefault(kind, data[at + 8 : at + 8 + length])
            at += 8 + length + (-length % 4)
        if b"JSON" not in chunks:
            raise _Unexpected
        text, blob = chunks[b"JSON"], chunks.get(b"BIN\x00")
    else:
        text = data
    return _Json(json.loads(text.decode("utf-8"))), blob


def _data_uri(uri: str) -> bytes:
    import base64

    header, _, payload = uri.partition(",")
    return base64.b64decode(payload) if header.endswith(";base64") else payload.encode("latin-1")


def _gltf_buffers(gltf, blob: bytes | None, path: Path) -> list[bytes]:
    from urllib.parse import unquote

    out = []
    for buffer in gltf.buffers or []:
        if buffer.uri is None:
            out.append(blob or b"")
        elif buffer.uri.startswith("data:"):
            out.append(_data_uri(buffer.uri))
        else:
            out.append((path.parent / unquote(buffer.uri)).read_bytes())
    return out


def _gltf_accessor(gltf, buffers: list[bytes], index: int) -> np.ndarray:
    """Accessor ``index`` as float64 (count, width) (normalised integers mapped to 0..1 / -1..1)."""
    accessor = gltf.accessors[index]
    dtype = np.dtype(_GLTF_DTYPES[accessor.componentType]).newbyteorder("<")
    width = _GLTF_WIDTHS[accessor.type]
    if accessor.bufferView is None or accessor.sparse is not None:
        # Zeros or sparse (morph-target style) data: the plain path reads the geometry. Zeros of any
        # count are not allocated here, where a count of 2**40 in a tiny file would take the memory.
        raise _Unexpected
    view = gltf.bufferViews[accessor.bufferView]
    data = buffers[view.buffer]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    stride = view.byteStride or dtype.itemsize * width
    if accessor.count and start + stride * (accessor.count - 1) + dtype.itemsize * width > len(data):
        raise _Unexpected
    values = np.ndarray(
        (accessor.count, width), dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize)
    ).copy()
    out = values.astype(np.float64)
    if accessor.normalized and dtype.kind in "iu":
        out = out / np.iinfo(dtype).max
        out = np.maximum(out, -1.0)
    return out


def _gltf_node_matrix(node) -> np.ndarray:
    if node.matrix is not None:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T  # column-major storage
    from scipy.spatial.transform import Rotation

    matrix = np.eye(4)
    if node.rotation is not None:
        matrix[:3, :3] = Rotation.from_quat(node.rotation).as_matrix()
    if node.scale is not None:
        matrix[:3, :3] = matrix[:3, :3] * np.asarray(node.scale, np.float64)
    if node.translation is not None:
        matrix[:3, 3] = node.translation
    return matrix


def _read_gltf_asset(path: Path) -> dict:
    """Read a glTF/GLB: every mesh node a part (node transforms applied), TEXCOORD_n as ``st``/``stN``
    (v flipped to USD's bottom-left origin), NORMAL, COLOR_n, materials and images."""
    gltf, blob = _gltf_json(path)
    if not gltf.meshes:
        raise _Unexpected
    buffers = _gltf_buffers(gltf, blob, path)
    nodes = gltf.nodes or []
    placed = _gltf_placed_meshes(gltf)
    if not placed:
        raise _Unexpected
    pieces = []  # per primitive: positions, normals|None, {set: uv}, {set: color}, triangles, material, part id
    part_list: list[tuple[str, bool]] = []
    for node_id, world in placed:
        node = nodes[node_id]
        mesh = gltf.meshes[node.mesh]
        part_list.append((node.name or mesh.name or f"mesh{node.mesh}", node.skin is not None))
        normal_matrix = np.linalg.inv(world[:3, :3]).T
        for primitive in mesh.primitives:
            piece = _gltf_primitive_piece(gltf, buffers, primitive, world, normal_matrix)
            if piece is not None:
                pieces.append((*piece, len(part_list) - 1))
    if not pieces:
        raise _Unexpected
    offsets = np.cumsum([0] + [len(p[0]) for p in pieces])
    vertices = np.concatenate([p[0] for p in pieces])
    triangles = np.concatenate([p[4] + offsets[i] for i, p in enumerate(pieces)])
    polygon_part = np.concatenate([np.full(len(p[4]), p[6]) for p in pieces])
    polygon_material = np.concatenate([np.full(len(p[4]), -1 if p[5] is None else p[5]) for p in pieces])

    def gather(key: str, width: int, fill: float) -> np.ndarray:
        rows = []
        for piece in pieces:
            table = piece[2] if key.startswith("st") else piece[3]
            rows.append(table.get(key, np.full((len(piece[0]), width), fill)))
        return np.concatenate(rows)

    uv_names = sorted({k for p in pieces for k in p[2]}, key=lambda k: (len(k), k))
    color_names = sorted({k for p in pieces for k in p[3]}, key=lambda k: (k != "displayColor", k))
    normals = None
    if any(p[1] is not None for p in pieces):
        # Pieces without normals get smooth ones of their own triangles, so the normals cover every vertex.
        normals = np.concatenate([p[1] if p[1] is not None else smooth_normals(p[0], p[4]) for p in pieces])
    parts = tuple(
        MeshPart(name, np.flatnonzero(polygon_part == k), skinned)
        for k, (name, skinned) in enumerate(part_list)
        if (polygon_part == k).any()
    )
    return dict(
        vertices=vertices,
        polygon_counts=np.full(len(triangles), 3, np.int64),
        polygon_indices=triangles.reshape(-1),
        uv_sets={k: Primvar(gather(k, 2, 0.0), "vertex") for k in uv_names},
        normals=None if normals is None else Primvar(normals, "vertex"),
        color_sets={k: Primvar(gather(k, 4, 1.0), "vertex") for k in color_names},
        materials=_gltf_materials(gltf, path, buffers),
        polygon_materials=polygon_material.astype(np.int64),
        parts=parts,
    )


def _gltf_placed_meshes(gltf) -> list[tuple[int, np.ndarray]]:
    """(node id, world matrix (4,4)) of every mesh node of the scene, depth first; ``_Unexpected`` past depth 256."""
    scene = gltf.scenes[gltf.scene or 0] if gltf.scenes else None
    nodes = gltf.nodes or []
    roots = scene.nodes if scene is not None else None
    placed: list[tuple[int, np.ndarray]] = []
    stack = [(int(r), np.eye(4), 0) for r in reversed(roots or list(range(len(nodes))))]
    while stack:
        node_id, parent, depth = stack.pop()
        if depth > 256:
            raise _Unexpected
        node = nodes[node_id]
        world = parent @ _gltf_node_matrix(node)
        if node.mesh is not None:
            placed.append((node_id, world))
        stack.extend((int(c), world, depth + 1) for c in reversed(node.children or []))
    return placed


def _gltf_primitive_piece(gltf, buffers: list[bytes], primitive, world: np.ndarray, normal_matrix: np.ndarray):
    """One triangle primitive in world space; None for points, lines or a primitive without POSITION.

    Returns:
        (positions (V,3), normals (V,3) | None, {set: uv (V,2)}, {set: rgba (V,4)}, triangles (T,3), material | None).
    """
    if primitive.mode not in (None, 4):
        return None  # points and lines carry no surface
    attributes = primitive.attributes
    if attributes.POSITION is None:
        return None
    positions = _gltf_accessor(gltf, buffers, attributes.POSITION)
    count = len(positions)
    if primitive.indices is not None:
        indices = _gltf_accessor(gltf, buffers, primitive.indices).astype(np.int64).reshape(-1)
    else:
        indices = np.arange(count, dtype=np.int64)
    indices = indices[: len(indices) // 3 * 3]
    if len(indices) and (indices.min() < 0 or indices.max() >= count):
        raise _Unexpected
    positions = positions @ world[:3, :3].T + world[:3, 3]

    def attribute(index: int) -> np.ndarray:
        values = _gltf_accessor(gltf, buffers, index)
        if len(values) != count:
            raise _Unexpected  # the spec wants one value per vertex; the plain path reads the geometry
        return values

    normals = None
    if attributes.NORMAL is not None:
        normals = attribute(attributes.NORMAL)[:, :3] @ normal_matrix.T
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
    uvs, colors = {}, {}
    for n in range(8):
        uv = getattr(attributes, f"TEXCOORD_{n}")
        if uv is not None:
            values = attribute(uv)
            uvs["st" if n == 0 else f"st{n}"] = np.stack([values[:, 0], 1.0 - values[:, 1]], axis=1)
        color = getattr(attributes, f"COLOR_{n}")
        if color is not None:
            values = attribute(color)
            if values.shape[1] == 3:
                values = np.hstack([values, np.ones((count, 1))])
            colors["displayColor" if n == 0 else f"color{n}"] = values
    if np.linalg.det(world[:3, :3]) < 0:
        indices = indices.reshape(-1, 3)[:, ::-1].reshape(-1)  # a mirroring node flips the winding
    return positions, normals, uvs, colors, indices.reshape(-1, 3), primitive.material


def _gltf_materials(gltf, path: Path, buffers: list[bytes]) -> tuple[Material, ...]:
    from urllib.parse import unquote

    def texture(info, name_hint: str):
        if info is None or info.index is None or info.index >= len(gltf.textures or []):
            return None
        source = gltf.textures[info.index].source
        if source is None or source >= len(gltf.images or []):
            return None
        image = gltf.images[source]
        uv_set = "st" if not info.texCoord else f"st{info.texCoord}"
        if image.uri is not None and not image.uri.startswith("data:"):
            file = path.parent / unquote(image.uri)
            return _texture_or_warn(file.name, file, None, image.mimeType or _mime(file.name), uv_set, path)
        if image.uri is not None:
            data = _data_uri(image.uri)
        elif image.bufferView is not None:
            view = gltf.bufferViews[image.bufferView]
            data = buffers[view.buffer][(view.byteOffset or 0) : (view.byteOffset or 0) + view.byteLength]
        else:
            return None
        mime = image.mimeType or ("image/jpeg" if data[:2] == b"\xff\xd8" else "image/png")
        return Texture(name=image.name or f"{name_hint}_{source}", data=bytes(data), mime_type=mime, uv_set=uv_set)

    materials = []
    for index, material in enumerate(gltf.materials or []):
        pbr = material.pbrMetallicRoughness
        name = material.name or f"material{index}"
        materials.append(
            Material(
                name=name,
                base_color=tuple(
                    float(v) for v in (pbr.baseColorFactor if pbr and pbr.baseColorFactor else (1, 1, 1, 1))
                ),
                metallic=float(pbr.metallicFactor if pbr and pbr.metallicFactor is not None else 1.0),
                roughness=float(pbr.roughnessFactor if pbr and pbr.roughnessFactor is not None else 1.0),
                double_sided=bool(material.doubleSided),  # JSON null/absent: single-sided
                base_color_texture=texture(pbr.baseColorTexture if pbr else None, name),
                normal_texture=texture(material.normalTexture, name),
                metallic_roughness_texture=texture(pbr.metallicRoughnessTexture if pbr else None, name),
            )
        )
    return tuple(materials)
