"""ament_python package legdrop_daq (see package.xml for what it holds)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "legdrop_daq"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        # the repository's parameter files, where the launch files look for them
        ("share/" + package_name + "/config", ["../../config/bench.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="legdrop maintainers",
    maintainer_email="maintainers@users.noreply.legdrop.example",
    description=(
        "Acquisition for the legdrop drop bench: the topic contract, the AS5311 "
        "encoder reader, the Arduino force bridge and its firmware."
    ),
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "condition_node = legdrop_daq.nodes.condition_node:main",
            "legdrop-record = legdrop_daq.bag.record:main",
            "legdrop-play = legdrop_daq.bag.play:main",
            "encoder_node = legdrop_daq.nodes.encoder_node:main",
            "force_bridge_node = legdrop_daq.nodes.force_bridge_node:main",
        ],
    },
)
