"""Lists the docs repeat from the code -- planner names, launch arguments -- read from the code.

The README, docs/ros.md, the launch file and the classifier's params file each name the
planners and the launch arguments; a name added to the code and not to them fails here.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from activeclass_ros.core.solvers import PLANNER_NAMES

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILE = REPO / "launch" / "surveillance.launch.py"


def launch_arguments() -> list[tuple[str, str, str]]:
    """``ARGUMENTS`` of the launch file, read without importing it (launch_ros is not installed here)."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "ARGUMENTS" for t in node.targets):
            return [tuple(ast.literal_eval(e)) for e in node.value.elts]
    raise AssertionError("no ARGUMENTS in the launch file")


def test_every_planner_is_named_wherever_planners_are_listed():
    readme = (REPO / "README.md").read_text()
    assert f"--planner {'|'.join(PLANNER_NAMES)}`" in readme
    ros = (REPO / "docs" / "ros.md").read_text()
    row = next(line for line in ros.splitlines() if line.startswith("| `planner` (dynamic)"))
    assert all(f"`{name}`" in row for name in PLANNER_NAMES), row
    listed = " | ".join(PLANNER_NAMES)
    assert dict((a[0], a[2]) for a in launch_arguments())["planner"] == listed
    assert f"``planner`` ({listed})" in " ".join(ast.get_docstring(ast.parse(LAUNCH_FILE.read_text())).split())
    params = (REPO / "config" / "params" / "classifier.yaml").read_text()
    assert re.search(r"planner: \w+ +# " + re.escape(listed) + "$", params, re.M)


def test_every_launch_argument_is_in_the_readme_and_the_launch_docstring():
    names = [a[0] for a in launch_arguments()]
    readme = " ".join((REPO / "README.md").read_text().split())
    sentence = readme[readme.index("surveillance.launch.py` (arguments"):]
    sentence = sentence[:sentence.index(")")]
    assert re.findall(r"`(\w+)`", sentence) == names
    docstring = " ".join(ast.get_docstring(ast.parse(LAUNCH_FILE.read_text())).split())
    assert all(f"``{name}``" in docstring for name in names)
