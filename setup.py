"""ament_python package: ``pip install .`` puts the executables in ``bin/``; ``colcon build``
(via setup.cfg) in ``install/activeclass_ros/lib/activeclass_ros/`` for ``ros2 run``."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "activeclass_ros"


def tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries that install ``folder`` under ``share/activeclass_ros/``."""
    entries: dict[str, list[str]] = {}
    for path in sorted(glob(f"{folder}/**/*", recursive=True)):
        if not path.endswith("/") and "." in path.rsplit("/", 1)[-1]:
            entries.setdefault(f"share/{PACKAGE}/" + path.rsplit("/", 1)[0], []).append(path)
    return list(entries.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *tree("config"),
        *tree("launch"),
    ],
    install_requires=["numpy", "PyYAML", "setuptools"],
    zip_safe=True,
    maintainer="activeclass_ros maintainers",
    maintainer_email="activeclass@example.com",
    description="Constrained active classification with hidden-model MDPs, for ROS 2.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "activeclass = activeclass_ros.cli:main",
            "simulator = activeclass_ros.nodes.simulator_node:main",
            "classifier = activeclass_ros.nodes.classifier_node:main",
            "recorder = activeclass_ros.nodes.recorder_node:main",
            "bag_player = activeclass_ros.nodes.bag_player_node:main",
        ],
    },
)
