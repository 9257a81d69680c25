"""The three ament_python packages: manifests, markers, entry points, dependencies."""

from __future__ import annotations

import ast
import configparser
import importlib
import importlib.metadata
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["legdrop_daq", "legdrop_analysis", "legdrop_sim"]
BIN = Path(sys.executable).parent

# Python import name -> rosdep key, for the imports that are not ROS packages.
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "serial": "python3-serial",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "rosbags": "python3-rosbags-pip",  # PyPI only: the pip rosdep key (ros/rosdistro#37795)
    "gpiod": "python3-libgpiod",
}
ROS_PACKAGES = {
    "rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "geometry_msgs",
    "diagnostic_msgs", "std_srvs", "rosgraph_msgs", "builtin_interfaces", "launch", "launch_ros",
}  # fmt: skip


def manifest(package: str) -> ET.Element:
    return ET.parse(ROOT / "src" / package / "package.xml").getroot()


@pytest.mark.parametrize("package", PACKAGES)
def test_manifest_is_format_3_ament_python(package):
    root = manifest(package)
    assert root.tag == "package"
    assert root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.findtext("export/build_type") == "ament_python"
    assert root.findtext("license")
    assert root.find("maintainer").get("email")


@pytest.mark.parametrize("package", PACKAGES)
def test_resource_marker_and_script_folder_let_ros2_run_find_the_nodes(package):
    assert (ROOT / "src" / package / "resource" / package).is_file()
    config = configparser.ConfigParser()
    config.read(ROOT / "src" / package / "setup.cfg")
    assert config["develop"]["script_dir"] == f"$base/lib/{package}"
    assert config["install"]["install_scripts"] == f"$base/lib/{package}"


def console_scripts(package: str) -> list[importlib.metadata.EntryPoint]:
    dist = importlib.metadata.distribution(package)
    return [ep for ep in dist.entry_points if ep.group == "console_scripts"]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_entry_point_is_a_main_and_a_venv_command(package):
    scripts = console_scripts(package)
    assert scripts, f"{package} declares no console scripts"
    for ep in scripts:
        module = importlib.import_module(ep.module)
        assert callable(getattr(module, ep.attr)), ep
        assert (BIN / ep.name).is_file(), f"{ep.name} is not in {BIN}: run make setup"


def imported_top_modules(package: str) -> dict[str, str]:
    """Top-level modules imported by the package's code -> a file importing it."""
    found: dict[str, str] = {}
    launch_files = (ROOT / "src" / package / "launch").glob("*.py")
    for path in [*(ROOT / "src" / package / package).rglob("*.py"), *launch_files]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], path.name)
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_exec_depends_are_exactly_what_the_code_imports(package):
    declared = {e.text for e in manifest(package).findall("exec_depend")}
    needed: dict[str, str] = {}
    for module, where in imported_top_modules(package).items():
        if module in sys.stdlib_module_names or module in ("__future__", package):
            continue
        if module in ROSDEP_KEYS:
            needed[ROSDEP_KEYS[module]] = where
        elif module in ROS_PACKAGES or module in PACKAGES:
            needed[module] = where
        else:
            pytest.fail(f"{package}/{where} imports {module!r}: add its rosdep key to this test")
    if package == "legdrop_daq":
        # the recorder and the player import the contract's message types by name
        from legdrop_daq.contract import TOPICS

        for spec in TOPICS:
            needed.setdefault(spec.msgtype.split("/")[0], "contract.TOPICS")
    missing = {key: where for key, where in needed.items() if key not in declared}
    assert not missing, f"{package}/package.xml lacks exec_depend for {missing}"
    unused = declared - set(needed)
    assert not unused, f"{package}/package.xml declares {unused} that its code does not import"
