"""Reading triangle meshes from files: OBJ, PLY, STL, OFF, glTF/GLB (via trimesh) and USD.

Edge facts of a mesh (welding, holes, winding) are in :mod:`rigwarp.mesh_topology`.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from .errors import InputError
from .types import Mesh

__all__ = [
    "MESH_SUFFIXES",
    "as_mesh",
    "load_mesh",
    "open_usd_stage",
]

_TRIMESH_SUFFIXES = {".obj", ".ply", ".stl", ".off", ".glb", ".gltf"}
_USD_SUFFIXES = {".usd", ".usda", ".usdc", ".usdz"}
MESH_SUFFIXES = tuple(sorted(_TRIMESH_SUFFIXES | _USD_SUFFIXES))


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a triangle mesh; every component of the file is kept.

    glTF/GLB: all primitives are merged with their node transforms applied; skins and
    animations are ignored. USD: every ``UsdGeom.Mesh`` on the stage is triangulated (fan) and
    placed with its world transform. Polygons of other formats are triangulated by trimesh.

    Args:
        path: File with one of the suffixes in :data:`MESH_SUFFIXES`.

    Returns:
        The mesh in the file's units, vertices (V, 3) float64 and faces (F, 3) int64.

    Raises:
        InputError: If the file is missing or unreadable, of an unknown format, holds no
            triangles, has out-of-range indices, non-finite coordinates, or zero extent.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such mesh file")
    suffix = path.suffix.lower()
    if suffix in _USD_SUFFIXES:
        vertices, faces, up_axis, meters_per_unit = _read_usd(path)
    elif suffix in _TRIMESH_SUFFIXES:
        vertices, faces = _read_trimesh(path)
        up_axis, meters_per_unit = "Y", None
    else:
        raise InputError(
            f"{path}: unknown mesh format {suffix or '(no suffix)'!r}; use one of {', '.join(MESH_SUFFIXES)}"
        )
    return as_mesh(vertices, faces, name=path.stem, up_axis=up_axis, meters_per_unit=meters_per_unit, source=path)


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
    text = str(exc)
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


def _read_usd(path: Path) -> tuple[np.ndarray, np.ndarray, str, float | None]:
    from pxr import Usd, UsdGeom

    stage = open_usd_stage(path)
    all_vertices, all_faces, offset = [], [], 0
    time = Usd.TimeCode.Default()
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        mesh = UsdGeom.Mesh(prim)
        points = mesh.GetPointsAttr().Get(time)
        counts = mesh.GetFaceVertexCountsAttr().Get(time)
        indices = mesh.GetFaceVertexIndicesAttr().Get(time)
        if not points or not counts or not indices:
            continue
        points = np.asarray(points, dtype=np.float64)
        counts = np.asarray(counts, dtype=np.int64)
        indices = np.asarray(indices, dtype=np.int64)
        if counts.sum() != len(indices) or (counts < 3).any():
            raise InputError(f"{path}: {prim.GetPath()}: faceVertexCounts do not match faceVertexIndices")
        world = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time), dtype=np.float64)
        points = points @ world[:3, :3] + world[3, :3]  # Gf matrices act on row vectors
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        fan = [
            np.stack([indices[s] * np.ones(n - 2, np.int64), indices[s + 1 : s + n - 1], indices[s + 2 : s + n]], 1)
            for s, n in zip(starts, counts, strict=True)
        ]
        all_vertices.append(points)
        all_faces.append(np.concatenate(fan) + offset)
        offset += len(points)
    if not all_faces:
        raise InputError(f"{path}: the stage holds no UsdGeom.Mesh with triangles")
    up_axis = str(UsdGeom.GetStageUpAxis(stage))
    meters = UsdGeom.GetStageMetersPerUnit(stage) if stage.HasAuthoredMetadata("metersPerUnit") else None
    return np.concatenate(all_vertices), np.concatenate(all_faces), up_axis, meters
