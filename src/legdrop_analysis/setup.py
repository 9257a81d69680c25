"""ament_python package legdrop_analysis (see package.xml for what it holds)."""

from setuptools import find_packages, setup

package_name = "legdrop_analysis"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="legdrop maintainers",
    maintainer_email="maintainers@users.noreply.legdrop.example",
    description=(
        "Analysis for the legdrop drop bench: stream checks, drop segmentation, "
        "filters, work-loop energies."
    ),
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "stream_monitor_node = legdrop_analysis.nodes.stream_monitor_node:main",
            "analysis_node = legdrop_analysis.nodes.analysis_node:main",
            "legdrop-analyze = legdrop_analysis.analyze:main",
        ],
    },
)
