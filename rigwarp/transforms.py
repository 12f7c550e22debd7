"""Transform maths, once: composing, inverting, forward kinematics and decomposition of column-vector (4, 4) matrices.

The ground floor for every stage that moves joints (types, skeleton reading, fitting, retargeting,
the glTF writer); the matrix convention is stated in :mod:`rigwarp.types`.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

# scipy's Rotation is imported where it is used: rigwarp.types imports this module, and importing
# scipy.spatial costs ~0.8 s, which reading a mesh (and `rigwarp pick`'s first view of it) need not pay.

__all__ = [
    "align_directions",
    "compose",
    "decompose",
    "invert",
    "local_from_world",
    "quaternions",
    "shortest_arc",
    "world_from_local",
]


def compose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """A (4, 4) transform from a (3, 3) rotation and a (3,) translation; batched over leading axes."""
    rotation = np.asarray(rotation, dtype=np.float64)
    out = np.zeros((*rotation.shape[:-2], 4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def invert(transform: np.ndarray) -> np.ndarray:
    """Inverse of rigid (or rotation-scale) (..., 4, 4) transforms."""
    return np.linalg.inv(transform)


def local_from_world(world: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Local transforms ``inv(world[parent]) @ world[j]`` (root: its world transform), shape (..., J, 4, 4)."""
    world = np.asarray(world, dtype=np.float64)
    local = world.copy()
    parents = np.asarray(parents)
    child = np.flatnonzero(parents >= 0)
    local[..., child, :, :] = np.linalg.inv(world[..., parents[child], :, :]) @ world[..., child, :, :]
    return local


def world_from_local(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Forward kinematics: world transforms by composing local ones parents first, shape (..., J, 4, 4).

    ``world[j] = world[parents[j]] @ local[j]``, the root's (parent -1) world transform being its
    local one; ``parents`` (J,) lists parents before children. The one implementation in rigwarp.
    """
    world = np.empty_like(np.asarray(local, dtype=np.float64))
    for j, p in enumerate(parents):
        world[..., j, :, :] = local[..., j, :, :] if p < 0 else world[..., p, :, :] @ local[..., j, :, :]
    return world


def decompose(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split (..., 4, 4) affine transforms ``M = T @ R @ diag(s)`` into their parts.

    Returns:
        Translations (..., 3); rotations (..., 3, 3), the linear part with each column divided by its
        norm (a zero column is left as it is); scales (..., 3), the column norms. Shear and reflection
        are not detected here: callers that cannot hold them check ``rotations`` (orthonormal,
        determinant +1).
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    linear = matrices[..., :3, :3]
    scales = np.linalg.norm(linear, axis=-2)  # column norms: M = R @ diag(s)
    rotations = linear / np.where(scales > 0, scales, 1.0)[..., None, :]
    return matrices[..., :3, 3].copy(), rotations, scales


def quaternions(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), ``(x, y, z, w)``, of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    rotations = np.asarray(rotations, dtype=np.float64)
    flat = rotations.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_quat().reshape(*rotations.shape[:-2], 4)


def align_directions(targets: np.ndarray, sources: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The rotation (3, 3) that best carries ``sources`` (n, 3) onto ``targets`` (n, 3).

    One pair gives the shortest-arc rotation; two or more the least-squares (Kabsch) rotation of
    the unit directions. Zero-length vectors are ignored; with none left the identity is returned.
    A pair of opposite directions has no unique shortest arc: scipy then picks one.
    """
    from scipy.spatial.transform import Rotation

    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    sources = np.atleast_2d(np.asarray(sources, dtype=np.float64))
    t_len = np.linalg.norm(targets, axis=1)
    s_len = np.linalg.norm(sources, axis=1)
    keep = (t_len > 1e-12) & (s_len > 1e-12)
    if not keep.any():
        return np.eye(3)
    t = targets[keep] / t_len[keep, None]
    s = sources[keep] / s_len[keep, None]
    w = None if weights is None else np.asarray(weights, dtype=np.float64)[keep]
    if len(t) >= 2 and np.linalg.matrix_rank(np.concatenate([t, s]), tol=1e-6) < 2:
        # All directions parallel: Kabsch is ill-posed, the shortest arc of one pair is the answer.
        t, s, w = t[:1], s[:1], None
    with warnings.catch_warnings():
        # Near-degenerate sets (two almost parallel directions) are expected here; the answer is
        # still the least-squares rotation, so scipy's warning would only be noise.
        warnings.simplefilter("ignore", UserWarning)
        rotation, _ = Rotation.align_vectors(t, s, weights=w)
    return rotation.as_matrix()


_ANTIPARALLEL = 1e-2
"""1 + cos below which :func:`shortest_arc` leaves the pair to scipy (beyond ~172 degrees): the closed
form divides by 1 + cos, so its round-off grows as 1e-16 / (1 + cos)."""


def shortest_arc(target: np.ndarray, source: np.ndarray) -> np.ndarray:
    """The shortest-arc rotation (3, 3) carrying direction ``source`` (3,) onto ``target`` (3,).

    :func:`align_directions`' answer for one pair (identity for a zero-length vector; scipy's pick for
    nearly opposite directions) within round-off (below 1e-13), in closed form ``I + K + K^2 / (1 + cos)``
    with ``K`` the cross-product matrix of ``source x target``: for callers that align joint after
    joint, where scipy's ``align_vectors`` costs about half a millisecond a call.
    """
    # Plain floats: on 3-vectors numpy's per-call overhead is most of the cost.
    tx, ty, tz = (float(v) for v in target)
    sx, sy, sz = (float(v) for v in source)
    t_len, s_len = math.sqrt(tx * tx + ty * ty + tz * tz), math.sqrt(sx * sx + sy * sy + sz * sz)
    if t_len <= 1e-12 or s_len <= 1e-12:
        return np.eye(3)
    tx, ty, tz, sx, sy, sz = tx / t_len, ty / t_len, tz / t_len, sx / s_len, sy / s_len, sz / s_len
    cos = sx * tx + sy * ty + sz * tz
    if 1.0 + cos < _ANTIPARALLEL:
        return align_directions(target, source)
    x, y, z = sy * tz - sz * ty, sz * tx - sx * tz, sx * ty - sy * tx
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + k + (k @ k) / (1.0 + cos)
