"""The house rules that a reader relies on: data flows one way (no import cycles inside rigwarp) and the
package face ``rigwarp/__init__.py`` is imported only from outside. Read from the source with ``ast``, so
function-level (lazy) imports count as well."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rigwarp"
KERNELS = ROOT / "kernels"


def _module_name(path: pathlib.Path) -> str:
    return "rigwarp." + path.stem


def _imports(path: pathlib.Path, module: str) -> list[tuple[str, int]]:
    """Every rigwarp module ``path`` imports, at any depth, as (dotted name, line); the face is "rigwarp"."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names if alias.name.split(".")[0] == "rigwarp"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            if target.split(".")[0] != "rigwarp":
                continue
            if target == "rigwarp":
                # ``from . import x`` names a submodule when x is one, else an attribute of the face.
                for alias in node.names:
                    sub = f"rigwarp.{alias.name}"
                    found.append((sub if (PACKAGE / f"{alias.name}.py").is_file() else "rigwarp", node.lineno))
            else:
                found.append((target, node.lineno))
    return found


def _graph() -> dict[str, dict[str, int]]:
    graph = {}
    for path in sorted(PACKAGE.glob("*.py")):
        if path.name == "__init__.py":
            continue
        module = _module_name(path)
        edges = {}
        for target, line in _imports(path, module):
            # rigwarp.kernels.* is a leaf (kernels never import rigwarp, checked below).
            if target.startswith("rigwarp.kernels") or target.startswith("rigwarp.scenes"):
                continue
            edges.setdefault(target, line)
        graph[module] = edges
    return graph


def test_nothing_inside_rigwarp_imports_the_package_face():
    """Import no name from ``rigwarp/__init__.py`` inside the package (the face is for users)."""
    graph = _graph()
    offenders = [f"{module} line {edges['rigwarp']}" for module, edges in graph.items() if "rigwarp" in edges]
    assert not offenders, f"imports of the package face from inside: {offenders}"


def test_rigwarp_modules_import_no_cycle():
    """Find no import cycle among rigwarp's modules, lazy imports included."""
    graph = _graph()
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    stack: list[str] = []
    cycles = []

    def visit(module: str) -> None:
        state[module] = 1
        stack.append(module)
        for target in graph.get(module, {}):
            if target not in graph:
                continue
            if state.get(target) == 1:
                cycles.append(" -> ".join([*stack[stack.index(target) :], target]))
            elif target not in state:
                visit(target)
        stack.pop()
        state[module] = 2

    for module in graph:
        if module not in state:
            visit(module)
    assert not cycles, "import cycles: " + "; ".join(cycles)


@pytest.mark.parametrize("path", sorted(KERNELS.glob("*.py")), ids=lambda p: p.name)
def test_kernels_do_not_import_rigwarp(path):
    """Keep every kernel module free of host imports (kernels are the bottom floor)."""
    assert not _imports(path, "rigwarp.kernels." + path.stem), f"{path.name} imports rigwarp"


def test_no_kernel_is_defined_inside_rigwarp():
    """Define every @wp.kernel in kernels/, never in a host module."""
    offenders = [p.name for p in PACKAGE.glob("*.py") if "@wp.kernel" in p.read_text(encoding="utf-8")]
    assert not offenders, offenders


def test_help_and_version_do_not_import_warp():
    """Answer `rigwarp --help` and `--version` without importing Warp, scipy or pxr."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from rigwarp.cli import main\n"
        "for argv in (['--version'], ['--help']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = [m for m in ('warp', 'scipy', 'pxr', 'trimesh', 'matplotlib') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "rigwarp " in out and "HEAVY []" in out, out
