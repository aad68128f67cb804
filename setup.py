"""ament_python package set-up: works with `pip install -e .` and with colcon."""
import glob
import os

from setuptools import find_packages, setup

PACKAGE = "metareason_ros"


def tree(folder):
    """data_files entries installing a folder under share/metareason_ros/<folder>."""
    out = []
    for root, _dirs, files in os.walk(folder):
        files = [os.path.join(root, f) for f in files if not f.startswith(".")]
        if files:
            out.append((os.path.join("share", PACKAGE, root), files))
    return out


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["data/maps/*", "offline/bench/native/*.cpp"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        (os.path.join("share", PACKAGE), ["package.xml"]),
        *tree("launch"), *tree("config"), *tree("models"),
        # the bundled sample map, also under share/ for map_server and the launch file (the
        # Python code finds its copy in the package: metareason_ros.data.SAMPLE_MAP)
        (os.path.join("share", PACKAGE, "maps"),
         sorted(glob.glob(os.path.join(PACKAGE, "data", "maps", "*")))),
    ],
    # Runtime dependencies are pinned in requirements.txt (pip) and declared in package.xml
    # (rosdep); nothing here, so that a colcon build never pulls a second rclpy or numpy.
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="metareason_ros developers",
    maintainer_email="dev@metareason.invalid",
    description="Learning when to stop anytime motion planners, as a ROS 2 package",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "metareason = metareason_ros.cli.main:main",
            "planner_node = metareason_ros.nodes.planner_node:main",
            "metareasoner_node = metareason_ros.nodes.metareasoner_node:main",
        ],
    },
)
