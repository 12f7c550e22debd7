"""rigwarp: rig a human-like mesh in any pose with a skeleton from an animation file (UsdSkel out).

The stages, in order (each in its own module): :func:`load_mesh` -> :func:`voxelize_mesh` ->
:func:`thin_voxels` -> :func:`build_skeleton_tree` (together :func:`extract_skeleton`) ->
:func:`load_skeleton` and :func:`fit` (limbs picked or :func:`auto_limbs`) -> :func:`skin_weights`
-> :func:`retarget_motion` -> :func:`write_usd` / :func:`write_gltf`. :func:`rig_to_usd` runs them
all. Conventions shared by every stage are stated once in :mod:`rigwarp.types`.
"""

# ``rigwarp.kernels`` and ``rigwarp.scenes`` are the repository's ``kernels/`` and ``scenes/`` folders,
# mapped into the package by the install (pyproject's [tool.setuptools.package-dir]); from a source
# checkout, install it editable (``pip install -e .``) for the same mapping.
from ._version import __version__ as __version__

# Each public name -> the module that defines it. They are imported on first use (PEP 562), so
# `rigwarp --help` or `import rigwarp.errors` does not pay for Warp, scipy, pxr and the rest; a
# static reader (and a type checker) sees the same names through the TYPE_CHECKING imports below.
_WHERE = {
    "LimbLabelError": "auto_limbs",
    "LimbProposal": "auto_limbs",
    "NotHumanError": "auto_limbs",
    "auto_limbs": "auto_limbs",
    "propose_limbs": "auto_limbs",
    "InputError": "errors",
    "RigwarpError": "errors",
    "SkeletonError": "errors",
    "assign_root": "fit",
    "fit": "fit",
    "write_gltf": "gltf",
    "resolve_limb_nodes": "limb_picks",
    "LIMBS": "limb_tags",
    "LimbJoints": "limb_tags",
    "find_limb_joints": "limb_tags",
    "load_mesh": "mesh_io",
    "LabelledSkeleton": "pipeline",
    "RigResult": "pipeline",
    "extract_labelled": "pipeline",
    "extract_skeleton": "pipeline",
    "rig": "pipeline",
    "rig_to_usd": "pipeline",
    "retarget_motion": "retarget",
    "load_skeleton": "skeleton_io",
    "skin_weights": "skin",
    "SurfaceDistance": "surface_distance",
    "thin_voxels": "thin",
    "build_skeleton_tree": "tree",
    "GeometricSkeleton": "types",
    "JointAnimation": "types",
    "LogicSkeleton": "types",
    "Mesh": "types",
    "Motion": "types",
    "NodeKind": "types",
    "Rig": "types",
    "Segment": "types",
    "VoxelGrid": "types",
    "write_inspect_stage": "usdskel",
    "write_usd": "usdskel",
    "voxelize_mesh": "voxelize",
}


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'rigwarp' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


from typing import TYPE_CHECKING  # noqa: E402

if TYPE_CHECKING:
    from .auto_limbs import LimbLabelError, LimbProposal, NotHumanError, auto_limbs, propose_limbs
    from .errors import InputError, RigwarpError, SkeletonError
    from .fit import assign_root, fit
    from .gltf import write_gltf
    from .limb_picks import resolve_limb_nodes
    from .limb_tags import LIMBS, LimbJoints, find_limb_joints
    from .mesh_io import load_mesh
    from .pipeline import LabelledSkeleton, RigResult, extract_labelled, extract_skeleton, rig, rig_to_usd
    from .retarget import retarget_motion
    from .skeleton_io import load_skeleton
    from .skin import skin_weights
    from .surface_distance import SurfaceDistance
    from .thin import thin_voxels
    from .tree import build_skeleton_tree
    from .types import GeometricSkeleton, JointAnimation, LogicSkeleton, Mesh, Motion, NodeKind, Rig, Segment, VoxelGrid
    from .usdskel import write_inspect_stage, write_usd
    from .voxelize import voxelize_mesh

__all__ = [
    "LIMBS",
    "GeometricSkeleton",
    "InputError",
    "JointAnimation",
    "LabelledSkeleton",
    "LimbJoints",
    "LimbLabelError",
    "LimbProposal",
    "LogicSkeleton",
    "Mesh",
    "Motion",
    "NodeKind",
    "NotHumanError",
    "Rig",
    "RigResult",
    "RigwarpError",
    "Segment",
    "SkeletonError",
    "SurfaceDistance",
    "VoxelGrid",
    "assign_root",
    "auto_limbs",
    "build_skeleton_tree",
    "extract_labelled",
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
