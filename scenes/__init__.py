"""Small scenes made by this project: the procedural mannequin, its demo motion and limb picks."""

from .mannequin import (
    DEMO_BVH_PATH,
    DEMO_LIMBS_PATH,
    JOINT_NAMES,
    LIMB_JOINTS,
    Mannequin,
    build_mannequin,
    demo_bvh_text,
    demo_limb_picks,
    load_demo_limbs,
    write_demo_files,
)

# The package face re-exports mannequin's names, so its list mirrors mannequin.__all__ on purpose.
__all__ = [
    "DEMO_BVH_PATH",
    "DEMO_LIMBS_PATH",
    "JOINT_NAMES",
    "LIMB_JOINTS",
    "Mannequin",
    "build_mannequin",
    "demo_bvh_text",
    "demo_limb_picks",
    "load_demo_limbs",
    "write_demo_files",
]
