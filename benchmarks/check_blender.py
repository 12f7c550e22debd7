"""Import rigwarp's USD and glTF outputs into Blender (``bpy`` from PyPI) and check what a user would see.

For each file: Blender's own importer (``wm.usd_import``, ``import_scene.gltf``) reads it into an
empty scene; then, per imported mesh, the script checks that it has a UV map with one UV per face
corner, that a material of it samples an image texture whose pixels Blender could load, and that
the mesh deforms: the evaluated (armature-skinned) vertices at a later frame are away from those at
the first frame by more than 1 % of the mesh's size. Prints one JSON object per file and exits 1
if a check fails.

Not a CI test: ``bpy`` is a ~400 MB wheel tied to one Python minor version (4.2-4.5 for Python
3.11), so it lives in its own virtual environment::

    python -m venv /tmp/venv-bpy && /tmp/venv-bpy/bin/pip install "bpy==4.5.*"
    rigwarp rig CesiumMan.glb --skeleton scenes/demo.bvh -o out/cesium.usda
    rigwarp rig CesiumMan.glb --skeleton scenes/demo.bvh -o out/cesium.glb
    /tmp/venv-bpy/bin/python benchmarks/check_blender.py out/cesium.usda out/cesium.glb

Run it with the bpy environment's Python; it imports nothing of rigwarp.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# A mesh "deforms" when some vertex moves by more than this share of its bounding-box diagonal
# between the first and the later frame; skinning noise is far below it, a walk far above.
DEFORM_FRACTION = 0.01


def _reset() -> None:
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)


def _import(path: Path) -> None:
    import bpy

    if path.suffix.lower() in (".usd", ".usda", ".usdc", ".usdz"):
        result = bpy.ops.wm.usd_import(filepath=str(path))
    else:
        result = bpy.ops.import_scene.gltf(filepath=str(path))
    if "FINISHED" not in result:
        raise RuntimeError(f"{path}: Blender's importer returned {result}")


def _evaluated_points(obj, frame: int):
    import bpy
    import numpy as np

    scene = bpy.context.scene
    scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    points = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", points)
    evaluated.to_mesh_clear()
    return points.reshape(-1, 3) @ np.asarray(obj.matrix_world)[:3, :3].T


def _textures(obj) -> list[dict]:
    """Image textures the object's materials sample: name, pixel size, whether packed in the file."""
    found = []
    for slot in obj.material_slots:
        material = slot.material
        if material is None or not material.use_nodes:
            continue
        for node in material.node_tree.nodes:
            if node.type == "TEX_IMAGE" and node.image is not None:
                image = node.image
                found.append(
                    {
                        "material": material.name,
                        "image": image.name,
                        "size": list(image.size),
                        "packed": image.packed_file is not None,
                        "file": image.filepath,
                    }
                )
    return found


def check_file(path: Path) -> dict:
    """Import ``path`` into an empty scene and check UVs, textures and deformation of every mesh."""
    import bpy
    import numpy as np

    _reset()
    _import(path)
    scene = bpy.context.scene
    # The glTF importer adds an Icosphere as the display shape of bones: Blender's, not the file's.
    shapes = {b.custom_shape.name for o in scene.objects if o.pose for b in o.pose.bones if b.custom_shape}
    meshes = [o for o in scene.objects if o.type == "MESH" and o.name not in shapes]
    actions = [a.name for a in bpy.data.actions]
    # The animation's own range where there is one (the glTF importer leaves the scene at 1..250).
    start, end = bpy.data.actions[0].frame_range if bpy.data.actions else (scene.frame_start, scene.frame_end)
    first = int(start)
    later = max(first + 1, int(start + end) // 2)
    report = {"file": str(path), "meshes": [], "armatures": sum(o.type == "ARMATURE" for o in scene.objects)}
    report["actions"], report["frames"] = actions, [first, int(end), later]
    ok = bool(meshes)
    for obj in meshes:
        data = obj.data
        uv_layers = [layer.name for layer in data.uv_layers]
        uv_ok = bool(uv_layers) and len(data.uv_layers[0].data) == len(data.loops)
        textures = _textures(obj)
        texture_ok = any(t["size"][0] > 0 and t["size"][1] > 0 for t in textures)
        rest = _evaluated_points(obj, first)
        moved = _evaluated_points(obj, later)
        size = float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0))) if len(rest) else 0.0
        displacement = float(np.abs(moved - rest).max()) if len(rest) else 0.0
        deforms = size > 0 and displacement > DEFORM_FRACTION * size
        modifiers = [m.type for m in obj.modifiers]
        report["meshes"].append(
            {
                "name": obj.name,
                "vertices": len(data.vertices),
                "polygons": len(data.polygons),
                "uv_layers": uv_layers,
                "uv_per_corner": uv_ok,
                "textures": textures,
                "modifiers": modifiers,
                "max_displacement": displacement,
                "size": size,
                "deforms": deforms,
            }
        )
        ok = ok and uv_ok and texture_ok and deforms
    report["ok"] = ok
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", type=Path, help="rigwarp outputs (.usda/.usdc/.usdz/.glb/.gltf)")
    args = parser.parse_args(argv)
    try:
        import bpy
    except ImportError:
        print("bpy is not installed for this Python; see the module docstring", file=sys.stderr)
        return 2
    print(f"Blender {bpy.app.version_string}", file=sys.stderr)
    failed = 0
    for path in args.files:
        try:
            report = check_file(path.resolve())
        except Exception as exc:  # one file's importer failure must not hide the others' results
            report = {"file": str(path), "ok": False, "error": f"{type(exc).__name__}: {exc}"}
        print(json.dumps(report))
        failed += not report["ok"]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
