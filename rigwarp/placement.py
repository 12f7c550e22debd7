"""Joint placement beyond plain normalized arc length (``joint_placement="refined"``).

Hip point and hips joint (used by :func:`rigwarp.fit.fit` before any chain is placed):
:func:`fused_legs_shift` moves the hip point up the spine where touching thighs make the legs'
curves split below the crotch, and :func:`hips_below_node` puts the hips joint below the junction
of the legs' and the spine's curves, which lies above the hip sockets.

After the chains are placed, :func:`shoulder_on_torso` moves the shoulder of an arm fused with
the torso (its curve leaves the spine's low on the flank) beside the torso, at the logic skeleton's
shoulder level.

Inner joints of each chain:

Normalized arc length puts an elbow or a knee where the logic skeleton's proportions say, not where
the body bends. :func:`refine_fractions` looks, in a window around each inner joint's arc-length
estimate, for geometric evidence of a joint along the chain's geometric path:

1. **Bend**: the turning angle of the path, measured between chords of length ``r`` before and after
   each point (``r`` = :data:`BEND_SCALE` of the path length, at least 3 voxels, so the voxel
   staircase does not count as bending). A peak of at least :data:`BEND_MIN_DEGREES` strictly inside
   the window moves the joint onto it: a bent elbow, knee or ankle, a shoulder where the arm leaves
   the torso.
2. **Thickness minimum**: where the path is straight, the distance to the surface (smoothed over
   about two voxels) dips at a joint between two thicker parts (the knee between thigh and calf).
   A minimum strictly inside the window, lower than the highest thickness on *both* sides within
   the window by at least :data:`THICKNESS_MIN_DIP` of itself (and half a voxel), moves the joint onto it.
3. Otherwise the arc-length estimate stays.

The window is :data:`WINDOW` of the path length on either side, and never more than half the way
to the neighbouring joints, so closely spaced joints (fingers, a zero-length clavicle) barely move
and the joints keep their order. The first and last joints (the chain's ends, mapped onto the
connection and end nodes) never move.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .polyline import arc_lengths, at_arc_length
from .types import VoxelGrid

__all__ = [
    "BEND_MIN_DEGREES",
    "BEND_SCALE",
    "FUSED_LEGS_EXTREME",
    "FUSED_LEGS_LONGEST",
    "FUSED_LEGS_RATIO",
    "HIP_DROP",
    "INSIDE_TOLERANCE",
    "PELVIS_DIP",
    "PELVIS_RISE",
    "SHOULDER_DROP",
    "THICKNESS_MIN_DIP",
    "WINDOW",
    "SolidDistance",
    "fused_legs_shift",
    "hips_below_node",
    "nearest_on_polyline",
    "pull_inside",
    "refine_fractions",
    "shoulder_on_torso",
]

WINDOW = 0.12
"""Half-width of the search window, as a share of the path length."""

BEND_SCALE = 0.06
"""Chord length of the bend measure, as a share of the path length (at least 3 voxels)."""

BEND_MIN_DEGREES = 25.0
"""Smallest turning angle that counts as a bend."""

THICKNESS_MIN_DIP = 0.08
"""Smallest depth of a thickness minimum, relative to the thickness there."""


def refine_fractions(
    polyline: np.ndarray, thickness: np.ndarray, fractions: np.ndarray, *, chain: str, voxel_length: float
) -> np.ndarray:
    """Refined normalized positions (k,) of a chain's joints along its geometric path.

    Args:
        polyline [mesh units]: The geometric path of the chain, shape (n, 3), from its start node.
        thickness [mesh units]: Distance to the surface at each path node, shape (n,).
        fractions: Arc-length fractions 0..1 of the chain's joints, shape (k,), non-decreasing, first 0, last 1.
        chain: ``"spine"``, ``"head"``, ``"left_hand"``, ``"right_hand"``, ``"left_foot"``, ``"right_foot"``
            (the same rules serve every chain; kept for diagnostics and chain-specific tuning).
        voxel_length [mesh units]: Voxel edge of the extraction; must be > 0.

    Returns:
        Fractions of the same shape, non-decreasing, first and last unchanged; each inner joint either
        kept or moved within its window to a bend or a thickness minimum (see the module docstring).

    Raises:
        InputError: If the shapes disagree or ``voxel_length`` is not positive.
    """
    polyline = np.asarray(polyline, dtype=np.float64)
    thickness = np.asarray(thickness, dtype=np.float64)
    out = np.asarray(fractions, dtype=np.float64).copy()
    if polyline.ndim != 2 or polyline.shape[1] != 3:
        raise InputError(f"polyline must have shape (n, 3), got {polyline.shape}")
    if thickness.shape != (len(polyline),):
        raise InputError(f"thickness must have shape ({len(polyline)},), got {thickness.shape}")
    if not voxel_length > 0:
        raise InputError(f"voxel_length must be positive, got {voxel_length}")
    if len(out) < 3 or len(polyline) < 3:
        return out
    along = arc_lengths(polyline)
    length = along[-1]
    if length < 6 * voxel_length:
        return out

    # Uniform resampling at one voxel, so angles and smoothing are in physical units.
    count = int(np.ceil(length / voxel_length)) + 1
    u = np.linspace(0.0, length, count)
    step = u[1] - u[0]
    points = at_arc_length(polyline, along, u)
    radius = _smooth(np.interp(u, along, thickness), max(1, round(voxel_length / step)))
    bend = _bend_degrees(points, max(3, round(max(3 * voxel_length, BEND_SCALE * length) / step)))

    original = out.copy()
    for k in range(1, len(out) - 1):
        centre = original[k] * length
        half = min(
            WINDOW * length,
            0.5 * (original[k] - out[k - 1]) * length,
            0.5 * (original[k + 1] - original[k]) * length,
        )
        if half < 2 * voxel_length:
            continue
        window = np.flatnonzero(np.abs(u - centre) <= half)
        if len(window) < 5:
            continue
        moved = _bend_peak(bend, window)
        if moved is None:
            moved = _thickness_minimum(radius, window, voxel_length)
        if moved is not None:
            out[k] = u[moved] / length
        out[k] = min(max(out[k], out[k - 1]), original[k + 1])
    return out


def _smooth(values: np.ndarray, half_width: int) -> np.ndarray:
    """Moving average over ``2 * half_width + 1`` samples, edges by reflection."""
    padded = np.pad(values, half_width, mode="reflect") if len(values) > half_width else values
    kernel = np.ones(2 * half_width + 1) / (2 * half_width + 1)
    smoothed = np.convolve(padded, kernel, mode="valid")
    return smoothed if len(smoothed) == len(values) else values


def _bend_degrees(points: np.ndarray, k: int) -> np.ndarray:
    """Turning angle [deg] at each sample between the chords to ``k`` samples back and ahead (0 near the ends)."""
    bend = np.zeros(len(points))
    if len(points) <= 2 * k:
        return bend
    back = points[k:-k] - points[: -2 * k]
    ahead = points[2 * k :] - points[k:-k]
    norms = np.linalg.norm(back, axis=1) * np.linalg.norm(ahead, axis=1)
    cosine = np.einsum("ij,ij->i", back, ahead) / np.where(norms > 0, norms, 1.0)
    bend[k:-k] = np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))
    return bend


def _bend_peak(bend: np.ndarray, window: np.ndarray) -> int | None:
    """Sample of the strongest bend strictly inside the window, if it reaches BEND_MIN_DEGREES."""
    values = bend[window]
    best = int(np.argmax(values))
    if values[best] < BEND_MIN_DEGREES or best in (0, len(values) - 1):
        return None
    return int(window[best])


def _thickness_minimum(radius: np.ndarray, window: np.ndarray, voxel_length: float) -> int | None:
    """Sample of a clear thickness minimum strictly inside the window, else None."""
    values = radius[window]
    best = int(np.argmin(values))
    if best in (0, len(values) - 1):
        return None
    dip = min(values[:best].max(), values[best + 1 :].max()) - values[best]
    if dip < max(THICKNESS_MIN_DIP * values[best], 0.5 * voxel_length):
        return None
    return int(window[best])


FUSED_LEGS_RATIO = 0.85
"""Legs shorter than this share of the logic skeleton's leg-to-upper-body proportion may have fused thighs."""

FUSED_LEGS_EXTREME = 0.15
"""Legs shorter than this share of the logic proportion are fused whatever their thickness says.

Below it the legs' curves split near the feet (legs together, crossed in a walk) and the path up
crosses ankles and knees, so the thickness test fails. It is half the smallest share of a pose
without fused legs measured on the broad benchmark (0.31: the short-legged Kenney zombie with CMU's
skeleton), so a short-legged character is not taken for fused legs. With ORACLE ends (seed 1, 442
cases): own mean 3.65 -> 3.57 %, p95 12.5 -> 12.1 %; CMU 6.08 -> 6.05 %; mocapbank 4.88 -> 4.82 %; shares
0.15 to 0.5 scored alike on own, so the lowest safe one is kept. Seed 2 (443 cases, own, this rule and
the hip-spread gate of :mod:`rigwarp.fit` together against neither): 3.535 -> 3.516 %."""

FUSED_LEGS_LONGEST = 0.9
"""Largest share of the spine path an extreme fusion may move the hip point up (the chest stays above)."""

PELVIS_RISE = 0.15
"""Smallest rise of the thickness above the hip node, relative to it, that confirms fused thighs."""

PELVIS_DIP = 0.12
"""Largest fall of the thickness, relative to the node's, allowed before that rise (a waist is no trunk)."""

HIP_DROP = 0.6
"""How far the hips joint lies below the hip point, as a share of its thickness."""


def fused_legs_shift(
    spine: np.ndarray,
    spine_thickness: np.ndarray,
    leg_length: float,
    upper_length: float,
    logic_ratio: float,
    *,
    voxel_length: float,
) -> float:
    """Arc length [mesh units] by which the hip point lies above the hip node where the thighs are fused.

    Where the thighs touch, the curve skeleton runs down between them as one trunk and the legs'
    curves split only below the crotch. Two signs must agree:

    * proportions: the legs' paths are too short and the hip -> head path too long for the logic
      skeleton, ``leg / upper < FUSED_LEGS_RATIO * logic_ratio``; the shift ``s`` that restores them
      solves ``(leg + s) / (upper - s) = logic_ratio``;
    * thickness: going up the spine path from the node (one thigh thick) the thickness rises to the
      pelvis's, by at least :data:`PELVIS_RISE` within ``s``, without first falling by more than
      :data:`PELVIS_DIP` (from a true junction of legs and spine it stays or falls toward the waist).
      This keeps a logic skeleton with longer legs than the body's from moving a good hip node.
      The shift is then at most half the spine path.

    Legs shorter than :data:`FUSED_LEGS_EXTREME` of the proportion are fused without the thickness
    test (split near the feet, the path up crosses knees and ankles); the shift is then at most
    :data:`FUSED_LEGS_LONGEST` of the spine path.

    Args:
        spine [mesh units]: Spine path from the hip node, shape (n, 3).
        spine_thickness [mesh units]: Distance to the surface at each path node, shape (n,).
        leg_length [mesh units]: Mean geometric path length hip node -> foot end.
        upper_length [mesh units]: Geometric path length hip node -> head end.
        logic_ratio: The logic skeleton's leg chain length over its hips -> head chain length.
        voxel_length [mesh units]: Voxel edge of the extraction; must be > 0.

    Returns:
        The shift ``s`` >= 0 (0 where the thighs are not fused).
    """
    spine = np.asarray(spine, dtype=np.float64)
    spine_thickness = np.asarray(spine_thickness, dtype=np.float64)
    if upper_length <= 0 or logic_ratio <= 0 or leg_length / upper_length >= FUSED_LEGS_RATIO * logic_ratio:
        return 0.0
    shift = (logic_ratio * upper_length - leg_length) / (1.0 + logic_ratio)
    if len(spine) < 2 or not voxel_length > 0 or spine_thickness[0] <= 0:
        return 0.0
    along = arc_lengths(spine)
    if leg_length / upper_length < FUSED_LEGS_EXTREME * logic_ratio:
        return float(shift) if shift < FUSED_LEGS_LONGEST * along[-1] else 0.0
    if shift >= 0.5 * along[-1]:
        return 0.0
    count = int(min(shift, along[-1]) / voxel_length) + 1
    if count < 3:
        return 0.0
    radius = _smooth(np.interp(np.arange(count) * voxel_length, along, spine_thickness), 2)
    peak = int(np.argmax(radius))
    if radius[peak] < (1.0 + PELVIS_RISE) * radius[0] or radius[: peak + 1].min() < (1.0 - PELVIS_DIP) * radius[0]:
        return 0.0
    return float(shift)


def hips_below_node(polyline: np.ndarray, thickness: float) -> np.ndarray:
    """Hips joint [mesh units] (3,) below a hip point, from the spine path (n, 3) that starts there.

    The legs' curves meet the spine's at about the centre of the largest ball that fits the pelvis,
    which touches the crotch; the hip sockets, and with them the hips joint of a logic skeleton, lie
    lower: :data:`HIP_DROP` of that ball's radius ``thickness`` [mesh units] below it, against the
    spine's direction over its first two radii. (0.6 measured on the posed benchmark characters,
    whose hip nodes lie 0.3 to 1.4 radii above their hips joints; 0.4 to 0.8 score within 0.05 % of
    height of each other.)
    """
    polyline = np.asarray(polyline, dtype=np.float64)
    start = polyline[0]
    if len(polyline) < 2 or thickness <= 0:
        return start.copy()
    along = arc_lengths(polyline)
    ahead = at_arc_length(polyline, along, min(2.0 * thickness, along[-1]))
    direction = ahead - start
    norm = np.linalg.norm(direction)
    return start - HIP_DROP * thickness * direction / norm if norm > 0 else start.copy()


SHOULDER_DROP = 0.25
"""How far below its torso level, as a share of its lateral offset, an arm's shoulder may lie on the curve."""


def shoulder_on_torso(
    torso: np.ndarray,
    level: float,
    offset: float,
    elbow: np.ndarray,
    curve_shoulder: np.ndarray,
    *,
    solid: SolidDistance | None = None,
) -> np.ndarray:
    """Shoulder joint [mesh units] (3,): the one on the arm's curve, or one beside the torso where the arm is fused.

    Where an arm hangs against the torso the curve skeleton merges them, and the arm's curve leaves
    the spine's well below the shoulder: the shoulder, measured from the hand along that curve,
    lands low on the flank. The logic skeleton says where the shoulder sits: at ``level`` (0..1)
    of the way along the torso's joint line (hips to head end) and ``offset`` [mesh units] beside
    it. Where the curve's shoulder lies lower along the torso than that level by more than
    :data:`SHOULDER_DROP` of ``offset``, the shoulder goes to the torso line's point at ``level``,
    moved ``offset`` toward the elbow, perpendicular to the torso line.

    That point is taken as it is only where it lies in the body (within :data:`INSIDE_TOLERANCE`
    of the ``solid``): an arm fused with the torso widens the body at the shoulder level, so a
    shoulder beside the torso there is inside it. A point off the body means the body's
    proportions are not the logic skeleton's (a big head or a long neck puts the logic level in the
    neck, as on CesiumMan; a slim torso is narrower than the scaled offset). The logic skeleton
    still says roughly where, and the arm's curve where the arm really leaves the torso: the
    shoulder goes to the first point inside on the line from the point beside the torso to the
    curve's shoulder (:func:`pull_inside`). (Without this, 61 of the 322 rigged cases of issue 24
    put a shoulder 2 to 11 voxels outside the body; on the benchmark this choice scored better than
    keeping the curve's shoulder or pulling the point toward the torso line.)

    Args:
        torso [mesh units]: Fitted joints from the hips up the spine to the head end, shape (n, 3).
        level: Arc-length fraction of the torso line at the shoulder's height in the logic skeleton.
        offset [mesh units]: The shoulder's distance from the torso line in the logic skeleton, scaled.
        elbow [mesh units]: The fitted elbow, shape (3,).
        curve_shoulder [mesh units]: The shoulder placed on the arm's curve, shape (3,).
        solid: The body's solid; ``None`` (or an empty solid) skips the inside check.

    Returns:
        The shoulder position, shape (3,).
    """
    torso = np.asarray(torso, dtype=np.float64)
    curve_shoulder = np.asarray(curve_shoulder, dtype=np.float64)
    along = arc_lengths(torso)
    if len(torso) < 2 or along[-1] <= 0 or offset <= 0:
        return curve_shoulder.copy()
    at = float(np.clip(level, 0.0, 1.0)) * along[-1]
    point = at_arc_length(torso, along, at)
    segment = min(int(np.searchsorted(along, at, side="right")) - 1, len(torso) - 2)
    tangent = torso[segment + 1] - torso[segment]
    tangent /= max(np.linalg.norm(tangent), 1e-12)
    if (curve_shoulder - point) @ tangent >= -SHOULDER_DROP * offset:
        return curve_shoulder.copy()
    side = np.asarray(elbow, dtype=np.float64) - point
    side -= (side @ tangent) * tangent
    norm = np.linalg.norm(side)
    if norm <= 0:
        return curve_shoulder.copy()
    moved = point + offset * side / norm
    if solid is None or solid.empty or solid.distance(moved)[0] <= INSIDE_TOLERANCE:
        return moved
    # Off the body: the first body point on the way to where the arm's curve really leaves the torso.
    return pull_inside(moved, curve_shoulder, solid)


INSIDE_TOLERANCE = 1.0
"""Farthest a joint may lie from the solid [voxels] (from the centre of the nearest object voxel) before it is moved."""


class SolidDistance:
    """Distance from points to a solid grid's object voxels, searched only around the points that need it.

    Most joints lie in object voxels, which a lookup answers. For a point in an empty voxel the
    nearest object voxel is searched in a cube of growing half-width ``r`` around it (4, 8, 16...
    voxels), accepted once it lies within ``r`` (so nothing outside the cube can be nearer): exact,
    and a few microseconds for joints a few voxels out, where a whole-grid
    ``scipy.ndimage.distance_transform_edt`` with indices takes 0.3 to 0.8 s at 0.65 % voxels on
    the benchmark machine, twenty times a whole fit.

    Args:
        solid: The voxelized mesh (:class:`rigwarp.types.VoxelGrid`, voxel (i, j, k) centred at
            ``origin + (ijk + 0.5) * voxel_length``).
    """

    def __init__(self, solid: VoxelGrid):
        self.solid = solid
        self._occupancy = np.pad(np.asarray(solid.occupancy) != 0, 1)
        self.empty = not self._occupancy.any()

    def _padded_indices(self, points: np.ndarray) -> np.ndarray:
        """Padded-grid indices (N, 3) of the voxels holding ``points`` (N, 3), clamped to the grid."""
        ijk = self.solid.indices(np.asarray(points, dtype=np.float64).reshape(-1, 3)) + 1
        return np.clip(ijk, 0, np.array(self._occupancy.shape) - 1)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (N, 3) [mesh units] lies in an object voxel, shape (N,), bool."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ijk = self.solid.indices(points) + 1
        within = np.all((ijk >= 0) & (ijk < np.array(self._occupancy.shape)), axis=1)
        ijk = self._padded_indices(points)
        return within & self._occupancy[ijk[:, 0], ijk[:, 1], ijk[:, 2]]

    def nearest_object_voxel(self, points: np.ndarray) -> np.ndarray:
        """Centre [mesh units] (N, 3) of the object voxel nearest each point (N, 3).

        A cube of half-width ``r`` voxels around the point's voxel holds every centre nearer than
        ``r + 0.5`` voxels, so a nearest one found within that is the nearest of all. Ties go to
        the first in (i, j, k) order. Raises ValueError if the solid is empty.
        """
        if self.empty:
            raise ValueError("the solid has no object voxels")
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        shape = np.array(self._occupancy.shape)
        # Padded voxel coordinates: voxel (i, j, k) of the padded grid spans [ijk, ijk + 1).
        local = (points - self.solid.origin) / self.solid.voxel_length + 1.0
        out = np.empty((len(points), 3), dtype=np.int64)
        for n, (q, ijk) in enumerate(zip(local, self._padded_indices(points), strict=True)):
            in_grid = bool(np.all((q >= 0) & (q < shape)))
            r = 4
            while True:
                low, high = np.maximum(ijk - r, 0), np.minimum(ijk + r + 1, shape)
                found = np.argwhere(self._occupancy[low[0] : high[0], low[1] : high[1], low[2] : high[2]]) + low
                whole = bool((low == 0).all() and (high == shape).all())
                if len(found):
                    squared = ((found + 0.5 - q) ** 2).sum(axis=1)
                    best = int(np.argmin(squared))
                    if whole or (in_grid and squared[best] <= (r + 0.5) ** 2):
                        out[n] = found[best] - 1
                        break
                r *= 2
        return self.solid.centers(out)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance [voxels] (N,) from each point (N, 3) to the nearest object voxel's centre; 0 inside one."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(points))
        outside = ~self.inside(points)
        if outside.any() and not self.empty:
            near = self.nearest_object_voxel(points[outside])
            out[outside] = np.linalg.norm(points[outside] - near, axis=1) / self.solid.voxel_length
        elif outside.any():
            out[outside] = np.inf
        return out


def pull_inside(point: np.ndarray, toward: np.ndarray, solid: SolidDistance, *, within: float = 0.0) -> np.ndarray:
    """First point [mesh units] (3,) inside the solid on the segment from ``point`` to ``toward`` (3,).

    The segment is sampled every half voxel from ``point``; the first sample in an object voxel (or,
    with ``within`` > 0, within that many voxels of one) is returned. Where none is (``toward``
    itself lies outside), the centre of the object voxel nearest ``point`` is. The joint so moves as
    little as the line allows, and keeps its direction from ``toward`` (its parent, or the nearest
    point of its curve). A carried bone pulled back with ``within`` = one voxel keeps about a voxel
    of length where its parent sits at the surface (an eye's end bone keeps pointing forward).
    """
    point = np.asarray(point, dtype=np.float64)
    toward = np.asarray(toward, dtype=np.float64)
    length = float(np.linalg.norm(toward - point))
    count = max(2, int(np.ceil(2.0 * length / solid.solid.voxel_length)) + 1)
    samples = point + np.linspace(0.0, 1.0, count)[:, None] * (toward - point)
    inside = solid.inside(samples) if within <= 0 else solid.distance(samples) <= within
    if inside.any():
        return samples[int(np.argmax(inside))]
    return solid.nearest_object_voxel(point[None])[0]


def nearest_on_polyline(polyline: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The point [mesh units] (3,) of ``polyline`` (n, 3) nearest ``point`` (3,)."""
    polyline = np.asarray(polyline, dtype=np.float64)
    if len(polyline) < 2:
        return polyline[0].copy()
    a, ab = polyline[:-1], np.diff(polyline, axis=0)
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-24), 0.0, 1.0)
    nearest = a + t[:, None] * ab
    return nearest[int(np.argmin(np.linalg.norm(nearest - point, axis=1)))]
