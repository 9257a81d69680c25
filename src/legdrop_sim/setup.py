"""ament_python package legdrop_sim (see package.xml for what it holds)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "legdrop_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        # the parameter file, where the launch files look for it (the
        # repository's config/sim.yaml is a link to it)
        ("share/" + package_name + "/config", ["config/sim.yaml"]),
    ],
    # What the code imports from PyPI (and the packages below it); rclpy and
    # the message packages come from ROS 2 (apt, or the ros-jazzy-* wheels).
    install_requires=["setuptools", "legdrop_daq", "numpy", "scipy", "PyYAML"],
    zip_safe=True,
    maintainer="legdrop maintainers",
    maintainer_email="maintainers@users.noreply.legdrop.example",
    description=(
        "Simulation for the legdrop drop bench: the leg model, sensor models "
        "and nodes that publish the hardware topics."
    ),
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "pattern_node = legdrop_sim.nodes.pattern_node:main",
            "sim_node = legdrop_sim.nodes.sim_node:main",
            "legdrop-sim = legdrop_sim.cli:main",
            "legdrop-emulated-bench = legdrop_sim.emulated_bench:main",
        ],
    },
)
