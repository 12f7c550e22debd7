"""Headless preview pictures: the mesh with its fitted skeleton and numbered end nodes.

The mesh is drawn as flat-shaded translucent triangles, orthographically, in several views side
by side (``front``, ``side``, ``back``, ``top``), with matplotlib's Agg canvas (no display, no
pyplot state). Triangles are sorted back to front per view (painter's algorithm) and drawn as one
2-D ``PolyCollection``: a ``Poly3DCollection`` sorts the same way but re-projects on every draw and
cannot keep the two views' scales equal, and this is several times faster. Meshes of more than
``max_triangles`` triangles are simplified first by vertex clustering.

On top of the mesh (they are inside it, so they are drawn over it, x-ray style):

* the rig's bones as lines from each joint to its parent, joints as dots;
* the geometric skeleton's tree as thin grey lines, its end nodes as red dots with their id, and
  labelled end nodes (``head``, ``left_hand``...) in the label's colour with ``id tag``;
* for a posed frame, the limb joints of the rig named by their tag.

Views for a Y-up mesh (Z-up: the same with Z as up and -Y as the front): ``front`` looks along -Z
(screen right = +X), ``side`` looks along +X (screen right = +Z, so a figure facing +Z faces right),
``back`` along +Z, ``top`` down -Y. "Front" is an axis view, not the figure's own front.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .mesh_io import open_usd_stage
from .types import GeometricSkeleton, JointAnimation, Mesh, Rig
from .writing import replace_atomically

__all__ = ["VIEWS", "decimate_mesh", "render_file", "render_gltf", "render_preview", "render_usd"]

VIEWS = ("front", "side", "back", "top")
"""View names :func:`render_preview` accepts."""

_DPI = 100
_MESH_COLOR = np.array([0.80, 0.70, 0.60])
_MESH_ALPHA = 0.4
_AMBIENT = 0.35
_BONE_COLOR = "#1f3a93"
_JOINT_COLOR = "#0b1a4a"
_TREE_COLOR = "#7f7f7f"
_END_COLOR = "#d62728"
_LABEL_COLORS = {
    "head": "#c9a400",
    "left_hand": "#2ca02c",
    "right_hand": "#17becf",
    "left_foot": "#9467bd",
    "right_foot": "#ff7f0e",
}
_OTHER_LABEL_COLOR = "#333333"
_MARGIN = 0.06  # fraction of the drawing's extent left around it


@dataclass
class _Marker:
    position: np.ndarray
    text: str
    color: str


@dataclass
class _Drawing:
    """What a preview shows, in world coordinates; built from rigwarp objects or from a USD stage."""

    vertices: np.ndarray
    faces: np.ndarray
    up_axis: str = "Y"
    title: str = ""
    bones: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    joints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tree: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    markers: list[_Marker] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------- geometry


def decimate_mesh(
    vertices: np.ndarray, faces: np.ndarray, *, max_triangles: int = 30_000
) -> tuple[np.ndarray, np.ndarray]:
    """Simplify a triangle mesh for drawing by vertex clustering (snap to a grid, merge, drop slivers).

    Args:
        vertices: Shape (V, 3).
        faces: Shape (F, 3), int.
        max_triangles: Target upper bound on the triangle count; meshes at or below it come back as given.

    Returns:
        ``(vertices, faces)`` of the simplified mesh (vertices are cluster means). Only for
        pictures: topology is not kept.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_triangles:
        return vertices, faces
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    # A cell of edge h turns a surface of area A into about 2 A / h^2 triangles.
    cell = np.sqrt(2.0 * area / max_triangles) if area > 0 else 1.0
    for _ in range(8):
        keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
        _, cluster = np.unique(keys, axis=0, return_inverse=True)
        cluster = cluster.reshape(-1)
        new_faces = cluster[faces]
        keep = (
            (new_faces[:, 0] != new_faces[:, 1])
            & (new_faces[:, 1] != new_faces[:, 2])
            & (new_faces[:, 0] != new_faces[:, 2])
        )
        new_faces = new_faces[keep]
        # Triangles that collapsed onto the same three clusters are drawn once.
        first = np.unique(np.sort(new_faces, axis=1), axis=0, return_index=True)[1]
        new_faces = new_faces[np.sort(first)]
        if len(new_faces) <= max_triangles:
            break
        cell *= 1.25
    counts = np.bincount(cluster)
    centers = np.zeros((len(counts), 3))
    np.add.at(centers, cluster, vertices)
    return centers / np.maximum(counts, 1)[:, None], new_faces


def _view_axes(view: str, up_axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(screen right, screen up, toward the camera) unit vectors of a view."""
    up = np.array([0.0, 1.0, 0.0]) if up_axis == "Y" else np.array([0.0, 0.0, 1.0])
    front = np.array([0.0, 0.0, 1.0]) if up_axis == "Y" else np.array([0.0, -1.0, 0.0])
    side = np.array([-1.0, 0.0, 0.0])
    if view == "front":
        toward = front
    elif view == "back":
        toward = -front
    elif view == "side":
        toward = side
    elif view == "top":
        toward, up = up, -front
    else:
        raise InputError(f"unknown view {view!r}; use one of {', '.join(VIEWS)}")
    return np.cross(up, toward), up, toward


def _skinned(vertices: np.ndarray, indices: np.ndarray, weights: np.ndarray, skinning: np.ndarray) -> np.ndarray:
    """Linear blend skinning: ``sum_k w_k S[i_k] v`` with (J, 4, 4) column-vector skinning matrices."""
    homogeneous = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)
    out = np.zeros_like(vertices)
    for k in range(indices.shape[1]):
        moved = np.einsum("vij,vj->vi", skinning[indices[:, k]], homogeneous)[:, :3]
        out += weights[:, k : k + 1] * moved
    total = weights.sum(axis=1, keepdims=True)
    return out / np.where(total > 0, total, 1.0)


def _bone_segments(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    children = np.flatnonzero(np.asarray(parents) >= 0)
    return np.stack([positions[np.asarray(parents)[children]], positions[children]], axis=1)


def _end_markers(skeleton: GeometricSkeleton, labels: Mapping[str, int] | None) -> list[_Marker]:
    by_node: dict[int, str] = {}
    for tag, node in (labels or {}).items():
        node = int(node)
        if not 0 <= node < skeleton.node_count:
            raise InputError(f"label {tag!r} names node {node}, but the skeleton has {skeleton.node_count} nodes")
        by_node[node] = str(tag)
    markers = []
    for node in skeleton.end_nodes.tolist():
        tag = by_node.pop(node, None)
        color = _END_COLOR if tag is None else _LABEL_COLORS.get(tag, _OTHER_LABEL_COLOR)
        markers.append(_Marker(skeleton.positions[node], str(node) if tag is None else f"{node} {tag}", color))
    for node, tag in by_node.items():  # a label on a non-end node still shows where it points
        markers.append(_Marker(skeleton.positions[node], f"{node} {tag}", _LABEL_COLORS.get(tag, _OTHER_LABEL_COLOR)))
    return markers


# ---------------------------------------------------------------------------------------------- drawing


def _draw(drawing: _Drawing, path: Path, *, views: Sequence[str], size: tuple[int, int], max_triangles: int) -> Path:
    return _save_png(_compose(drawing, views=views, size=size, max_triangles=max_triangles), path)


def _compose(drawing: _Drawing, *, views: Sequence[str], size: tuple[int, int], max_triangles: int):
    """The matplotlib Figure of a drawing: one panel per view, on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.figure import Figure

    width, height = (int(v) for v in size)
    if width < 100 or height < 100:
        raise InputError(f"size must be at least 100 x 100 pixels, got {size}")
    if not views:
        raise InputError(f"give at least one view of {', '.join(VIEWS)}")
    up_axis = str(drawing.up_axis).upper()
    if up_axis not in ("Y", "Z"):
        raise InputError(f"up_axis must be 'Y' or 'Z', got {drawing.up_axis!r}")
    vertices, faces = decimate_mesh(drawing.vertices, drawing.faces, max_triangles=max_triangles)
    points = [vertices[np.unique(faces)] if len(faces) else vertices, drawing.joints]
    points += [drawing.bones.reshape(-1, 3), drawing.tree.reshape(-1, 3)]
    points += [np.array([m.position for m in drawing.markers]).reshape(-1, 3)]
    cloud = np.concatenate([p for p in points if len(p)]) if any(len(p) for p in points) else np.zeros((1, 3))

    figure = Figure(figsize=(width / _DPI, height / _DPI), dpi=_DPI)
    FigureCanvasAgg(figure)
    title_space = 0.06 if drawing.title else 0.0
    figure.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.99 - title_space, wspace=0.02)
    if drawing.title:
        figure.suptitle(drawing.title, fontsize=11, y=0.985)
    tri = vertices[faces] if len(faces) else np.zeros((0, 3, 3))
    face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    face_normals /= np.maximum(np.linalg.norm(face_normals, axis=1, keepdims=True), 1e-30)
    # One scale for every view: the largest projected half-extents over the views, fitted to a panel.
    panel_aspect = (width / len(views)) / (height * (1.0 - title_space))
    spans = []
    for view in views:
        right, up, _ = _view_axes(view, up_axis)
        flat = cloud @ np.stack([right, up], axis=1)
        spans.append(np.ptp(flat, axis=0))
    half_x, half_y = 0.5 * (1.0 + 2.0 * _MARGIN) * np.maximum(np.max(spans, axis=0), 1e-9)
    half_x, half_y = max(half_x, half_y * panel_aspect), max(half_y, half_x / panel_aspect)
    font = max(6.0, min(9.0, 0.011 * height))
    for column, view in enumerate(views):
        right, up, toward = _view_axes(view, up_axis)
        axes = figure.add_subplot(1, len(views), column + 1)
        axes.set_axis_off()
        axes.set_aspect("equal")
        axes.set_title(view, fontsize=10)
        project = np.stack([right, up], axis=1)  # (3, 2)
        center = 0.5 * (cloud.min(axis=0) + cloud.max(axis=0)) @ project
        axes.set_xlim(center[0] - half_x, center[0] + half_x)
        axes.set_ylim(center[1] - half_y, center[1] + half_y)
        if len(tri):
            order = np.argsort(tri.mean(axis=1) @ toward, kind="stable")  # far first
            light = 0.8 * toward + 0.45 * up - 0.35 * right  # from the upper left, behind the viewer
            shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(face_normals[order] @ (light / np.linalg.norm(light)))
            colors = np.concatenate([shade[:, None] * _MESH_COLOR[None], np.full((len(order), 1), _MESH_ALPHA)], axis=1)
            axes.add_collection(PolyCollection(tri[order] @ project, facecolors=colors, edgecolors="none"))
        if len(drawing.tree):
            axes.add_collection(LineCollection(drawing.tree @ project, colors=_TREE_COLOR, linewidths=0.8))
        if len(drawing.bones):
            axes.add_collection(LineCollection(drawing.bones @ project, colors=_BONE_COLOR, linewidths=2.2))
        if len(drawing.joints):
            flat = drawing.joints @ project
            axes.scatter(flat[:, 0], flat[:, 1], s=12, c=_JOINT_COLOR, zorder=3, linewidths=0)
        for marker in drawing.markers:
            x, y = marker.position @ project
            axes.scatter([x], [y], s=22, c=marker.color, zorder=4, edgecolors="white", linewidths=0.6)
            # A label reads away from the nearer panel edge, so none runs off the picture: to the
            # left of a point in the right half, below one in the top fifth (a top view's hands).
            to_left = x > center[0]
            below = y > center[1] + 0.6 * half_y
            axes.annotate(
                marker.text,
                (x, y),
                xytext=(-4 if to_left else 4, -3 if below else 3),
                textcoords="offset points",
                ha="right" if to_left else "left",
                va="top" if below else "bottom",
                fontsize=font,
                color=marker.color,
                zorder=5,
                annotation_clip=False,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.7, "linewidth": 0},
            )
    return figure


def _check_png_target(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"{path}: previews are PNG images; give a file name ending in .png")
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist; create it first")
    return path


def _save_png(figure, path: Path) -> Path:
    """Write ``figure`` to ``path`` as PNG through a temporary file (:func:`rigwarp.writing.replace_atomically`)."""

    def write(temporary: Path) -> None:
        try:
            figure.savefig(temporary, dpi=_DPI, format="png", facecolor="white")
        except OSError as exc:
            raise InputError(f"{path}: could not write the image: {exc}") from exc

    return replace_atomically(path, write)


# ---------------------------------------------------------------------------------------------- public


def render_preview(
    path_png: str | os.PathLike,
    mesh: Mesh,
    *,
    rig: Rig | None = None,
    skeleton: GeometricSkeleton | None = None,
    labels: Mapping[str, int] | None = None,
    frame: int | None = None,
    animation: JointAnimation | None = None,
    weights: tuple[np.ndarray, np.ndarray] | None = None,
    views: Sequence[str] = ("front", "side"),
    size: tuple[int, int] = (1200, 800),
    title: str | None = None,
    max_triangles: int = 30_000,
) -> Path:
    """Draw the mesh with its rig and/or geometric skeleton to a PNG (see the module docstring).

    Args:
        path_png: Target ``.png``; its folder must exist. Written atomically.
        mesh: The mesh, mesh units; its ``up_axis`` picks the views' up direction.
        rig: A fitted rig: bones and joints are drawn; where ``skeleton`` is ``None`` its
            ``rig.geometric`` is, and where ``labels`` is ``None`` its ``rig.limb_nodes`` are.
        skeleton: A geometric skeleton: tree and numbered end nodes are drawn.
        labels: Tag -> end node id (``{"head": 12, ...}``): those ends show the tag too.
        frame: Animation frame to pose (0-based, into ``animation``); ``None`` draws the bind pose.
            A posed picture skins the mesh with ``weights`` and poses the rig; the geometric skeleton,
            which does not move, is left out and the rig's limb joints are named instead.
        animation: The rig's animation, needed with ``frame``.
        weights: ``(joint_indices, joint_weights)`` (V, N), needed with ``frame`` to pose the mesh.
        views: View names from :data:`VIEWS`, drawn left to right.
        size: Image size in pixels (width, height).
        title: Text above the views; ``None`` uses the mesh name (and the frame).
        max_triangles: Meshes with more triangles are simplified for drawing (:func:`decimate_mesh`).

    Returns:
        ``path_png``.

    Raises:
        InputError: If the path is not a .png in an existing folder, a view is unknown, or a frame
            is asked for without a rig, animation and weights, or outside the animation.
    """
    target = _check_png_target(path_png)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    for view in views:
        if view not in VIEWS:
            raise InputError(f"unknown view {view!r}; use one of {', '.join(VIEWS)}")
    if skeleton is None and rig is not None and frame is None:
        skeleton = rig.geometric
    if labels is None and rig is not None:
        labels = dict(rig.limb_nodes)
    drawing = _Drawing(vertices, faces, up_axis=mesh.up_axis)
    if frame is not None:
        if rig is None or animation is None or weights is None:
            raise InputError("a posed preview (frame) needs the rig, its animation and the skin weights")
        if not 0 <= int(frame) < animation.frame_count:
            raise InputError(f"frame {frame} is outside the animation's frames 0..{animation.frame_count - 1}")
        from .retarget import world_animation

        world = world_animation(animation, rig.parents)[int(frame)]
        indices, values = (np.asarray(a) for a in weights)
        if indices.shape != values.shape or indices.ndim != 2 or len(indices) != len(vertices):
            raise InputError(f"weights must be two (V, N) arrays with V = {len(vertices)}")
        drawing.vertices = _skinned(vertices, indices, values, world @ np.linalg.inv(rig.bind_transforms))
        positions = world[:, :3, 3]
        drawing.markers = [
            _Marker(positions[j], tag, _LABEL_COLORS.get(tag, _OTHER_LABEL_COLOR))
            for tag, j in rig.limb_joints.items()
            if tag != "hips"
        ]
    elif rig is not None:
        positions = rig.positions
    if rig is not None:
        drawing.bones = _bone_segments(positions, rig.parents)
        drawing.joints = positions
    if skeleton is not None:
        drawing.tree = _bone_segments(skeleton.positions, skeleton.parents)
        drawing.markers = _end_markers(skeleton, labels)
    drawing.title = title if title is not None else mesh.name + ("" if frame is None else f", frame {frame}")
    return _draw(drawing, target, views=views, size=size, max_triangles=max_triangles)


def render_usd(
    path_usd: str | os.PathLike,
    path_png: str | os.PathLike,
    *,
    frame: int | None = None,
    views: Sequence[str] = ("front", "side"),
    size: tuple[int, int] = (1200, 800),
    max_triangles: int = 30_000,
) -> Path:
    """Draw a stage written by rigwarp (``rig`` or ``inspect`` output) to a PNG.

    Reads every mesh (skinned ones posed at ``frame`` by UsdSkel's own skinning,
    ``UsdSkel.SkinningQuery.ComputeSkinnedPoints``), every Skeleton's bones at that time, and the
    inspection prims of :func:`rigwarp.usdskel.add_skeleton_debug_prims` (end spheres with their
    ``rigwarp:nodeId`` and ``rigwarp:label``, the tree curves) where the stage has them. A rigged
    stage without debug prims gets its leaf joints named instead of numbered end nodes.

    Args:
        path_usd: A ``.usda`` / ``.usdc`` / ``.usd`` stage.
        path_png: Target ``.png``; written atomically.
        frame: Time code to draw; ``None`` draws the bind pose (skinned meshes as authored). Must
            lie within the stage's start..end time codes.
        views, size, max_triangles: As for :func:`render_preview`.

    Returns:
        ``path_png``.

    Raises:
        InputError: If the stage cannot be opened, holds no mesh, or the frame is outside its time range.
    """
    from pxr import Usd, UsdGeom, UsdSkel

    target = _check_png_target(path_png)
    source = Path(path_usd)
    stage = open_usd_stage(source)
    for view in views:
        if view not in VIEWS:
            raise InputError(f"unknown view {view!r}; use one of {', '.join(VIEWS)}")
    time = _time_code(stage, source, frame)
    xform_cache = UsdGeom.XformCache(time)
    skel_cache = UsdSkel.Cache()
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Root):
            skel_cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)

    def to_world(prim, points: np.ndarray) -> np.ndarray:
        matrix = np.array(xform_cache.GetLocalToWorldTransform(prim)).T  # Gf row-vector -> column-vector
        return points @ matrix[:3, :3].T + matrix[:3, 3]

    vertex_blocks, face_blocks, offset = [], [], 0
    bones, joints, tree, markers = [], [], [], []
    for prim in stage.Traverse():
        if any(str(p.name) == "Prototypes" for p in prim.GetPath().GetAncestorsRange()):
            continue
        if prim.IsA(UsdGeom.Mesh):
            posed = _posed_mesh(prim, stage, skel_cache, time, frame, to_world)
            if posed is None:
                continue
            world, counts, indices = posed
            vertex_blocks.append(world)
            face_blocks.append(_triangulate(counts, indices) + offset)
            offset += len(world)
        elif prim.IsA(UsdSkel.Skeleton):
            drawn = _skeleton_at(prim, skel_cache, xform_cache, frame, to_world)
            if drawn is None:
                continue
            segments, positions, leaf_markers = drawn
            bones.append(segments)
            joints.append(positions)
            markers += leaf_markers
        elif prim.IsA(UsdGeom.Sphere) and prim.GetParent().GetName() == "Ends":
            node_attr = prim.GetAttribute("rigwarp:nodeId")
            label_attr = prim.GetAttribute("rigwarp:label")
            node = node_attr.Get() if node_attr else None
            tag = label_attr.Get() if label_attr else None
            position = to_world(prim, np.zeros((1, 3)))[0]
            text = str(node) if tag is None else f"{node} {tag}"
            color = _END_COLOR if tag is None else _LABEL_COLORS.get(tag, _OTHER_LABEL_COLOR)
            markers.append(_Marker(position, text, color))
        elif prim.IsA(UsdGeom.BasisCurves) and prim.GetName() == "Tree":
            points = np.asarray(UsdGeom.BasisCurves(prim).GetPointsAttr().Get() or [], dtype=np.float64)
            if len(points) and len(points) % 2 == 0:
                tree.append(to_world(prim, points).reshape(-1, 2, 3))
    if not vertex_blocks:
        raise InputError(f"{source}: the stage has no mesh to draw")
    if any(m.color != _BONE_COLOR for m in markers):  # numbered end nodes say more than leaf joint names
        markers = [m for m in markers if m.color != _BONE_COLOR]
    up_axis = str(UsdGeom.GetStageUpAxis(stage)).upper()
    default = stage.GetDefaultPrim()
    name = default.GetName() if default else source.stem
    drawing = _Drawing(
        np.concatenate(vertex_blocks),
        np.concatenate(face_blocks),
        up_axis=up_axis if up_axis in ("Y", "Z") else "Y",
        title=f"{name}" + ("" if frame is None else f", frame {frame}"),
        bones=np.concatenate(bones) if bones else np.zeros((0, 2, 3)),
        joints=np.concatenate(joints) if joints else np.zeros((0, 3)),
        tree=np.concatenate(tree) if tree else np.zeros((0, 2, 3)),
        markers=markers,
    )
    return _draw(drawing, target, views=views, size=size, max_triangles=max_triangles)


def render_gltf(
    path_gltf: str | os.PathLike,
    path_png: str | os.PathLike,
    *,
    frame: int | None = None,
    views: Sequence[str] = ("front", "side"),
    size: tuple[int, int] = (1200, 800),
    max_triangles: int = 30_000,
) -> Path:
    """Draw a glTF / GLB file (``rigwarp rig -o OUT.glb``, or any skinned glTF) to a PNG, in its bind pose.

    The mesh comes from :func:`rigwarp.mesh_io.load_mesh` (every primitive placed by its node), the
    bones from the file's skin read as a skeleton (:func:`rigwarp.skeleton_io.load_skeleton`), leaf
    joints named. Both are in the file's scene space (Y-up, glTF's convention).

    Args:
        path_gltf: A ``.glb`` / ``.gltf`` file.
        path_png: Target ``.png``; written atomically.
        frame: Must be ``None``: posing needs the USD output's skinning (render the ``.usda``).
        views, size, max_triangles: As for :func:`render_preview`.

    Returns:
        ``path_png``.

    Raises:
        InputError: If the file cannot be read, or a frame is asked for.
    """
    from .mesh_io import load_mesh
    from .skeleton_io import load_skeleton

    target = _check_png_target(path_png)
    for view in views:
        if view not in VIEWS:
            raise InputError(f"unknown view {view!r}; use one of {', '.join(VIEWS)}")
    source = Path(path_gltf)
    if frame is not None:
        raise InputError(
            f"{source}: --frame poses USD stages only; a glTF file is drawn in its bind pose "
            "(render the rig's .usda for a frame)"
        )
    mesh = load_mesh(source)
    bones, joints, markers = np.zeros((0, 2, 3)), np.zeros((0, 3)), []
    try:
        logic = load_skeleton(source)
    except InputError:  # a glTF without a skin: the mesh alone
        logic = None
    if logic is not None:
        joints = logic.world_rest_transforms()[:, :3, 3]
        bones = _bone_segments(joints, logic.parents)
        leaves = np.setdiff1d(np.arange(logic.joint_count), logic.parents[logic.parents >= 0])
        markers = [_Marker(joints[j], logic.joint_names[j], _BONE_COLOR) for j in leaves.tolist()]
    drawing = _Drawing(
        np.asarray(mesh.vertices, dtype=np.float64),
        np.asarray(mesh.faces, dtype=np.int64),
        up_axis="Y",
        title=source.stem,
        bones=bones,
        joints=joints,
        markers=markers,
    )
    return _draw(drawing, target, views=views, size=size, max_triangles=max_triangles)


def render_file(
    path_in: str | os.PathLike,
    path_png: str | os.PathLike,
    *,
    frame: int | None = None,
    views: Sequence[str] = ("front", "side"),
    size: tuple[int, int] = (1200, 800),
    max_triangles: int = 30_000,
) -> Path:
    """Draw any rigwarp output to a PNG: :func:`render_gltf` for ``.glb`` / ``.gltf``, else :func:`render_usd`."""
    suffix = Path(path_in).suffix.lower()
    draw = render_gltf if suffix in (".glb", ".gltf") else render_usd
    return draw(path_in, path_png, frame=frame, views=views, size=size, max_triangles=max_triangles)


def _time_code(stage, source: Path, frame: int | None):
    """The time code of ``frame`` (the default time for ``None``), checked against the stage's range."""
    from pxr import Usd

    if frame is None:
        return Usd.TimeCode.Default()
    first, last = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if not stage.HasAuthoredTimeCodeRange() or not first <= frame <= last:
        span = f"{first:g}..{last:g}" if stage.HasAuthoredTimeCodeRange() else "none (no animation)"
        raise InputError(f"{source}: frame {frame} is outside the stage's time codes {span}")
    return Usd.TimeCode(float(frame))


def _posed_mesh(prim, stage, skel_cache, time, frame, to_world):
    """A mesh prim's world points [stage units] at ``time`` (skinned by UsdSkel where bound and ``frame`` is
    given), with its face counts and indices; ``None`` for a mesh without points."""
    from pxr import UsdGeom, UsdSkel

    mesh = UsdGeom.Mesh(prim)
    points = mesh.GetPointsAttr().Get(time)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(time) or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(time) or [], dtype=np.int64)
    if points is None or len(points) == 0:
        return None
    skinning = skel_cache.GetSkinningQuery(prim)
    skel_prim = None
    if skinning and skinning.HasJointInfluences() and frame is not None:
        binding = UsdSkel.BindingAPI(prim)
        targets = binding.GetSkeletonRel().GetTargets() if binding.GetSkeletonRel() else []
        skel_prim = stage.GetPrimAtPath(targets[0]) if targets else None
    if skel_prim is not None and skel_prim.IsValid():
        query = skel_cache.GetSkelQuery(UsdSkel.Skeleton(skel_prim))
        if skinning.ComputeSkinnedPoints(query.ComputeSkinningTransforms(time), points, time):
            world = to_world(skel_prim, np.asarray(points, dtype=np.float64))
        else:
            world = to_world(prim, np.asarray(points, dtype=np.float64))
    else:
        world = to_world(prim, np.asarray(points, dtype=np.float64))
    return world, counts, indices


def _skeleton_at(prim, skel_cache, xform_cache, frame, to_world):
    """A Skeleton prim's bone segments (B, 2, 3), joint positions (J, 3) [stage units] and leaf-joint markers
    at the cache's time (the bind pose for ``frame`` None); ``None`` where UsdSkel has no query for it."""
    from pxr import UsdSkel

    query = skel_cache.GetSkelQuery(UsdSkel.Skeleton(prim))
    if not query:
        return None
    at_rest = frame is None
    world = np.array(query.ComputeJointWorldTransforms(xform_cache, at_rest)).transpose(0, 2, 1)
    if at_rest:  # "rest" in a rigwarp stage is the bind pose; read bindTransforms to be exact
        bind = UsdSkel.Skeleton(prim).GetBindTransformsAttr().Get()
        if bind is not None and len(bind) == len(world):
            world = np.array(bind).transpose(0, 2, 1)
    positions = to_world(prim, world[:, :3, 3])
    parents = np.asarray(query.GetTopology().GetParentIndices(), dtype=np.int64)
    names = [str(t).rsplit("/", 1)[-1] for t in query.GetJointOrder()]
    leaves = np.setdiff1d(np.arange(len(parents)), parents[parents >= 0])
    markers = [_Marker(positions[j], names[j], _BONE_COLOR) for j in leaves.tolist()]
    return _bone_segments(positions, parents), positions, markers


def _triangulate(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons given by face vertex counts and indices; (T, 3) int64."""
    if len(counts) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if np.all(counts == 3):
        return indices.reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    triangles = [
        [indices[s], indices[s + k], indices[s + k + 1]]
        for s, n in zip(starts.tolist(), counts.tolist(), strict=True)
        for k in range(1, n - 1)
    ]
    return np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
