"""The package layout: a root of sub-packages, and a core that runs without ROS."""

from __future__ import annotations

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
