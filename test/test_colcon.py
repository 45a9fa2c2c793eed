"""A colcon build of the workspace (activeclass_msgs + activeclass_ros) from the PyPI colcon
packages, as a real ROS 2 install would build it, and the built executables start."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
PACKAGE_FILES = ["activeclass_ros", "config", "launch", "resource", "setup.py", "setup.cfg", "package.xml"]

pytestmark = [pytest.mark.slow, pytest.mark.ros]


def _copy_sources(src: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    pkg = src / "activeclass_ros"
    pkg.mkdir(parents=True)
    for name in PACKAGE_FILES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, pkg / name, ignore=ignore)
        elif path.exists():
            shutil.copy2(path, pkg / name)
    shutil.copytree(REPO / "msg_defs" / "activeclass_msgs", src / "activeclass_msgs", ignore=ignore)


@pytest.fixture(scope="module", params=["copies", "symlink-install"])
def workspace(tmp_path_factory, request) -> Path:
    """A built workspace: ``colcon build`` and ``colcon build --symlink-install`` (``setup.py develop``)."""
    assert shutil.which("colcon", path=str(VENV / "bin")), "colcon is not installed in the venv (requirements.txt)"
    ws = tmp_path_factory.mktemp("ws")
    _copy_sources(ws / "src")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_", "ROS_"))}
    env.update(PATH=f"{VENV / 'bin'}:{env.get('PATH', '')}", AMENT_PREFIX_PATH=str(VENV),
               CMAKE_PREFIX_PATH=str(VENV))
    build = subprocess.run(
        ["colcon", "build", *(["--symlink-install"] if request.param == "symlink-install" else []),
         "--cmake-args", f"-DPython3_EXECUTABLE={VENV / 'bin' / 'python'}", "-DBUILD_TESTING=OFF"],
        cwd=ws, env=env, capture_output=True, text=True, timeout=600,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    return ws


def _run_installed(ws: Path, command: str) -> subprocess.CompletedProcess:
    script = f". {ws / 'install' / 'setup.sh'} && {command}"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_"))}
    return subprocess.run(["bash", "-c", script], cwd=ws, env=env, capture_output=True, text=True, timeout=120)


def test_both_packages_are_installed(workspace):
    install = workspace / "install"
    assert (install / "activeclass_ros" / "share" / "activeclass_ros" / "package.xml").is_file()
    assert (install / "activeclass_ros" / "share" / "ament_index" / "resource_index" / "packages" / "activeclass_ros").is_file()
    assert (install / "activeclass_ros" / "share" / "activeclass_ros" / "config" / "models" / "medical.yaml").is_file()
    assert (install / "activeclass_msgs" / "share" / "activeclass_msgs" / "msg" / "TargetObservation.msg").is_file()


def test_ros2_run_executables_start(workspace):
    lib = workspace / "install" / "activeclass_ros" / "lib" / "activeclass_ros"
    executables = sorted(p.name for p in lib.iterdir())
    # the short `ros2 run` names here; the package-prefixed ones (activeclass-classifier, ...) only in bin/
    assert set(executables) == {"activeclass", "simulator", "classifier", "recorder", "bag_player", "example_tracker"}, executables
    for exe in executables:
        result = _run_installed(workspace, f"{lib / exe} --help")
        assert result.returncode == 0, f"{exe}: {result.stderr[-2000:]}"
    solved = _run_installed(workspace, f"{lib / 'activeclass'} solve medical --json")
    assert solved.returncode == 0, solved.stderr
    assert '"value": 0.758825' in solved.stdout
