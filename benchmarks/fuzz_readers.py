"""Fuzz every file reader by random mutation of valid seed files, for a number of inputs or a time budget.

Readers: BVH (skeleton), OBJ, PLY, STL, OFF (mesh), glTF and GLB (mesh and skeleton), USDA and USDC
(mesh and skeleton). Every input goes through the public loaders (:func:`rigwarp.mesh_io.load_mesh`,
:func:`rigwarp.skeleton_io.load_skeleton`) and ends one of four ways: ``ok`` (it loaded), ``error``
(a :class:`~rigwarp.errors.RigwarpError`, the intended answer to a bad file), ``crash`` (any other
exception: a bug) or ``hang`` (one input took longer than ``--input-limit`` seconds, or asked for
more memory than ``--memory-gb``: a bug too, a small file must not stall or exhaust the machine).
An ``error`` must also be one line naming the file; one that is not counts as ``bad message``.
Crashing, hanging and badly worded inputs are saved under ``--crash-dir`` with their traceback.

Seeds (all generated here, so the fuzzer needs no data files): the bundled demo BVH and a BVH with
every channel layout; OBJ, PLY (ASCII and binary), STL (ASCII and binary) and OFF (quads, a coloured
face) of two boxes; a glTF of the boxes with every feature the readers handle (indexed and unindexed
primitives, a lines primitive, NORMAL / TEXCOORD_0 / COLOR_0 / JOINTS_0 / WEIGHTS_0, a material with
an external and an embedded image, a three-joint skin under a matrix node with inverse bind matrices,
one animation with LINEAR translation, STEP rotation, CUBICSPLINE rotation and a scale channel, a
second buffer as a data URI), written as ``.gltf`` with its ``.bin`` beside it and as ``.glb``; and a
UsdSkel stage (skinned quad mesh with UVs, normals and colours, an Xform child mesh, a skeleton with
rest and bind transforms, an animation over three time codes), written as ``.usda`` and ``.usdc``.

Mutations (seeded ``random.Random``, one stream per format so that any subset reproduces): flip,
insert or delete bytes; truncate; delete, duplicate or swap lines; replace a number with garbage
(``nan``, ``-1``, ``1e400``, ``x``, huge integers, zero); replace a keyword with another; insert
braces; splice two seeds. glTF and GLB get structural JSON mutations too (any value replaced by an
out-of-range index, a wrong type, a huge count, another value of the file; keys and list items
deleted or duplicated), binary buffer mutations (flipped or truncated ``.bin``, the ``.bin`` or the
image missing, a GLB chunk length changed). Up to four mutations are stacked per input.

Usage::

    python benchmarks/fuzz_readers.py [--inputs 100000] [--seconds 600] [--seed 0] [--formats gltf usda]

``--inputs`` is per format (each glTF/USD input goes through both its readers), ``--seconds`` the
most time one format may take. Writes the ``fuzz`` section of BENCHMARKS.md (unless
``--no-report``); exits 1 if anything crashed, hung or was reported badly.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import copy
import json
import logging
import os
import random
import re
import resource
import signal
import struct
import sys
import tempfile
import time
import traceback
import warnings
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rigwarp.errors import RigwarpError
from rigwarp.mesh_io import load_mesh
from rigwarp.skeleton_io import load_skeleton

ROOT = Path(__file__).resolve().parents[1]
DEMO_BVH = ROOT / "scenes" / "demo.bvh"

_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?")
_GARBAGE = [b"nan", b"-1", b"1e400", b"x", b"99999999999999999999", b"0", b"-0", b"inf", b"", b"1.2.3", b"{", b"}"]
_KEYWORDS = {
    "bvh": [b"HIERARCHY", b"ROOT", b"JOINT", b"End Site", b"OFFSET", b"CHANNELS", b"MOTION", b"Frames:",
            b"Frame Time:", b"Xrotation", b"Yposition", b"{", b"}"],
    "obj": [b"v", b"f", b"vt", b"vn", b"o", b"g", b"usemtl", b"mtllib", b"#", b"s"],
    "ply": [b"ply", b"format ascii 1.0", b"element vertex", b"element face", b"property float x",
            b"property list uchar int vertex_indices", b"end_header", b"comment"],
    "stl": [b"solid", b"facet", b"normal", b"outer", b"loop", b"vertex", b"endloop", b"endfacet", b"endsolid"],
    "off": [b"OFF", b"COFF", b"NOFF", b"#", b"3", b"4", b"255"],
    "gltf": [b'"accessors"', b'"bufferView"', b'"count"', b'"byteOffset"', b'"byteStride"', b'"componentType"',
             b'"type"', b'"nodes"', b'"children"', b'"skins"', b'"joints"', b'"uri"', b'"matrix"', b'"mesh"',
             b'"skin"', b'"sampler"', b"[", b"]", b"{", b"}", b"null", b'"VEC3"', b'"MAT4"', b"5126", b"5123"],
    "usda": [b"def", b"over", b"class", b"Mesh", b"Skeleton", b"SkelAnimation", b"SkelRoot", b"Xform",
             b"timeSamples", b"faceVarying", b"vertex", b"uniform", b"constant", b"rel", b"token[]", b"int[]",
             b"point3f[]", b"matrix4d[]", b"quatf[]", b"(", b")", b"[", b"]", b"</", b"upAxis", b"metersPerUnit",
             b"startTimeCode", b"endTimeCode", b"elementSize", b"primvars:st", b"interpolation", b"#usda 1.0"],
}  # fmt: skip
_KEYWORDS["glb"] = _KEYWORDS["gltf"]


# ------------------------------------------------------------------------------------------- seeds


def bvh_seed() -> bytes:
    """A small BVH with a 6-channel child, a 0-channel joint, a named End Site and three frames."""
    text = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT Head
    {
      OFFSET 0 10 0
      CHANNELS 0
      End Site head_top
      {
        OFFSET 0 5 0
      }
    }
  }
  JOINT Leg
  {
    OFFSET 5 0 0
    CHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition
    End Site
    {
      OFFSET 0 -20 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
"""
    rng = np.random.default_rng(3)
    rows = "\n".join(" ".join(f"{v:.3f}" for v in rng.uniform(-90, 90, 15)) for _ in range(3))
    return (text + rows + "\n").encode()


_QUADS = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))


def _boxes() -> tuple[np.ndarray, np.ndarray]:
    """Two boxes: vertices (16, 3) float64, triangles (24, 3) int64, outward."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)
    tris = np.array([t for a, b, c, d in _QUADS for t in ((a, b, c), (a, c, d))], dtype=np.int64)
    vertices = np.concatenate([corners, corners * 0.5 + [2, 0, 0]])
    return vertices, np.concatenate([tris, tris + 8])


def obj_seed() -> bytes:
    vertices, faces = _boxes()
    lines = ["# two boxes", "o boxes"] + [f"v {x:g} {y:g} {z:g}" for x, y, z in vertices]
    lines += ["vn 0 0 1", "vt 0 0", "g first"]
    lines += [f"f {a + 1}/1/1 {b + 1}/1/1 {c + 1}/1/1" for a, b, c in faces[:12]]
    lines += ["g second"] + [f"f {a - 16} {b - 16} {c - 16}" for a, b, c in faces[12:]]  # relative indices
    return ("\n".join(lines) + "\n").encode()


def ply_seed(binary: bool) -> bytes:
    vertices, faces = _boxes()
    header = [
        "ply",
        "format binary_little_endian 1.0" if binary else "format ascii 1.0",
        "comment fuzz seed",
        f"element vertex {len(vertices)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    head = ("\n".join(header) + "\n").encode()
    if not binary:
        body = [f"{x:g} {y:g} {z:g}" for x, y, z in vertices] + [f"3 {a} {b} {c}" for a, b, c in faces]
        return head + ("\n".join(body) + "\n").encode()
    vertex_bytes = vertices.astype("<f4").tobytes()
    face_records = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face_records["n"], face_records["i"] = 3, faces
    return head + vertex_bytes + face_records.tobytes()


def stl_seed(binary: bool) -> bytes:
    """The boxes as STL: 80-byte header + count + 50-byte records, or ``solid``...``endsolid`` text."""
    vertices, faces = _boxes()
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    if binary:
        records = np.zeros(len(faces), dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
        records["n"], records["v"] = normals, corners
        return b"fuzz seed".ljust(80, b" ") + struct.pack("<I", len(faces)) + records.tobytes()
    lines = ["solid boxes"]
    for n, tri in zip(normals, corners, strict=True):
        lines += [f" facet normal {n[0]:g} {n[1]:g} {n[2]:g}", "  outer loop"]
        lines += [f"   vertex {x:g} {y:g} {z:g}" for x, y, z in tri]
        lines += ["  endloop", " endfacet"]
    return ("\n".join([*lines, "endsolid boxes"]) + "\n").encode()


def off_seed() -> bytes:
    """The boxes as OFF with quad faces, a comment, and one face carrying an RGB colour."""
    vertices, _ = _boxes()
    faces = [q for base in (0, 8) for q in ((a + base, b + base, c + base, d + base) for a, b, c, d in _QUADS)]
    lines = ["OFF", "# two boxes", f"{len(vertices)} {len(faces)} 0"]
    lines += [f"{x:g} {y:g} {z:g}" for x, y, z in vertices]
    lines += [f"4 {a} {b} {c} {d}" + (" 255 0 0" if k == 0 else "") for k, (a, b, c, d) in enumerate(faces)]
    return ("\n".join(lines) + "\n").encode()


def _png(rgb: tuple[int, int, int]) -> bytes:
    """A valid 1x1 RGB PNG."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(bytes([0, *rgb])))
        + chunk(b"IEND", b"")
    )


GLTF_BIN = "buffer.bin"
GLTF_IMAGE = "texture.png"


def gltf_seed() -> tuple[dict, bytes]:
    """JSON (with buffer 0 external, named :data:`GLTF_BIN`) and buffer 0 of the seed glTF (module docstring)."""
    vertices, faces = _boxes()
    centre = vertices.mean(axis=0)
    blob, views, accessors = bytearray(), [], []

    def add(array: np.ndarray, component: int, kind: str, target: int | None = None, minmax: bool = False) -> int:
        while len(blob) % 4:
            blob.append(0)
        view = {"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes}
        if target is not None:
            view["target"] = target
        blob.extend(array.tobytes())
        views.append(view)
        accessor = {"bufferView": len(views) - 1, "componentType": component, "count": len(array), "type": kind}
        if minmax:
            accessor["min"], accessor["max"] = array.min(axis=0).tolist(), array.max(axis=0).tolist()
        accessors.append(accessor)
        return len(accessors) - 1

    f32 = np.float32
    normals = (vertices - centre) / np.linalg.norm(vertices - centre, axis=1, keepdims=True)
    joints = np.zeros((16, 4), np.uint8)
    joints[:, 0] = (vertices[:, 1] > 0.5) + (vertices[:, 0] > 1.5)
    weights = np.zeros((16, 4), f32)
    weights[:, 0] = 1.0
    position = add(vertices.astype(f32), 5126, "VEC3", 34962, minmax=True)
    normal = add(normals.astype(f32), 5126, "VEC3", 34962)
    uv = add((vertices[:, :2] / 3).astype(f32), 5126, "VEC2", 34962)
    color = add(np.full((16, 3), 200, np.uint8), 5121, "VEC3", 34962)
    accessors[color]["normalized"] = True
    joint = add(joints, 5121, "VEC4", 34962)
    weight = add(weights, 5126, "VEC4", 34962)
    indices = add(faces[:12].reshape(-1).astype(np.uint16), 5123, "SCALAR", 34963)
    lines = add(np.array([0, 1, 1, 2], np.uint16), 5123, "SCALAR", 34963)
    rest = [np.eye(4) for _ in range(3)]
    for k, height in enumerate((0.0, 0.5, 0.4)):
        rest[k][1, 3] = height
    world = [rest[0], rest[0] @ rest[1], rest[0] @ rest[1] @ rest[2]]
    inverse_bind = add(np.array([np.linalg.inv(w).T.reshape(-1) for w in world], f32), 5126, "MAT4")
    png = bytes(_png((200, 30, 30)))
    while len(blob) % 4:
        blob.append(0)
    views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(png)})
    blob.extend(png)
    image_view = len(views) - 1
    # Animation data lives in buffer 1, a data URI, so that both buffer kinds are read.
    times = np.array([0.0, 0.5, 1.0], f32)
    translation_keys = np.array([[0, 0, 0], [0, 0.1, 0], [0, 0, 0]], f32)
    quats = np.array([[0, 0, 0, 1], [0, 0.3826834, 0, 0.9238795], [0, 0, 0, 1]], f32)
    cubic = np.repeat(quats, 3, axis=0)
    scales = np.ones((3, 3), f32)
    animation_blob = b"".join(a.tobytes() for a in (times, translation_keys, quats, cubic, scales))
    offsets = np.cumsum([0] + [a.nbytes for a in (times, translation_keys, quats, cubic, scales)])
    first_animation_view = len(views)
    for k, (count, kind) in enumerate(((3, "SCALAR"), (3, "VEC3"), (3, "VEC4"), (9, "VEC4"), (3, "VEC3"))):
        views.append({"buffer": 1, "byteOffset": int(offsets[k]), "byteLength": int(offsets[k + 1] - offsets[k])})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "count": count, "type": kind})
    t, tr, rot, cub, sc = range(len(accessors) - 5, len(accessors))
    accessors[t]["min"], accessors[t]["max"] = [0.0], [1.0]
    del first_animation_view
    z_up_to_y_up = [1, 0, 0, 0, 0, 0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1]
    attributes = {"POSITION": position, "NORMAL": normal, "TEXCOORD_0": uv, "COLOR_0": color,
                  "JOINTS_0": joint, "WEIGHTS_0": weight}  # fmt: skip
    document = {
        "asset": {"version": "2.0", "generator": "rigwarp fuzz seed"},
        "scene": 0,
        "scenes": [{"nodes": [0, 5]}],
        "nodes": [
            {"name": "root", "matrix": z_up_to_y_up, "children": [1, 4]},
            {"name": "hips", "translation": [0, 0, 0], "children": [2]},
            {"name": "spine", "translation": [0, 0.5, 0], "rotation": [0, 0, 0, 1], "children": [3]},
            {"name": "head", "translation": [0, 0.4, 0], "scale": [1, 1, 1]},
            {"name": "body", "mesh": 0, "skin": 0},
            {"name": "prop", "mesh": 1, "translation": [0, 0, 1]},
        ],
        "meshes": [
            {"name": "body", "primitives": [{"attributes": attributes, "indices": indices, "material": 0}]},
            {
                "name": "prop",
                "primitives": [
                    {"attributes": {"POSITION": position, "TEXCOORD_0": uv}, "material": 0},
                    {"attributes": {"POSITION": position}, "indices": lines, "mode": 1},
                ],
            },
        ],
        "skins": [{"joints": [1, 2, 3], "inverseBindMatrices": inverse_bind, "skeleton": 1}],
        "animations": [
            {
                "name": "wave",
                "samplers": [
                    {"input": t, "output": tr, "interpolation": "LINEAR"},
                    {"input": t, "output": rot, "interpolation": "STEP"},
                    {"input": t, "output": cub, "interpolation": "CUBICSPLINE"},
                    {"input": t, "output": sc},
                ],
                "channels": [
                    {"sampler": 0, "target": {"node": 1, "path": "translation"}},
                    {"sampler": 1, "target": {"node": 2, "path": "rotation"}},
                    {"sampler": 2, "target": {"node": 3, "path": "rotation"}},
                    {"sampler": 3, "target": {"node": 2, "path": "scale"}},
                ],
            }
        ],
        "materials": [
            {
                "name": "skin",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [1, 0.9, 0.8, 1],
                    "baseColorTexture": {"index": 0},
                    "metallicFactor": 0,
                    "roughnessFactor": 0.7,
                },
                "normalTexture": {"index": 1, "texCoord": 0},
                "doubleSided": True,
            }
        ],
        "textures": [{"source": 0}, {"source": 1}],
        "images": [{"uri": GLTF_IMAGE}, {"bufferView": image_view, "mimeType": "image/png", "name": "embedded"}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [
            {"uri": GLTF_BIN, "byteLength": len(blob)},
            {
                "uri": "data:application/octet-stream;base64," + base64.b64encode(animation_blob).decode(),
                "byteLength": len(animation_blob),
            },
        ],
    }
    return document, bytes(blob)


def glb_bytes(document: dict, blob: bytes | None) -> bytes:
    """Pack a glTF document as GLB: buffer 0 becomes the BIN chunk (when ``blob`` is given)."""
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<I4s", len(text), b"JSON") + text
    if blob is not None:
        blob = blob + b"\0" * (-len(blob) % 4)
        chunks += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def usd_seed_stage():
    """The seed UsdSkel stage (module docstring), in memory."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(2)
    stage.SetTimeCodesPerSecond(24)
    root = UsdSkel.Root.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    vertices, _ = _boxes()
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Body")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(vertices[:8].astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr([4] * 6)
    mesh.CreateFaceVertexIndicesAttr([i for q in _QUADS for i in q])
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy((vertices[:8] - 0.5).astype(np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    primvars = UsdGeom.PrimvarsAPI(mesh)
    st = primvars.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    st.Set(Vt.Vec2fArray([(0, 0), (1, 0), (1, 1), (0, 1)]))
    st.SetIndices(Vt.IntArray([0, 1, 2, 3] * 6))
    color = primvars.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex)
    color.Set(Vt.Vec3fArray.FromNumpy(vertices[:8].astype(np.float32)))
    child = UsdGeom.Xform.Define(stage, "/Root/Prop")
    child.AddTranslateOp().Set(Gf.Vec3d(2, 0, 0))
    tri = UsdGeom.Mesh.Define(stage, "/Root/Prop/Tri")
    tri.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    tri.CreateFaceVertexCountsAttr([3])
    tri.CreateFaceVertexIndicesAttr([0, 1, 2])
    skeleton = UsdSkel.Skeleton.Define(stage, "/Root/Skel")
    joints = ["hips", "hips/spine", "hips/spine/head"]
    skeleton.CreateJointsAttr(joints)
    rest = [Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, y, 0)) for y in (0.0, 0.5, 0.4)]
    skeleton.CreateRestTransformsAttr(rest)
    skeleton.CreateBindTransformsAttr([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, y, 0)) for y in (0.0, 0.5, 0.9)])
    animation = UsdSkel.Animation.Define(stage, "/Root/Skel/Anim")
    animation.CreateJointsAttr(joints)
    translations = animation.CreateTranslationsAttr()
    rotations = animation.CreateRotationsAttr()
    for frame in range(3):
        translations.Set([Gf.Vec3f(0, 0.1 * frame, 0), Gf.Vec3f(0, 0.5, 0), Gf.Vec3f(0, 0.4, 0)], frame)
        rotations.Set([Gf.Quatf(1), Gf.Quatf(0.9238795, 0, 0.3826834 * frame / 2, 0), Gf.Quatf(1)], frame)
    animation.CreateScalesAttr([Gf.Vec3h(1, 1, 1)] * 3)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([animation.GetPath()])
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([0, 0, 1, 1, 0, 0, 2, 2]))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * 8))
    return stage


def usd_seeds() -> tuple[bytes, bytes]:
    """The seed stage as ``.usda`` text and ``.usdc`` bytes."""
    stage = usd_seed_stage()
    text = stage.GetRootLayer().ExportToString().encode()
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "seed.usdc"
        stage.GetRootLayer().Export(str(target))
        crate = target.read_bytes()
    return text, crate


# ------------------------------------------------------------------------------------------ mutations


def mutate(data: bytes, kind: str, rng: random.Random, seeds: list[bytes]) -> bytes:
    """Apply one random byte- or line-level mutation to ``data``."""
    op = rng.randrange(11)
    n = len(data)
    if op == 0 and n:  # flip bytes
        buf = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            buf[rng.randrange(n)] = rng.randrange(256)
        return bytes(buf)
    if op == 1:  # insert random bytes
        at = rng.randint(0, n)
        return data[:at] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 16))) + data[at:]
    if op == 2 and n:  # delete a range
        at = rng.randrange(n)
        return data[:at] + data[at + rng.randint(1, 64) :]
    if op == 3:  # truncate
        return data[: rng.randint(0, n)]
    lines = data.split(b"\n")
    if op == 4 and len(lines) > 1:  # delete a line
        del lines[rng.randrange(len(lines))]
        return b"\n".join(lines)
    if op == 5 and lines:  # duplicate a line
        at = rng.randrange(len(lines))
        lines.insert(at, lines[at])
        return b"\n".join(lines)
    if op == 6 and len(lines) > 1:  # swap two lines
        a, b = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[a], lines[b] = lines[b], lines[a]
        return b"\n".join(lines)
    if op == 7:  # replace a number
        numbers = list(_NUMBER.finditer(data))
        if numbers:
            m = rng.choice(numbers)
            return data[: m.start()] + rng.choice(_GARBAGE) + data[m.end() :]
    if op == 8:  # replace a keyword
        words = _KEYWORDS.get(kind, [])
        present = [w for w in words if w in data]
        if present:
            old = rng.choice(present)
            at = [m.start() for m in re.finditer(re.escape(old), data)]
            pos = rng.choice(at)
            return data[:pos] + rng.choice(words) + data[pos + len(old) :]
    if op == 9:  # braces or blank lines
        at = rng.randint(0, n)
        return data[:at] + rng.choice([b"{", b"}", b"\n", b"\n\n", b" ", b"\r\n", b"\t"]) + data[at:]
    if op == 10 and seeds:  # splice with another seed
        other = rng.choice(seeds)
        return data[: rng.randint(0, n)] + other[rng.randint(0, len(other)) :]
    return data


# Values a structural JSON mutation puts in place of another: out-of-range and negative indices, huge
# counts, wrong types, non-finite numbers, and glTF enums that are valid elsewhere.
_JSON_VALUES = [
    -1, 0, 1, 2, 3, 4, 7, 64, 255, 65536, 2**31, 2**32 + 1, 2**63, 10**30, 0.5, -0.0, 1e308, -1e308,
    float("nan"), float("inf"), "", "x", None, True, False, [], {}, [0] * 16, [1, 2, 3], [[0]], {"x": 1},
    "data:application/octet-stream;base64,AAAA", "data:;base64,!!", "nope.bin", GLTF_BIN, GLTF_IMAGE,
    "LINEAR", "STEP", "CUBICSPLINE", "rotation", "translation", "scale", "weights", "SCALAR", "VEC2", "VEC3",
    "VEC4", "MAT4", 5120, 5121, 5122, 5123, 5125, 5126, 34962, [0, 0, 0, 0], [1, 0, 0], [1e308] * 4,
]  # fmt: skip


def _json_slots(node, out: list) -> list:
    """Every (container, key) of a JSON tree, depth first."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        out.append((node, key))
        _json_slots(value, out)
    return out


def mutate_json(document: dict, rng: random.Random) -> dict:
    """Apply one structural mutation to a copy of a glTF JSON document."""
    document = json.loads(json.dumps(document))  # a deep copy, 10x faster than copy.deepcopy here
    slots = _json_slots(document, [])
    container, key = rng.choice(slots)
    op = rng.randrange(7)
    if op <= 2:  # replace with a value of the list
        container[key] = copy.deepcopy(rng.choice(_JSON_VALUES))
    elif op == 3:  # replace with another value of the document (a valid index in the wrong place...)
        other, other_key = rng.choice(slots)
        container[key] = copy.deepcopy(other[other_key])
    elif op == 4:  # nudge a number
        value = container[key]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            container[key] = rng.choice([value + 1, value - 1, -value, value * 2, value * 1000, value // 2 or 1])
    elif op == 5:  # delete the key or item
        del container[key]
    elif isinstance(container, list):  # duplicate an item
        container.insert(key, copy.deepcopy(container[key]))
    return document


@dataclass
class Generated:
    """One fuzz input: the main file's bytes and the files beside it (``None``: make sure it is absent)."""

    data: bytes
    beside: dict[str, bytes | None] = field(default_factory=dict)


def _stacked(data: bytes, kind: str, rng: random.Random, pool: list[bytes]) -> bytes:
    for _ in range(rng.randint(1, 4)):
        data = mutate(data, kind, rng, pool)
    return data


class _Format:
    """A file format under attack: its suffix, its readers and how inputs are made."""

    def __init__(self, name: str, suffix: str, readers: dict[str, Callable], seeds: Callable[[], list[bytes]]):
        self.name, self.suffix, self.readers, self._seeds, self._pool = name, suffix, readers, seeds, None

    def pool(self) -> list[bytes]:
        if self._pool is None:
            self._pool = self._seeds()
        return self._pool

    def generate(self, rng: random.Random) -> Generated:
        pool = self.pool()
        return Generated(_stacked(rng.choice(pool), self.name, rng, pool))


class _GltfFormat(_Format):
    """glTF (``.gltf`` + ``buffer.bin`` + ``texture.png`` beside it) or GLB (one file, image beside it)."""

    def __init__(self, name: str, suffix: str, readers: dict[str, Callable]):
        super().__init__(name, suffix, readers, lambda: [])
        self._seed: tuple[dict, bytes] | None = None

    def generate(self, rng: random.Random) -> Generated:
        if self._seed is None:
            self._seed = gltf_seed()
            self._pool = [self._serialize(*self._seed)]
        document, blob = self._seed
        for _ in range(rng.choice((0, 1, 1, 2, 3))):
            document = mutate_json(document, rng)
        if rng.random() < 0.2:  # the binary buffer flipped, truncated or grown
            blob = mutate(blob, "bin", rng, [])
        data = self._serialize(document, blob)
        if rng.random() < 0.35:  # byte-level damage to the file itself (JSON text, GLB chunk headers)
            data = _stacked(data, self.name, rng, self._pool)
        if self.name == "glb" and rng.random() < 0.1:  # a chunk length or the total length changed
            buf = bytearray(data)
            at = rng.choice([8, 12] + ([20 + struct.unpack_from("<I", data, 12)[0]] if len(data) > 16 else []))
            if at + 4 <= len(buf):
                buf[at : at + 4] = struct.pack("<I", rng.choice([0, 1, 3, len(buf), len(buf) * 2, 2**32 - 1]))
            data = bytes(buf)
        beside: dict[str, bytes | None] = {}
        if self.name == "gltf":
            choice = rng.random()
            beside[GLTF_BIN] = None if choice < 0.05 else blob[: rng.randint(0, len(blob))] if choice < 0.1 else blob
        beside[GLTF_IMAGE] = rng.choice([None, None, _png((10, 200, 10)), b"not a png"])
        return Generated(data, beside)

    def _serialize(self, document: dict, blob: bytes) -> bytes:
        if self.name == "gltf":
            return json.dumps(document).encode()
        buffers = document.get("buffers")
        if isinstance(buffers, list) and buffers and isinstance(buffers[0], dict):  # buffer 0 is the BIN chunk
            first = {k: v for k, v in buffers[0].items() if k != "uri"}
            document = {**document, "buffers": [first, *buffers[1:]]}
        return glb_bytes(document, blob)


def formats() -> dict[str, _Format]:
    """Every format the fuzzer knows, by name."""
    mesh_only = {"mesh": load_mesh}
    both = {"mesh": load_mesh, "skeleton": load_skeleton}
    usd_pair: list[tuple[bytes, bytes]] = []

    def usd(index: int) -> list[bytes]:
        if not usd_pair:
            usd_pair.append(usd_seeds())
        return [usd_pair[0][index]]

    return {
        "bvh": _Format("bvh", ".bvh", {"skeleton": load_skeleton}, lambda: [DEMO_BVH.read_bytes(), bvh_seed()]),
        "obj": _Format("obj", ".obj", mesh_only, lambda: [obj_seed()]),
        "ply": _Format("ply", ".ply", mesh_only, lambda: [ply_seed(False), ply_seed(True)]),
        "stl": _Format("stl", ".stl", mesh_only, lambda: [stl_seed(False), stl_seed(True)]),
        "off": _Format("off", ".off", mesh_only, lambda: [off_seed()]),
        "gltf": _GltfFormat("gltf", ".gltf", both),
        "glb": _GltfFormat("glb", ".glb", both),
        "usda": _Format("usda", ".usda", both, lambda: usd(0)),
        "usdc": _Format("usdc", ".usdc", both, lambda: usd(1)),
    }


# ------------------------------------------------------------------------------------------- running


class _Hang(BaseException):
    """One input ran past its time limit (a BaseException, so that no reader's ``except Exception`` eats it)."""


def _alarm(signum, frame):
    raise _Hang


@dataclass
class ReaderStats:
    """Outcome counts of one reader of one format."""

    counts: Counter = field(default_factory=Counter)
    seconds: float = 0.0
    slowest: float = 0.0
    crashes: list = field(default_factory=list)


def _one_line_naming(message: str, path: Path) -> bool:
    return "\n" not in message and str(path) in message


@contextlib.contextmanager
def _quiet_stderr(enabled: bool):
    """Send fd 2 to /dev/null (pxr prints every parse error of a broken layer there)."""
    if not enabled:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def fuzz(
    names: list[str] | None = None,
    *,
    inputs: int | None = 100_000,
    seconds: float | None = 600.0,
    seed: int = 0,
    crash_dir: Path | None = None,
    input_limit: float = 10.0,
    jobs: int = 1,
) -> dict[str, dict[str, ReaderStats]]:
    """Run the mutation fuzzer on each format until ``inputs`` inputs or ``seconds`` seconds, whichever first.

    Args:
        names: Formats to attack (keys of :func:`formats`); ``None``: all.
        inputs: Inputs per format (each goes through every reader of the format); ``None``: no limit.
        seconds: Time per format [s]; ``None``: no limit (``inputs`` must then be set).
        seed: Seed of the mutations; each format draws from its own stream seeded by (seed, name).
        crash_dir: Where crashing, hanging and badly reported inputs are saved (``None``: not saved).
        input_limit: Seconds one reader may take on one input before it counts as a hang.
        jobs: Formats fuzzed at once, each in its own process (the counts do not depend on it).

    Returns:
        ``{format: {reader: ReaderStats}}`` with counts of ``ok``, ``error``, ``bad message``,
        ``crash`` and ``hang``, and each reader's total and slowest time [s].
    """
    if inputs is None and seconds is None:
        raise ValueError("give inputs or seconds (or both), not neither")
    table = formats()
    names = list(table) if names is None else names
    unknown = [n for n in names if n not in table]
    if unknown:
        raise ValueError(f"unknown formats {unknown}; known: {list(table)}")
    arguments = [(name, inputs, seconds, seed, crash_dir, input_limit) for name in names]
    if jobs > 1 and len(names) > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(min(jobs, len(names))) as pool:
            results = dict(zip(names, pool.starmap(_fuzz_named, arguments, chunksize=1), strict=True))
    else:
        results = {name: _fuzz_named(*args) for name, args in zip(names, arguments, strict=True)}
    for name, readers in results.items():
        for reader, stats in readers.items():
            for line, count in Counter(stats.crashes).most_common(5):
                print(f"crash in {name} {reader} reader ({count}x): {line}", file=sys.stderr)
    return results


def _fuzz_named(name: str, inputs, seconds, seed, crash_dir, input_limit) -> dict[str, ReaderStats]:
    logging.getLogger("trimesh").setLevel(logging.CRITICAL)  # it logs each failed parse with its traceback
    previous = signal.signal(signal.SIGALRM, _alarm)
    try:
        with tempfile.TemporaryDirectory(dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as tmp:
            return _fuzz_format(formats()[name], Path(tmp), inputs, seconds, seed, crash_dir, input_limit)
    finally:
        signal.signal(signal.SIGALRM, previous)


def _fuzz_format(fmt: _Format, folder: Path, inputs, seconds, seed, crash_dir, input_limit) -> dict[str, ReaderStats]:
    rng = random.Random(f"{seed}:{fmt.name}")
    stats = {reader: ReaderStats() for reader in fmt.readers}
    deadline = None if seconds is None else time.perf_counter() + seconds
    count = 0
    with _quiet_stderr(fmt.name.startswith("usd")):
        while (inputs is None or count < inputs) and (deadline is None or time.perf_counter() < deadline):
            generated = fmt.generate(rng)
            # A fresh name per input: USD's layer registry and trimesh's resolvers cache by path.
            path = folder / f"input_{count}{fmt.suffix}"
            path.write_bytes(generated.data)
            for beside, data in generated.beside.items():
                target = folder / beside
                if data is None:
                    target.unlink(missing_ok=True)
                else:
                    target.write_bytes(data)
            for reader, load in fmt.readers.items():
                _run_one(load, path, generated, stats[reader], f"{fmt.name}_{reader}", crash_dir, input_limit)
            path.unlink()
            count += 1
    return stats


def _run_one(load, path: Path, generated: Generated, stats: ReaderStats, label, crash_dir, input_limit) -> None:
    counts = stats.counts
    start = time.perf_counter()
    outcome, text = "ok", ""
    try:
        signal.setitimer(signal.ITIMER_REAL, input_limit)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                load(path)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    except RigwarpError as exc:
        outcome = "error" if _one_line_naming(str(exc), path) else "bad message"
        text = repr(str(exc))
    except (_Hang, MemoryError):
        outcome, text = "hang", traceback.format_exc()
    except Exception:  # a crash is what this script looks for
        outcome, text = "crash", traceback.format_exc()
        stats.crashes.append(text.strip().splitlines()[-1])
    elapsed = time.perf_counter() - start
    stats.seconds += elapsed
    stats.slowest = max(stats.slowest, elapsed)
    counts[outcome] += 1
    if outcome not in ("ok", "error") and crash_dir is not None:
        _save(crash_dir, label, counts[outcome], path, generated, text, outcome.replace(" ", "_"))


def _save(folder: Path, label: str, index: int, path: Path, generated: Generated, text: str, outcome: str) -> None:
    if index > 20:
        return  # the first few of a kind are enough to debug it
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{outcome}_{label}_{index}"
    (folder / f"{stem}{path.suffix}").write_bytes(generated.data)
    for beside, data in generated.beside.items():
        if data is not None:
            (folder / f"{stem}.{beside}").write_bytes(data)
    (folder / f"{stem}.txt").write_text(f"{path}\n{text}")


def _limit_memory(gigabytes: float | None) -> None:
    """Cap the address space, so that a file asking for a huge array fails with MemoryError (a hang here)."""
    if gigabytes:
        limit = int(gigabytes * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))


_OUTCOMES = ("ok", "error", "bad message", "crash", "hang")


def table(results: dict[str, dict[str, ReaderStats]]) -> str:
    from benchmarks.report import markdown_table

    rows = []
    for name, readers in results.items():
        for reader, stats in readers.items():
            total = sum(stats.counts.values())
            label = name.upper() if len(readers) == 1 else f"{name.upper()} {reader}"
            rate = total / stats.seconds if stats.seconds else 0.0
            rows.append(
                [
                    label,
                    total,
                    round(stats.seconds, 1),
                    round(rate),
                    *(stats.counts[o] for o in _OUTCOMES),
                    round(stats.slowest * 1000, 1),
                ]
            )
    totals = [sum(r[i] for r in rows) for i in (1, 2)]
    rows.append(["all", totals[0], round(totals[1], 1), "", *(sum(r[4 + k] for r in rows) for k in range(5)), ""])
    header = ["reader", "inputs", "reader time [s]", "inputs/s", "ok (loaded)", "RigwarpError (one line, names file)",
              "bad message", "crash", "hang", "slowest [ms]"]  # fmt: skip
    return markdown_table(header, rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--formats", nargs="+", default=None, help=f"formats to attack (default: {list(formats())})")
    parser.add_argument("--inputs", type=int, default=100_000, help="inputs per format (0: no limit)")
    parser.add_argument("--seconds", type=float, default=600.0, help="most seconds per format (0: no limit)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the mutations")
    parser.add_argument("--input-limit", type=float, default=10.0, help="seconds per input before it is a hang")
    parser.add_argument("--memory-gb", type=float, default=4.0, help="address-space cap (0: none)")
    parser.add_argument("--jobs", type=int, default=1, help="formats fuzzed at once, one process each")
    parser.add_argument("--crash-dir", type=Path, default=Path("fuzz_crashes"), help="where crashing inputs go")
    parser.add_argument("--no-report", action="store_true", help="do not write BENCHMARKS.md")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    _limit_memory(args.memory_gb)
    started = time.perf_counter()
    results = fuzz(
        args.formats,
        inputs=args.inputs or None,
        seconds=args.seconds or None,
        seed=args.seed,
        crash_dir=args.crash_dir,
        input_limit=args.input_limit,
        jobs=args.jobs,
    )
    wall = time.perf_counter() - started
    text = table(results)
    print(text)
    if not args.no_report:
        from benchmarks.report import machine_description, update_section

        command = f"python benchmarks/fuzz_readers.py --inputs {args.inputs} --seconds {args.seconds:g}"
        command += f" --seed {args.seed} --jobs {args.jobs} --input-limit {args.input_limit:g}"
        if args.formats:
            command += " --formats " + " ".join(args.formats)
        update_section(
            "fuzz",
            f"## Reader fuzzing (`{command}`)\n\n"
            "Random mutations of valid seeds of every format through the public loaders; glTF/GLB and USD "
            "inputs go through both the mesh and the skeleton reader. Each format runs until its input count "
            "or its time budget, whichever comes first. `crash` counts exceptions other than RigwarpError "
            "(bugs); `bad message` counts errors that are not one line naming the file; `hang` counts inputs "
            f"over {args.input_limit:g} s or {args.memory_gb:g} GB.\n\nMachine: {machine_description()}.\n\n"
            f"{text}\n\n{wall:.0f} s wall time in all.",
        )
    failed = sum(s.counts[o] for r in results.values() for s in r.values() for o in ("crash", "bad message", "hang"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
