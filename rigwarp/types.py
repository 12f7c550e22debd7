"""Data passed between the pipeline stages, and the conventions they share.

Conventions (stated once here, used everywhere):

* Units: everything geometric is in the mesh's own units ("mesh units"); a logic skeleton keeps
  its file's units until it is fitted, after which the rig is in mesh units.
* Voxel grids: axis order (i, j, k) = (x, y, z); voxel (i, j, k) is centred at
  ``origin + (ijk + 0.5) * voxel_length``. Objects are 26-connected, the background 6-connected.
* Voxel size and voxel length: ``voxel_size`` is always *relative*, the voxel edge as a fraction of
  the mesh's extent (its largest bounding-box edge; the API's and CLI's ``--voxel-size``, 0.0065 =
  0.65 %); ``voxel_length`` [mesh units] is always the *absolute* edge (:attr:`VoxelGrid.voxel_length`,
  :attr:`GeometricSkeleton.voxel_length`, the kernels' parameters, the ``rigwarp:voxelLength``
  metadata). :func:`rigwarp.memory.resolve_voxel_length` turns one into the other.
* Limbs: a *limb* is one of the five names of :data:`rigwarp.limb_tags.LIMBS` (head, left_hand,
  right_hand, left_foot, right_foot; loop variables and older text call the name a *tag*); an *end
  node* is a node of the geometric skeleton with one neighbour (:attr:`NodeKind.END`), where a
  limb's tip lies; a *pick* is the user's choice of a limb's end node (an id or a point,
  :mod:`rigwarp.limb_picks`); a *label* is the automatic choice (:mod:`rigwarp.auto_limbs`); a *limb
  joint* is the logic skeleton's joint of a limb (:mod:`rigwarp.limb_tags`). Picks and labels are
  both maps limb -> end node.
* Transforms: numpy ``(4, 4)`` float64 matrices acting on column vectors (``p' = M @ p``); they are
  transposed to USD's row-vector ``Gf.Matrix4d`` only when written.
* Quaternions: ``(x, y, z, w)``, as :class:`scipy.spatial.transform.Rotation` uses them.
* Joints: ordered parents before children; the root's parent is ``-1``.
* Node ids of a :class:`GeometricSkeleton` are row indices of its arrays.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .polyline import polyline_length
from .transforms import world_from_local

__all__ = [
    "GeometricSkeleton",
    "JointAnimation",
    "LogicSkeleton",
    "Material",
    "Mesh",
    "MeshPart",
    "Motion",
    "NodeKind",
    "Primvar",
    "Rig",
    "Segment",
    "Texture",
    "VoxelGrid",
]


@dataclass(frozen=True)
class Primvar:
    """Values carried per vertex or per polygon corner (UVs, normals, colours), as USD primvars are.

    Attributes:
        values: Shape (N, k), float64: k = 2 for UVs (``st``, origin at the image's bottom-left as in
            USD and OBJ; glTF's top-left ``v`` is flipped on reading and writing), 3 for normals
            (unit length) and RGB colours, 4 for RGBA colours (linear, 0..1).
        interpolation: ``"vertex"`` (one row per mesh vertex, N = V, ``indices`` None) or
            ``"faceVarying"`` (one value per corner of :attr:`Mesh.polygon_indices`, through ``indices``).
        indices: Shape (C,), int64 rows of ``values`` per polygon corner; faceVarying only.
    """

    values: np.ndarray
    interpolation: str = "vertex"
    indices: np.ndarray | None = None


@dataclass(frozen=True)
class Texture:
    """An image a material reads.

    Attributes:
        name: Image name (file name without folder where it came from a file).
        path: The image file, where it is one (may be missing on disk: writers warn and leave it out).
        data: The encoded image bytes, where the source embedded them (GLB, data URIs).
        mime_type: ``"image/png"`` or ``"image/jpeg"``.
        uv_set: Key of :attr:`Mesh.uv_sets` whose UVs sample it.
    """

    name: str
    path: object | None = None  # pathlib.Path; typed loosely to keep this module free of IO imports
    data: bytes | None = None
    mime_type: str = "image/png"
    uv_set: str = "st"

    def read_bytes(self) -> bytes | None:
        """The encoded image, from :attr:`data` or the file; ``None`` where neither is readable."""
        if self.data is not None:
            return self.data
        try:
            return None if self.path is None else open(self.path, "rb").read()
        except OSError:
            return None


@dataclass(frozen=True)
class Material:
    """A metallic-roughness material (glTF's core model, which UsdPreviewSurface holds too).

    Attributes:
        name: Material name.
        base_color: RGBA factor, shape (4,), linear 0..1 (multiplies ``base_color_texture``).
        metallic, roughness: Factors 0..1.
        double_sided: Whether back faces are drawn.
        base_color_texture: sRGB colour (+ alpha) image, or ``None``.
        normal_texture: Tangent-space normal map, or ``None``.
        metallic_roughness_texture: Roughness in G, metalness in B (glTF's packing), or ``None``.
    """

    name: str
    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    metallic: float = 0.0
    roughness: float = 0.5
    double_sided: bool = False
    base_color_texture: Texture | None = None
    normal_texture: Texture | None = None
    metallic_roughness_texture: Texture | None = None

    @property
    def textures(self) -> list[tuple[str, Texture]]:
        """``(slot, texture)`` of the textures it has, slot one of base_color, normal, metallic_roughness."""
        slots = ("base_color", "normal", "metallic_roughness")
        return [(s, t) for s in slots if (t := getattr(self, f"{s}_texture")) is not None]


@dataclass(frozen=True)
class MeshPart:
    """One mesh of the source (a glTF mesh node, an OBJ group, a USD Mesh prim), written back as its own mesh.

    Attributes:
        name: The source's name for it.
        polygons: Indices into the mesh's polygons (:attr:`Mesh.polygon_counts`), shape (P_part,), int64.
        skinned: Whether the source bound it to a skeleton; unskinned props are written unskinned, in place.
    """

    name: str
    polygons: np.ndarray
    skinned: bool = True


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh, possibly of several components.

    Attributes:
        vertices [mesh units]: Vertex positions, shape (V, 3), float64.
        faces: Vertex indices of each triangle, shape (F, 3), int64, counter-clockwise seen from outside.
        name: A label for messages and USD prim names (usually the file's stem).
        up_axis: ``"Y"`` or ``"Z"``, as the file declared it (Y where it said nothing).
        meters_per_unit: Scale of one mesh unit in metres, where the file said it, else ``None``.

    The asset the file carried, for the writers (the stages work on ``vertices`` and ``faces`` only):

        polygon_counts: Corners of each source polygon, shape (P,), int64; ``None`` when the
            polygons are the triangles ``faces``.
        polygon_indices: Vertex of each polygon corner, shape (C,) = sum of ``polygon_counts``, int64.
        uv_sets: Primvar name (``"st"``, ``"st1"``...) -> :class:`Primvar` of (., 2) UVs.
        normals: :class:`Primvar` of (., 3) unit normals as the file authored them, or ``None``.
        color_sets: Name -> :class:`Primvar` of (., 3) / (., 4) colours; the first is the display colour.
        materials: The materials; ``polygon_materials`` (P,) int64 indexes them (-1: none).
        parts: The source's meshes; empty means one skinned part of every polygon.
        excluded_groups: Names of source groups left out (helpers, ``exclude_groups``), for messages.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    up_axis: str = "Y"
    meters_per_unit: float | None = None
    polygon_counts: np.ndarray | None = None
    polygon_indices: np.ndarray | None = None
    uv_sets: dict = field(default_factory=dict)
    normals: Primvar | None = None
    color_sets: dict = field(default_factory=dict)
    materials: tuple = ()
    polygon_materials: np.ndarray | None = None
    parts: tuple = ()
    excluded_groups: tuple = ()

    def polygons(self) -> tuple[np.ndarray, np.ndarray]:
        """``(counts (P,), corner vertices (C,))`` of the polygons to write: the source's, else the triangles."""
        if self.polygon_counts is None:
            return np.full(len(self.faces), 3, np.int64), np.asarray(self.faces, np.int64).reshape(-1)
        return np.asarray(self.polygon_counts, np.int64), np.asarray(self.polygon_indices, np.int64)

    def part_list(self) -> list[MeshPart]:
        """:attr:`parts`, or one skinned part of every polygon named after the mesh."""
        if self.parts:
            return list(self.parts)
        return [MeshPart(self.name, np.arange(len(self.polygons()[0]), dtype=np.int64), True)]

    @cached_property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounds [mesh units] of the vertices that faces use, shape (2, 3): row 0 the
        minimum corner, row 1 the maximum. Computed once per mesh (its arrays are not to be edited in place)."""
        return _used_bounds(self.vertices, self.faces)

    @cached_property
    def extent(self) -> float:
        """Largest edge of the bounding box [mesh units]; the model "height" that relative sizes refer to."""
        lo, hi = self.bounds
        return float(np.max(hi - lo))


def _used_bounds(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Bounds [mesh units] (2, 3) of the ``vertices`` (V, 3) that ``faces`` (F, 3) use; of all where there are no faces.

    Unused vertices (stray points some OBJ files carry) do not widen the box. Reduces each
    coordinate column on its own: numpy's ``min(axis=0)`` over a (V, 3) array is ~10x slower.
    """
    vertices = np.asarray(vertices)
    if len(faces):
        used = np.zeros(len(vertices), dtype=bool)
        used[np.asarray(faces).reshape(-1)] = True
        if not used.all():
            vertices = vertices[used]
    columns = [np.ascontiguousarray(vertices[:, axis]) for axis in range(3)]
    return np.array([[c.min() for c in columns], [c.max() for c in columns]], dtype=np.float64)


@dataclass
class VoxelGrid:
    """A boolean voxel grid placed in mesh space.

    Attributes:
        occupancy: Shape (nx, ny, nz), uint8, 1 for object voxels.
        origin [mesh units]: Corner of voxel (0, 0, 0), shape (3,), float64.
        voxel_length [mesh units]: Edge length of a cubic voxel (absolute; see "Voxel size and
            voxel length" in this module's docstring).
    """

    occupancy: np.ndarray
    origin: np.ndarray
    voxel_length: float

    @property
    def voxel_size(self) -> float:
        """Deprecated name of :attr:`voxel_length` [mesh units], read-only; use ``voxel_length``.

        (``voxel_size`` elsewhere in rigwarp is the relative size, a fraction of the mesh's extent.)
        """
        return self.voxel_length

    def __setstate__(self, state: dict) -> None:
        # Grids pickled before the absolute edge was named voxel_length load under the new name.
        if "voxel_size" in state and "voxel_length" not in state:
            state = {**state, "voxel_length": state["voxel_size"]}
            del state["voxel_size"]
        self.__dict__.update(state)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.occupancy.shape)

    @property
    def voxel_count(self) -> int:
        """Number of object voxels."""
        return int(np.count_nonzero(self.occupancy))

    def centers(self, ijk: np.ndarray) -> np.ndarray:
        """Mesh-space centres [mesh units], shape (N, 3), of voxel indices ``ijk`` of shape (N, 3)."""
        return self.origin + (np.asarray(ijk, dtype=np.float64) + 0.5) * self.voxel_length

    def indices(self, points: np.ndarray) -> np.ndarray:
        """Voxel indices, shape (N, 3) int64, of the voxels containing ``points`` (N, 3); may lie outside the grid."""
        return np.floor((np.asarray(points, dtype=np.float64) - self.origin) / self.voxel_length).astype(np.int64)


class NodeKind(enum.IntEnum):
    """Kind of a geometric skeleton node, from its number of tree neighbours."""

    END = 1
    FLOW = 2
    CONNECTION = 3


@dataclass
class Segment:
    """A path of the geometric skeleton from a connection node to an end node.

    Attributes:
        start: Id of the connection node it starts at.
        end: Id of the end node it ends at.
        nodes: Node ids from ``start`` to ``end``, both included, shape (n,), int64.
        length [mesh units]: Arc length along ``nodes``.
    """

    start: int
    end: int
    nodes: np.ndarray
    length: float


@dataclass
class GeometricSkeleton:
    """The curve skeleton of a mesh as a rooted tree.

    Attributes:
        positions [mesh units]: Node positions, shape (N, 3), float64.
        parents: Parent node id of each node, shape (N,), int64; the root's is -1.
        kinds: :class:`NodeKind` of each node, shape (N,), int8.
        thickness [mesh units]: Distance from each node to the mesh surface, from the distance
            transform of the solid grid, shape (N,), float64.
        segments: Every connection-to-end path of the tree.
        root: Id of the root node (a connection node where the tree has one).
        solid: The voxelized mesh.
        curve: The thinned voxels (one voxel wide) the tree was walked from.
        timings [s]: Wall time of each extraction stage.
    """

    positions: np.ndarray
    parents: np.ndarray
    kinds: np.ndarray
    thickness: np.ndarray
    segments: list[Segment]
    root: int
    solid: VoxelGrid
    curve: VoxelGrid
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def node_count(self) -> int:
        return len(self.positions)

    @property
    def voxel_length(self) -> float:
        """Voxel edge length [mesh units] of the grids the skeleton was extracted from."""
        return self.solid.voxel_length

    @property
    def voxel_size(self) -> float:
        """Deprecated name of :attr:`voxel_length` [mesh units], read-only; use ``voxel_length``."""
        return self.solid.voxel_length

    @property
    def end_nodes(self) -> np.ndarray:
        """Ids of the end nodes, shape (E,), int64, ascending."""
        return np.flatnonzero(self.kinds == NodeKind.END)

    @property
    def connection_nodes(self) -> np.ndarray:
        """Ids of the connection nodes, shape (C,), int64, ascending."""
        return np.flatnonzero(self.kinds == NodeKind.CONNECTION)

    def neighbors(self, node: int) -> np.ndarray:
        """Tree neighbours of ``node`` (its parent, then its children), int64."""
        children = np.flatnonzero(self.parents == node)
        parent = self.parents[node]
        return children if parent < 0 else np.concatenate([[parent], children])

    def path(self, a: int, b: int) -> np.ndarray:
        """Node ids along the tree from ``a`` to ``b``, both included, int64."""
        up_a = [a]
        while self.parents[up_a[-1]] >= 0:
            up_a.append(int(self.parents[up_a[-1]]))
        depth_of = {n: d for d, n in enumerate(up_a)}
        up_b = [b]
        while up_b[-1] not in depth_of:
            up_b.append(int(self.parents[up_b[-1]]))
        meet = up_b[-1]
        return np.array(up_a[: depth_of[meet] + 1] + up_b[-2::-1], dtype=np.int64)

    def path_length(self, nodes: np.ndarray) -> float:
        """Arc length [mesh units] of the polyline through ``nodes``."""
        return polyline_length(self.positions[np.asarray(nodes)])


@dataclass
class Motion:
    """Local joint transforms over time, as read from an animation file.

    Attributes:
        frame_time [s]: Time between frames.
        translations [file units]: Local translation of every joint per frame, shape (F, J, 3).
        rotations: Local rotation of every joint per frame, quaternions (x, y, z, w), shape (F, J, 4).
    """

    frame_time: float
    translations: np.ndarray
    rotations: np.ndarray

    @property
    def frame_count(self) -> int:
        return int(self.translations.shape[0])


@dataclass
class LogicSkeleton:
    """A joint hierarchy from an animation file (BVH) or a USD Skeleton.

    Attributes:
        joint_names: Unique joint names, length J, parents before children. BVH End Sites are
            joints named ``<parent>_end`` with ``is_end_site`` set.
        parents: Parent index of each joint, shape (J,), int64; the root's is -1.
        rest_transforms [file units]: Local rest transform of each joint relative to its parent,
            shape (J, 4, 4), column-vector convention (for BVH: a translation by the OFFSET).
        is_end_site: Whether the joint is a BVH End Site (a leaf that carries no channels), shape (J,).
        motion: The file's animation, or ``None`` where it has none.
        source: Path or label of the file it came from.
    """

    joint_names: list[str]
    parents: np.ndarray
    rest_transforms: np.ndarray
    is_end_site: np.ndarray
    motion: Motion | None = None
    source: str = ""

    @property
    def joint_count(self) -> int:
        return len(self.joint_names)

    @property
    def offsets(self) -> np.ndarray:
        """Rest translation of each joint relative to its parent [file units], shape (J, 3)."""
        return self.rest_transforms[:, :3, 3]

    def world_rest_transforms(self) -> np.ndarray:
        """World rest transform of every joint, shape (J, 4, 4), by composing parents first."""
        return world_from_local(self.rest_transforms, self.parents)

    def children(self, joint: int) -> np.ndarray:
        return np.flatnonzero(self.parents == joint)

    def index(self, name: str) -> int:
        return self.joint_names.index(name)


@dataclass
class Rig:
    """A logic skeleton fitted into a mesh.

    Attributes:
        joint_names: Joint names of the logic skeleton, length J, parents before children.
        parents: Parent index of each joint, shape (J,), int64; root -1.
        bind_transforms [mesh units]: World transform of each joint in the mesh's pose, shape (J, 4, 4)
            (UsdSkel ``bindTransforms``).
        rest_transforms [mesh units]: Local transform of each joint relative to its parent in the same
            pose, shape (J, 4, 4) (UsdSkel ``restTransforms``).
        logic: The logic skeleton that was fitted.
        geometric: The geometric skeleton it was fitted to.
        limb_nodes: End-node id of each limb tag (``head``, ``left_hand``...).
        limb_joints: Logic joint index that ends each limb tag's chain, and ``"hips"``.
        hip_node: Geometric node id taken as the hip.
        chest_node: Geometric node id where the head and arm chains part.
        diagnostics: Counts from the fit, e.g. ``joints_moved_inside`` (joints placed off the
            solid and moved into it; see :func:`rigwarp.fit.fit`).
    """

    joint_names: list[str]
    parents: np.ndarray
    bind_transforms: np.ndarray
    rest_transforms: np.ndarray
    logic: LogicSkeleton
    geometric: GeometricSkeleton | None
    limb_nodes: dict[str, int]
    limb_joints: dict[str, int]
    hip_node: int = -1
    chest_node: int = -1
    diagnostics: dict[str, int] = field(default_factory=dict)

    @property
    def joint_count(self) -> int:
        return len(self.joint_names)

    @property
    def positions(self) -> np.ndarray:
        """World joint positions in the bind pose [mesh units], shape (J, 3)."""
        return self.bind_transforms[:, :3, 3]


@dataclass
class JointAnimation:
    """Local transforms of a rig's joints over time (what a UsdSkel ``SkelAnimation`` holds).

    Attributes:
        translations [mesh units]: Local translation of every rig joint per frame, shape (F, J, 3).
        rotations: Local rotation per frame, quaternions (x, y, z, w), shape (F, J, 4).
        scales: Local scale per frame, shape (F, J, 3).
        frames_per_second: Playback rate; frame ``f`` is at time code ``start_frame + f``.
        start_frame: Time code of the first frame.
    """

    translations: np.ndarray
    rotations: np.ndarray
    scales: np.ndarray
    frames_per_second: float
    start_frame: int = 0

    @property
    def frame_count(self) -> int:
        return int(self.translations.shape[0])
