"""ament_python package: ``pip install .`` puts the executables in ``bin/`` with package-prefixed
names (``activeclass-classifier``, ...: nothing generic lands on ``PATH``); ``colcon build`` (via
setup.cfg) installs them in ``install/activeclass_ros/lib/activeclass_ros/`` under the short
names ``ros2 run activeclass_ros classifier`` uses."""

import os
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install_scripts import install_scripts

PACKAGE = "activeclass_ros"
#: The nodes' console scripts: package-prefixed name -> the ``ros2 run`` name (and the module).
NODE_SCRIPTS = {
    "activeclass-simulator": ("simulator", "activeclass_ros.nodes.simulator_node:main"),
    "activeclass-classifier": ("classifier", "activeclass_ros.nodes.classifier_node:main"),
    "activeclass-recorder": ("recorder", "activeclass_ros.nodes.recorder_node:main"),
    "activeclass-bag-player": ("bag_player", "activeclass_ros.nodes.bag_player_node:main"),
    "activeclass-example-tracker": ("example_tracker", "activeclass_ros.nodes.example_tracker:main"),
}


def in_package_lib(folder: str) -> bool:
    """Whether ``folder`` is a package's ``lib/<package>/`` (the ament layout of setup.cfg)."""
    return os.path.normpath(folder).endswith(os.path.join("lib", PACKAGE))


class InstallScripts(install_scripts):
    """In ``lib/<package>/`` (``colcon build``) the node scripts take their short ``ros2 run``
    names; anywhere else (``bin/``) they keep the prefixed ones."""

    def run(self):
        super().run()
        if in_package_lib(self.install_dir):
            renamed = {}
            for prefixed, (short, _) in NODE_SCRIPTS.items():
                source = os.path.join(self.install_dir, prefixed)
                if os.path.exists(source):
                    renamed[source] = os.path.join(self.install_dir, short)
                    os.replace(source, renamed[source])
            self.outfiles = [renamed.get(path, path) for path in self.outfiles]


class Develop(develop):
    """The same renaming for ``colcon build --symlink-install`` (``setup.py develop`` with the
    script folder of setup.cfg)."""

    def write_script(self, script_name, contents, mode="t", blockers=()):
        if in_package_lib(self.script_dir) and script_name in NODE_SCRIPTS:
            script_name = NODE_SCRIPTS[script_name][0]
        return super().write_script(script_name, contents, mode, blockers)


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
        "console_scripts": ["activeclass = activeclass_ros.cli:main"]
        + [f"{name} = {target}" for name, (_, target) in NODE_SCRIPTS.items()],
    },
    cmdclass={"install_scripts": InstallScripts, "develop": Develop},
)
