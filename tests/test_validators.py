"""The USD files rigwarp writes pass NVIDIA's asset validator (usd-validation-nvidia) and pxr.UsdValidation.

Checkers that are off, and why:

* ``UsdAsciiPerformanceChecker`` on ``.usda`` only: it asks for crate files wherever arrays or time
  samples are large, which every rigged mesh has; ``.usda`` is the text form a user picks to read the
  file, and the same rig written as ``.usdc`` is checked with it on.
* ``ManifoldChecker`` is a warning, allowed: it counts the *source's* non-manifold vertices
  (CesiumMan's glTF splits vertices at UV seams into fans that touch at a point), and the writer
  keeps the asset's polygons as they came.
"""

from __future__ import annotations

import pytest

from rigwarp.cli import main
from rigwarp.scenes.mannequin import DEMO_BVH_PATH

from .conftest import SHARED_DATA

validation = pytest.importorskip("usd_validation_nvidia", reason="usd-validation-nvidia is not installed")

ALLOWED_WARNINGS = {"ManifoldChecker"}


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """The demo rig and a CesiumMan rig (demo BVH skeleton), each as .usda and .usdc."""
    folder = tmp_path_factory.mktemp("validators")
    paths = {}
    for suffix in (".usda", ".usdc"):
        paths[f"demo{suffix}"] = folder / f"demo{suffix}"
        assert main(["-q", "demo", "-o", str(paths[f"demo{suffix}"])]) == 0
    cesium = SHARED_DATA / "characters" / "khronos" / "CesiumMan.glb"
    if cesium.is_file():
        for suffix in (".usda", ".usdc"):
            paths[f"cesium{suffix}"] = folder / f"cesium{suffix}"
            argv = ["-q", "rig", str(cesium), "--skeleton", str(DEMO_BVH_PATH), "-o", str(paths[f"cesium{suffix}"])]
            assert main(argv) == 0
    return paths


def _problems(path) -> tuple[list[str], list[str]]:
    """(errors and failures, warnings) of the default rules, each as ``[Checker] message``."""
    engine = validation.ValidationEngine(init_rules=True)
    if path.suffix == ".usda":
        engine.disable_rule(validation.UsdAsciiPerformanceChecker)
    issues = engine.validate(str(path)).issues()
    severe, warned = [], []
    for issue in issues:
        text = f"[{issue.rule.__name__ if issue.rule else '?'}] {issue.message}"
        if issue.severity in (validation.IssueSeverity.ERROR, validation.IssueSeverity.FAILURE):
            severe.append(text)
        elif issue.severity == validation.IssueSeverity.WARNING:
            warned.append(text)
    return severe, warned


@pytest.mark.parametrize("name", ["demo.usda", "demo.usdc", "cesium.usda", "cesium.usdc"])
def test_nvidia_validator_passes(outputs, name):
    """Run the validator's default checkers on a written rig: no error or failure, no warning but the source's."""
    if name not in outputs:
        pytest.skip("CesiumMan.glb not in the shared data")
    severe, warned = _problems(outputs[name])
    assert severe == []
    assert [w for w in warned if w[1:].split("]")[0] not in ALLOWED_WARNINGS] == []


def test_ascii_performance_checker_passes_on_crate(outputs):
    """The checker that is off for .usda passes on the same rig written as .usdc."""
    engine = validation.ValidationEngine(init_rules=False)
    engine.enable_rule(validation.UsdAsciiPerformanceChecker)
    assert list(engine.validate(str(outputs["demo.usdc"])).issues()) == []
    text = validation.ValidationEngine(init_rules=False)
    text.enable_rule(validation.UsdAsciiPerformanceChecker)
    assert list(text.validate(str(outputs["demo.usda"])).issues())  # a check that can fail: it does on text


@pytest.mark.parametrize("name", ["demo.usda", "cesium.usdc"])
def test_pxr_usd_validation_passes(outputs, name):
    """Run every validator pxr.UsdValidation registers on a written rig: no error."""
    from pxr import Usd

    UsdValidation = pytest.importorskip("pxr.UsdValidation")
    if name not in outputs:
        pytest.skip("CesiumMan.glb not in the shared data")
    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    errors = context.Validate(Usd.Stage.Open(str(outputs[name])))
    assert [e.GetMessage() for e in errors] == []
