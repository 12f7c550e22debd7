"""What every rig writer shares: argument checks and atomic replacement of the output file.

The USD and glTF writers take the same :class:`Rig`, mesh, weights and :class:`JointAnimation`
and check them here in the same way, so the two formats cannot drift apart. Output goes to a
hidden temporary file beside the target (same suffix, so format sniffing by suffix still works)
that is moved onto the target with :func:`os.replace` only once it is complete: an existing file
is never left half-written.
"""

from __future__ import annotations

import os
import secrets
import shutil
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .types import JointAnimation, Mesh, Primvar, Rig, Texture

__all__ = [
    "PartGeometry",
    "check_animation",
    "check_asset",
    "check_mesh",
    "check_output_path",
    "check_rig",
    "check_weights",
    "fan_triangles",
    "plain_metadata",
    "replace_atomically",
    "smooth_normals",
    "split_parts",
    "texture_files",
    "unique_rows",
    "vertex_normals",
]


def check_asset(
    path: str | os.PathLike,
    suffixes: Sequence[str],
    format_name: str,
    mesh: Mesh,
    rig: Rig,
    weights: tuple[np.ndarray, np.ndarray] | None,
    animation: JointAnimation | None,
) -> tuple[Path, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """Everything a rigged-asset writer is given, checked in one order for every format.

    Returns:
        The output path, the vertices (V, 3) float64, the faces (F, 3) int32 and the weights as
        ``(joint_indices (V, N) int32, joint_weights (V, N) float32)``, or ``None`` where none were given.
    """
    target = check_output_path(path, suffixes, format_name)
    vertices, faces = check_mesh(mesh)
    check_rig(rig)
    checked = None if weights is None else check_weights(weights, len(vertices), rig.joint_count)
    if animation is not None:
        check_animation(animation, rig.joint_count)
    return target, vertices, faces, checked


def check_output_path(path: str | os.PathLike, suffixes: Sequence[str], format_name: str) -> Path:
    """The output path, checked: a known suffix, an existing folder, not a folder itself."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a file name ending in {', '.join(suffixes)}")
    if path.suffix.lower() not in suffixes:
        raise InputError(
            f"{path}: cannot write {format_name} with suffix {path.suffix or '(none)'!r}; "
            f"use one of {', '.join(suffixes)}"
        )
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist; create it first")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a file name ending in {', '.join(suffixes)}")
    return path


def plain_metadata(value):
    """A metadata value as plain Python (dict, list, bool, int, float, str): numpy scalars and arrays
    become numbers and lists, paths strings, ``None`` entries of mappings are dropped."""
    if isinstance(value, Mapping):
        return {str(k): plain_metadata(v) for k, v in value.items() if v is not None}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, np.ndarray):
        return [plain_metadata(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [plain_metadata(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value if isinstance(value, str) else str(value)


def replace_atomically(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(temporary)`` for a hidden temporary file beside ``path``, then move it onto ``path``.

    On any failure the temporary file is removed and ``path`` is left as it was.
    """
    temporary = path.with_name(f".{path.stem}.tmp-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")
    try:
        write(temporary)
        try:
            os.replace(temporary, path)
        except OSError as exc:
            raise InputError(f"{path}: could not move the written file into place: {exc}") from exc
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


def check_mesh(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(f"mesh {mesh.name!r}: vertices must have shape (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise InputError(f"mesh {mesh.name!r}: faces must be integer triangles of shape (F, 3), got {faces.shape}")
    if not np.all(np.isfinite(vertices)):
        raise InputError(f"mesh {mesh.name!r}: vertices contain NaN or infinite coordinates")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise InputError(
            f"mesh {mesh.name!r}: face indices span [{faces.min()}, {faces.max()}] but there are "
            f"{len(vertices)} vertices"
        )
    return vertices, faces.astype(np.int32)


def check_rig(rig: Rig) -> None:
    joint_count = len(rig.joint_names)
    if joint_count == 0:
        raise InputError("the rig has no joints; fit a skeleton before writing UsdSkel")
    for label, transforms in (("bind_transforms", rig.bind_transforms), ("rest_transforms", rig.rest_transforms)):
        shape = np.shape(transforms)
        if shape != (joint_count, 4, 4):
            raise InputError(f"rig.{label} must have shape ({joint_count}, 4, 4), got {shape}")
        if not np.all(np.isfinite(transforms)):
            raise InputError(f"rig.{label} contains NaN or infinite values")


def check_weights(
    weights: tuple[np.ndarray, np.ndarray], vertex_count: int, joint_count: int
) -> tuple[np.ndarray, np.ndarray]:
    try:
        indices, values = (np.asarray(a) for a in weights)
    except (TypeError, ValueError) as exc:
        raise InputError("weights must be a pair (joint_indices (V, N) int, joint_weights (V, N) float)") from exc
    if indices.ndim == 1:
        indices, values = indices[:, None], values.reshape(-1, 1)
    if indices.ndim != 2 or indices.shape != values.shape or indices.shape[0] != vertex_count:
        raise InputError(
            f"weights must be (joint_indices, joint_weights) of one shape (V, N) with V = {vertex_count} "
            f"vertices, got {indices.shape} and {values.shape}"
        )
    if indices.shape[1] == 0:
        raise InputError("weights have zero influences per vertex; give at least one")
    if not np.issubdtype(indices.dtype, np.integer):
        hint = " (did you swap them?)" if np.issubdtype(values.dtype, np.integer) else ""
        raise InputError(f"joint_indices must be integers, got dtype {indices.dtype}{hint}")
    if indices.size and (indices.min() < 0 or indices.max() >= joint_count):
        raise InputError(f"joint_indices span [{indices.min()}, {indices.max()}] but the rig has {joint_count} joints")
    values = values.astype(np.float64)
    if not np.all(np.isfinite(values)) or (values.size and values.min() < 0):
        raise InputError("joint_weights must be finite and >= 0")
    unbound = np.flatnonzero(values.sum(axis=1) <= 1e-12)
    if len(unbound):
        raise InputError(
            f"{len(unbound)} vertices (first: {unbound[:5].tolist()}) have all-zero joint weights; "
            "every vertex needs a positive weight on some joint"
        )
    return indices.astype(np.int32), values.astype(np.float32)


def check_animation(animation: JointAnimation, joint_count: int) -> None:
    frame_count = animation.frame_count
    expected = {"translations": 3, "rotations": 4, "scales": 3}
    for label, width in expected.items():
        shape = np.shape(getattr(animation, label))
        if shape != (frame_count, joint_count, width):
            raise InputError(f"animation.{label} must have shape ({frame_count}, {joint_count}, {width}), got {shape}")
        if not np.all(np.isfinite(getattr(animation, label))):
            raise InputError(f"animation.{label} contains NaN or infinite values")
    if frame_count == 0:
        raise InputError("the animation has no frames")
    if not (np.isfinite(animation.frames_per_second) and animation.frames_per_second > 0):
        raise InputError(f"animation.frames_per_second must be positive, got {animation.frames_per_second}")
    if np.any(np.linalg.norm(animation.rotations, axis=-1) < 1e-12):
        raise InputError("animation.rotations contains zero-length quaternions")


# ---------------------------------------------------------------------------------------------- the asset


@dataclass
class PartGeometry:
    """One part of a :class:`Mesh` as a writer needs it (see :attr:`Mesh.parts`).

    Attributes:
        name, skinned: As the part's.
        vertex_ids: The mesh vertices it uses, shape (Vp,), int64, increasing.
        counts: Corners per polygon (Pp,); ``corners`` (Cp,) their vertices as indices into ``vertex_ids``.
        corner_ids: Each corner's index into the mesh's polygon corners (Cp,), for faceVarying primvars.
        polygon_ids: The mesh polygons it holds (Pp,); ``materials`` (Pp,) their material (-1 none).
    """

    name: str
    skinned: bool
    vertex_ids: np.ndarray
    counts: np.ndarray
    corners: np.ndarray
    corner_ids: np.ndarray
    polygon_ids: np.ndarray
    materials: np.ndarray


def split_parts(mesh: Mesh) -> list[PartGeometry]:
    """The mesh's parts with their polygons, each on its own compact vertex list (polygons as the
    source had them; the triangles ``mesh.faces`` where it kept none)."""
    counts, corners = mesh.polygons()
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    materials = (
        np.full(len(counts), -1, np.int64) if mesh.polygon_materials is None else np.asarray(mesh.polygon_materials)
    )
    if not mesh.parts:  # one part of every vertex, so unused ones keep their rows (as before parts)
        return [
            PartGeometry(
                mesh.name,
                True,
                np.arange(len(mesh.vertices)),
                counts,
                corners,
                np.arange(len(corners)),
                np.arange(len(counts)),
                materials,
            )
        ]
    out = []
    for part in mesh.part_list():
        polygons = np.asarray(part.polygons, np.int64)
        part_counts = counts[polygons]
        local = np.arange(int(part_counts.sum())) - np.repeat(np.cumsum(part_counts) - part_counts, part_counts)
        corner_ids = np.repeat(starts[polygons], part_counts) + local
        vertex_ids, part_corners = np.unique(corners[corner_ids], return_inverse=True)
        out.append(
            PartGeometry(
                part.name,
                bool(part.skinned),
                vertex_ids,
                part_counts,
                part_corners.astype(np.int64),
                corner_ids,
                polygons,
                materials[polygons],
            )
        )
    return [p for p in out if len(p.counts)]


def fan_triangles(counts: np.ndarray) -> np.ndarray:
    """Fan triangulation of polygons with ``counts`` (P,) corners: corner-id triangles (F, 3), int64."""
    counts = np.asarray(counts, np.int64)
    if len(counts) and bool((counts == 3).all()):  # triangles already (most meshes): corner ids in order
        return np.arange(3 * len(counts), dtype=np.int64).reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    tri_counts = np.maximum(counts - 2, 0)
    polygon = np.repeat(np.arange(len(counts)), tri_counts)
    k = np.arange(int(tri_counts.sum())) - np.repeat(np.cumsum(tri_counts) - tri_counts, tri_counts)
    first = starts[polygon]
    return np.stack([first, first + k + 1, first + k + 2], axis=1)


def vertex_normals(mesh: Mesh) -> Primvar:
    """The normals to write: the file's where it authored them, else smooth ones (area-weighted over
    the triangles of every polygon, unit length; +Y where no face is usable), per vertex.

    Validators (``NormalsExistChecker``) and renderers want normals authored, so they always are."""
    if mesh.normals is not None:
        return mesh.normals
    counts, corners = mesh.polygons()
    return Primvar(smooth_normals(mesh.vertices, corners[fan_triangles(counts)]), "vertex")


def smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3), float64, of ``vertices`` (V, 3) and triangles
    ``faces`` (F, 3); a vertex of no usable face (none, or only degenerate ones) gets +Y.

    The one place for smooth normals: the glTF reader fills primitives without normals with these and
    the writers author them where the file had none, so both give the same normals."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    normals = np.zeros_like(vertices)
    if len(faces):
        tri = vertices[faces]
        face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        # One bincount per axis over the corners taken column by column: the sums run in the order
        # np.add.at over corner 0, 1, 2 would take (the same bits), 5-10x faster on a million triangles.
        corners = faces.T.reshape(-1)
        for axis in range(3):
            normals[:, axis] = np.bincount(corners, np.tile(face_normals[:, axis], 3), minlength=len(vertices))
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    good = length[:, 0] > 1e-20
    normals[good] /= length[good]
    normals[~good] = (0.0, 1.0, 0.0)
    return normals


def unique_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(values, axis=0, return_inverse=True)`` for a 2-D numeric array, without its cost.

    numpy sorts the rows as one structured value each, ~20x slower than a sort of numbers, which on a
    million-triangle mesh made the writers' de-duplication of corners and primvars seconds long. Rows
    of small non-negative integers are packed into one int64 key; other rows are ordered with
    ``np.lexsort``. The rows come out in the same lexicographic order, so the result is numpy's.

    Returns:
        The distinct rows (U, K), sorted, and each input row's index into them (N,), int64.
    """
    values = np.asarray(values)
    if values.ndim != 2 or len(values) == 0:
        unique, inverse = np.unique(values, axis=0, return_inverse=True)
        return unique, inverse.reshape(-1)
    if np.issubdtype(values.dtype, np.integer) and values.min() >= 0:
        spans = values.max(axis=0).astype(object) + 1  # Python ints: the product cannot overflow
        if np.prod(spans) < 2**62:
            key = np.zeros(len(values), np.int64)
            for column, span in zip(values.T, spans.tolist(), strict=True):
                key = key * span + column  # the first column most significant: lexicographic order
            _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
            return values[first], inverse.reshape(-1)
    order = np.lexsort(values.T[::-1])  # lexsort's last key is its primary one
    ordered = values[order]
    starts = np.ones(len(values), bool)
    starts[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    inverse = np.empty(len(values), np.int64)
    inverse[order] = np.cumsum(starts) - 1
    return ordered[starts], inverse


def texture_files(mesh: Mesh, target: Path) -> dict[int, str]:
    """Copy (or write, where embedded) every texture of the mesh's materials into ``<stem>_textures/``
    beside ``target``; returns ``id(texture)`` -> the path relative to the target's folder.

    A texture whose file is gone or unreadable is left out with a warning naming it."""
    folder = target.parent / f"{target.stem}_textures"
    out: dict[int, str] = {}
    taken: set[str] = set()
    for material in mesh.materials:
        for _slot, texture in material.textures:
            if id(texture) in out:
                continue
            data = texture.read_bytes() if texture.path is None else None
            if (texture.path is None and data is None) or (
                texture.path is not None and not Path(texture.path).is_file()
            ):
                warnings.warn(
                    f"texture {texture.path or texture.name} of material {material.name!r} is missing; "
                    "written without it",
                    stacklevel=3,
                )
                continue
            name = _texture_file_name(texture, taken)
            folder.mkdir(exist_ok=True)
            try:
                if texture.path is not None:
                    shutil.copyfile(texture.path, folder / name)
                else:
                    (folder / name).write_bytes(data)
            except OSError as exc:
                warnings.warn(
                    f"texture {texture.path or texture.name} could not be copied ({exc}); written without it",
                    stacklevel=3,
                )
                continue
            out[id(texture)] = f"./{folder.name}/{name}"
    return out


def _texture_file_name(texture: Texture, taken: set[str]) -> str:
    base = Path(texture.path).name if texture.path is not None else str(texture.name or "texture")
    stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in Path(base).stem) or "texture"
    suffix = Path(base).suffix.lower() if texture.path is not None else ""
    if suffix not in (".png", ".jpg", ".jpeg"):
        suffix = ".jpg" if texture.mime_type == "image/jpeg" else ".png"
    name, n = f"{stem}{suffix}", 1
    while name in taken:
        name, n = f"{stem}_{n}{suffix}", n + 1
    taken.add(name)
    return name
