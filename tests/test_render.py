"""Tests of the headless preview pictures (matplotlib Agg), from rigwarp objects and from USD stages."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from rigwarp.errors import InputError
from rigwarp.pipeline import rig_to_usd
from rigwarp.render import decimate_mesh, render_preview, render_usd
from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs
from rigwarp.types import Mesh
from rigwarp.usdskel import write_inspect_stage


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo mannequin rigged with the demo BVH, written as a stage with debug prims."""
    mannequin = build_mannequin(pose="demo")
    limbs = {tag: tuple(float(c) for c in p) for tag, p in load_demo_limbs().items()}
    path = tmp_path_factory.mktemp("render") / "demo.usda"
    return rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, path, limbs=limbs, debug_layer=True, device="cpu")


def _pixels(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB")).astype(np.int16)


def _drawn_fraction(pixels: np.ndarray) -> float:
    """Share of pixels that are not the white background."""
    return float(np.mean(np.any(pixels < 245, axis=-1)))


def _assert_views_drawn(path, size, view_count) -> np.ndarray:
    pixels = _pixels(path)
    assert pixels.shape == (size[1], size[0], 3)
    for panel in np.array_split(pixels, view_count, axis=1):
        assert _drawn_fraction(panel) > 0.02  # each view shows the figure, not an empty panel
    return pixels


def test_render_preview_draws_both_views(demo, tmp_path):
    """Write a PNG of the requested size whose front and side panels both show the rigged mesh."""
    path = render_preview(tmp_path / "rig.png", demo.mesh, rig=demo.rig)
    _assert_views_drawn(path, (1200, 800), 2)
    assert path.stat().st_size < 300_000


def test_render_preview_skeleton_labels_and_views(demo, tmp_path):
    """Draw an inspect-style picture (geometric skeleton, labels) in one, three or four views and any size."""
    skeleton = demo.rig.geometric
    labels = dict(demo.rig.limb_nodes)
    plain = render_preview(tmp_path / "plain.png", demo.mesh, skeleton=skeleton, views=("front",), size=(500, 600))
    labelled = render_preview(
        tmp_path / "labelled.png", demo.mesh, skeleton=skeleton, labels=labels, views=("front",), size=(500, 600)
    )
    _assert_views_drawn(plain, (500, 600), 1)
    assert np.any(_pixels(plain) != _pixels(labelled))  # the labels show
    path = render_preview(tmp_path / "four.png", demo.mesh, skeleton=skeleton, views=("front", "side", "back", "top"))
    _assert_views_drawn(path, (1200, 800), 4)


def test_render_preview_of_a_frame_poses_the_mesh(demo, tmp_path):
    """Skin the mesh to an animation frame: the picture differs from the bind pose's."""
    weights = (demo.joint_indices, demo.joint_weights)
    rest = render_preview(tmp_path / "rest.png", demo.mesh, rig=demo.rig, title="")
    posed = render_preview(
        tmp_path / "posed.png", demo.mesh, rig=demo.rig, frame=demo.animation.frame_count // 2,
        animation=demo.animation, weights=weights, title="",
    )  # fmt: skip
    _assert_views_drawn(posed, (1200, 800), 2)
    assert np.mean(np.any(_pixels(rest) != _pixels(posed), axis=-1)) > 0.01


def test_render_usd_rig_and_inspect_stages(demo, tmp_path):
    """Render a rigged stage at rest and at a frame, and an inspection stage, all with both views drawn."""
    rest = render_usd(demo.path, tmp_path / "rest.png")
    posed = render_usd(demo.path, tmp_path / "posed.png", frame=demo.animation.frame_count // 2)
    _assert_views_drawn(rest, (1200, 800), 2)
    _assert_views_drawn(posed, (1200, 800), 2)
    assert np.mean(np.any(_pixels(rest)[60:] != _pixels(posed)[60:], axis=-1)) > 0.01  # below the titles
    stage = write_inspect_stage(tmp_path / "inspect.usda", demo.mesh, demo.rig.geometric, labels=demo.rig.limb_nodes)
    _assert_views_drawn(render_usd(stage, tmp_path / "inspect.png", size=(800, 500)), (800, 500), 2)


def test_z_up_mesh_renders_like_its_y_up_original(demo, tmp_path):
    """Draw a Z-up copy of the mesh and rig (x, y, z) -> (x, -z, y) as the same picture as the Y-up original."""
    to_z_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    vertices = demo.mesh.vertices @ to_z_up.T
    z_up = Mesh(vertices, demo.mesh.faces, name=demo.mesh.name, up_axis="Z")
    y_image = render_preview(tmp_path / "y.png", demo.mesh, views=("front", "side"), size=(600, 400))
    z_image = render_preview(tmp_path / "z.png", z_up, views=("front", "side"), size=(600, 400))
    difference = np.abs(_pixels(y_image) - _pixels(z_image))
    assert np.mean(difference.max(axis=-1) > 40) < 0.002  # the same up to rounding at a few edge pixels


def test_render_rejects_bad_requests(demo, tmp_path):
    """Raise InputError for a non-PNG target, an unknown view, frames outside the motion or without one."""
    with pytest.raises(InputError, match="PNG"):
        render_preview(tmp_path / "out.jpg", demo.mesh)
    with pytest.raises(InputError, match="unknown view"):
        render_preview(tmp_path / "out.png", demo.mesh, views=("front", "diagonal"))
    with pytest.raises(InputError, match="needs the rig"):
        render_preview(tmp_path / "out.png", demo.mesh, rig=demo.rig, frame=0)
    with pytest.raises(InputError, match="outside"):
        render_usd(demo.path, tmp_path / "out.png", frame=demo.animation.frame_count + 5)
    stage = write_inspect_stage(tmp_path / "inspect.usda", demo.mesh, demo.rig.geometric)
    with pytest.raises(InputError, match="no animation"):
        render_usd(stage, tmp_path / "out.png", frame=0)
    with pytest.raises(InputError, match="no such USD file"):
        render_usd(tmp_path / "missing.usda", tmp_path / "out.png")
    assert not (tmp_path / "out.png").exists()


def test_decimate_mesh_meets_the_budget_and_keeps_the_shape():
    """Cluster an 80K-triangle sphere under 30K triangles within a cluster of its radius; leave small meshes."""
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=1.0)
    assert len(sphere.faces) > 30_000
    vertices, faces = decimate_mesh(sphere.vertices, sphere.faces, max_triangles=30_000)
    assert 5_000 < len(faces) <= 30_000
    used = vertices[np.unique(faces)]
    np.testing.assert_allclose(np.linalg.norm(used, axis=1), 1.0, atol=0.03)
    small_vertices, small_faces = decimate_mesh(sphere.vertices[:10], sphere.faces[:0], max_triangles=30_000)
    assert len(small_faces) == 0 and len(small_vertices) == 10
