"""Warp kernels that count a triangle mesh's boundary and same-way edges from sorted half-edge keys.

Each half-edge a->b (a != b) gets the key ``((min(a, b) * base + max(a, b)) << 1) | (a < b)``: one
radix sort groups the half-edges of every undirected edge, and the low bit of each key says which
way that half-edge runs. A group of one is a boundary edge; a group of two whose low bits agree is a
manifold edge both triangles traverse the same way. Degenerate half-edges (a == b) get
:data:`NO_EDGE`, which sorts last and is skipped. The counts are integer atomics, so CPU and CUDA agree.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

NO_EDGE = wp.constant(wp.int64(9223372036854775807))
"""Key of a degenerate half-edge (both ends one vertex): the largest int64, so it sorts last."""


@wp.kernel
def half_edge_keys_kernel(faces: wp.array[wp.vec3i], base: wp.int64, keys: wp.array[wp.int64]):
    """Undirected edge key with the direction bit for half-edge ``c`` of triangle ``t``, at ``keys[3 t + c]``.

    Launch with ``dim=len(faces)``; ``base`` is one more than the largest vertex index.
    """
    t = wp.tid()
    face = faces[t]
    for c in range(3):
        start = wp.int64(face[c])
        end = wp.int64(face[(c + 1) % 3])
        key = NO_EDGE
        if start != end:
            low = wp.min(start, end)
            high = wp.max(start, end)
            direction = wp.int64(0)
            if start < end:
                direction = wp.int64(1)
            key = (low * base + high) * wp.int64(2) + direction
        keys[3 * t + c] = key


@wp.kernel
def count_edge_groups_kernel(keys: wp.array[wp.int64], count: int, counts: wp.array[wp.int32]):
    """Add boundary edges to ``counts[0]`` and same-way manifold edges to ``counts[1]``.

    ``keys[:count]`` sorted ascending. Launch with ``dim=count``; the thread at the first key of a
    group measures the group.
    """
    i = wp.tid()
    key = keys[i]
    if key == NO_EDGE:
        return
    edge = key >> wp.int64(1)
    if i > 0:
        if (keys[i - 1] >> wp.int64(1)) == edge:
            return
    size = int(1)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    while i + size < count and (keys[i + size] >> wp.int64(1)) == edge:
        size += 1
    if size == 1:
        wp.atomic_add(counts, 0, 1)
    elif size == 2:
        if (key & wp.int64(1)) == (keys[i + 1] & wp.int64(1)):
            wp.atomic_add(counts, 1, 1)
