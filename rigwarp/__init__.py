"""rigwarp: rig a human-like mesh in any pose with a skeleton from an animation file (UsdSkel out).

The stages, in order (each in its own module): :func:`load_mesh` -> :func:`voxelize_mesh` ->
:func:`thin_voxels` -> :func:`build_skeleton_tree` (together :func:`extract_skeleton`) ->
:func:`load_skeleton` and :func:`fit` (limbs picked or :func:`auto_limbs`) -> :func:`skin_weights`
-> :func:`retarget_motion` -> :func:`write_usd` / :func:`write_gltf`. :func:`rig_to_usd` runs them
all. Conventions shared by every stage are stated once in :mod:`rigwarp.types`.
"""

import os as _os

# In a source checkout the kernels and the bundled scenes sit beside this package (``kernels/``,
# ``scenes/``), and an install maps them to ``rigwarp.kernels`` / ``rigwarp.scenes``; let the
# checkout resolve them the same way, so tests and tools run from the repository root.
_checkout = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(__path__[0], "kernels")) and _os.path.isfile(
    _os.path.join(_checkout, "kernels", "__init__.py")
):
    __path__.append(_checkout)

from ._version import __version__ as __version__  # noqa: E402
from .auto_limbs import LimbLabelError, LimbProposal, auto_limbs, propose_limbs  # noqa: E402
from .errors import InputError, RigwarpError, SkeletonError  # noqa: E402
from .fit import assign_root, fit  # noqa: E402
from .gltf import write_gltf  # noqa: E402
from .limb_picks import resolve_limb_nodes  # noqa: E402
from .limb_tags import LIMBS, LimbJoints, find_limb_joints  # noqa: E402
from .mesh_io import load_mesh  # noqa: E402
from .pipeline import RigResult, extract_skeleton, rig, rig_to_usd  # noqa: E402
from .retarget import retarget_motion  # noqa: E402
from .skeleton_io import load_skeleton  # noqa: E402
from .skin import skin_weights  # noqa: E402
from .thin import thin_voxels  # noqa: E402
from .tree import build_skeleton_tree  # noqa: E402
from .types import (  # noqa: E402
    GeometricSkeleton,
    JointAnimation,
    LogicSkeleton,
    Mesh,
    Motion,
    NodeKind,
    Rig,
    Segment,
    VoxelGrid,
)
from .usdskel import write_inspect_stage, write_usd  # noqa: E402
from .voxelize import voxelize_mesh  # noqa: E402

__all__ = [
    "LIMBS",
    "GeometricSkeleton",
    "InputError",
    "JointAnimation",
    "LimbJoints",
    "LimbLabelError",
    "LimbProposal",
    "LogicSkeleton",
    "Mesh",
    "Motion",
    "NodeKind",
    "Rig",
    "RigResult",
    "RigwarpError",
    "Segment",
    "SkeletonError",
    "VoxelGrid",
    "assign_root",
    "auto_limbs",
    "build_skeleton_tree",
    "extract_skeleton",
    "find_limb_joints",
    "fit",
    "load_mesh",
    "load_skeleton",
    "propose_limbs",
    "resolve_limb_nodes",
    "retarget_motion",
    "rig",
    "rig_to_usd",
    "skin_weights",
    "thin_voxels",
    "voxelize_mesh",
    "write_gltf",
    "write_inspect_stage",
    "write_usd",
]
