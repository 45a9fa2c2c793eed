"""The package layout: a root of sub-packages, and a core that runs without ROS."""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import activeclass_ros

PACKAGE = Path(activeclass_ros.__file__).parent

#: Sub-packages that are the ROS edge: the only ones allowed to import rclpy.
ROS_EDGE = ("nodes", "cli")


def test_package_root_holds_only_sub_packages():
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert loose == [], f"modules at the package root: {loose}"
    subpackages = {m.name for m in pkgutil.iter_modules([str(PACKAGE)]) if m.ispkg}
    assert {"core", "domains", "online", "nodes", "cli", "bag", "viz", "experiments"} <= subpackages


def test_every_module_outside_the_ros_edge_imports_without_rclpy():
    """Import every module of every sub-package but nodes/ and cli/ in a fresh interpreter."""
    script = f"""
import importlib, json, pkgutil, sys
import activeclass_ros
names = [m.name for m in pkgutil.walk_packages(activeclass_ros.__path__, "activeclass_ros.")
         if m.name.split(".")[1] not in {ROS_EDGE!r}]
for name in names:
    importlib.import_module(name)
print(json.dumps({{"modules": names, "ros": sorted(m for m in sys.modules if m.split(".")[0] in ("rclpy", "rcl_interfaces", "activeclass_msgs"))}}))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(result["modules"]) > 30  # the walk found the package
    assert result["ros"] == [], f"ROS modules loaded by the ROS-free core: {result['ros']}"


#: The declared layers, lowest first; a module imports only from its own layer or lower ones.
LAYERS = (("files",), ("trust",), ("core",), ("domains",), ("online", "scaleout"), ("bag", "experiments"), ("viz",),
          ("nodes",), ("cli",))
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def imported_subpackages(path: Path) -> list[tuple[int, str]]:
    """``(line, sub-package)`` of every import of another part of the package in ``path``,
    function-level imports included."""
    parts = path.relative_to(PACKAGE).parts
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0:
                names = [node.module] if node.module else []
                names = [n.split(".")[1] for n in names if n.startswith("activeclass_ros.") and n.count(".") >= 1]
            else:
                base = list(parts[:-1])[:len(parts) - node.level]  # the package the dots name
                target = base + (node.module.split(".") if node.module else [a.name for a in node.names])
                names = [target[0]] if target else []
            out += [(node.lineno, name) for name in names]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[1]) for a in node.names
                    if a.name.startswith("activeclass_ros.") and a.name.count(".") >= 1]
    return out


def package_imports() -> dict[str, list[tuple[str, int, str]]]:
    """Sub-package -> ``(module, line, imported sub-package)`` of its imports of other sub-packages."""
    edges: dict[str, list[tuple[str, int, str]]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).parts
        if len(parts) < 2:
            continue
        edges.setdefault(parts[0], [])
        for line, target in imported_subpackages(path):
            if target != parts[0] and (PACKAGE / target).is_dir():
                edges[parts[0]].append((str(path.relative_to(PACKAGE)), line, target))
    return edges


def test_every_sub_package_has_a_declared_layer():
    undeclared = sorted(set(package_imports()) - set(RANK))
    assert undeclared == [], f"sub-packages without a declared layer (add them to LAYERS): {undeclared}"


def test_every_import_runs_down_the_layers():
    """core < domains < online, scaleout < bag, experiments < viz < nodes < cli (files lowest),
    function bodies included."""
    upward = [f"{module}:{line} imports {target}" for package, edges in package_imports().items()
              for module, line, target in edges if RANK.get(target, -1) > RANK.get(package, -1)]
    assert upward == [], "imports up the layers:\n" + "\n".join(upward)


def test_no_import_circle_between_sub_packages():
    graph = {package: {target for _, _, target in edges} for package, edges in package_imports().items()}

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        return any(n == goal or (n not in seen and reaches(n, goal, seen | {n})) for n in graph.get(start, ()))

    circles = sorted(f"{a} <-> {b}" for a in graph for b in graph[a] if a < b and reaches(b, a, {b}))
    circles += sorted(f"{a} <-> {b}" for a in graph for b in graph[a] if a > b and reaches(b, a, {b})
                      and f"{b} <-> {a}" not in circles)
    assert circles == [], f"import circles between sub-packages: {circles}"


def test_the_layer_check_sees_function_level_and_relative_imports(tmp_path, monkeypatch):
    """The checker finds an upward import hidden in a function body, absolute or relative."""
    module = tmp_path / "core" / "sneaky.py"
    module.parent.mkdir()
    module.write_text("def f():\n    from ..cli import main\n    import activeclass_ros.nodes.entry\n"
                      "from . import problem\nfrom .. import scaleout\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path)
    assert sorted(imported_subpackages(module)) == [(2, "cli"), (3, "nodes"), (4, "core"), (5, "scaleout")]


def test_no_test_module_imports_another():
    """Fixtures live in conftest.py, shared helpers in helper modules (bag_helpers, ros_helpers, ...):
    a test module never imports another test module."""
    tests = Path(__file__).parent
    modules = {p.stem for p in tests.glob("test_*.py")}
    found = []
    for path in sorted(tests.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([node.module] if isinstance(node, ast.ImportFrom) and node.module else
                     [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            found += [f"{path.name}:{node.lineno} imports {n}" for n in names if n.split(".")[0] in modules]
    assert found == [], found
