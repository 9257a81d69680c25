"""The three ament_python packages: manifests, markers, entry points, dependencies."""

from __future__ import annotations

import ast
import configparser
import importlib
import importlib.metadata
import json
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


#: What ros/rosdistro says of our dependency keys (scripts/rosdep_snapshot.py
#: wrote it from a rosdistro checkout; its commit is in the file).
ROSDISTRO = json.loads((ROOT / "tests" / "data" / "rosdistro_jazzy.json").read_text())
DEPEND_TAGS = ("depend", "build_depend", "exec_depend", "test_depend", "buildtool_depend")


def _resolves_on_noble(rule: object) -> bool:
    """A rosdep rule for Ubuntu that gives packages on 24.04 (noble)."""
    if isinstance(rule, dict) and not {"pip", "packages"} & set(rule):
        rule = rule.get("noble", rule.get("*"))
    return bool(rule)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_dependency_key_is_one_rosdep_resolves_on_the_pi(package):
    assert len(ROSDISTRO["rosdistro_commit"]) == 40
    for tag in DEPEND_TAGS:
        for element in manifest(package).findall(tag):
            key = element.text
            if key in PACKAGES or key in ROSDISTRO["ros_packages"]:
                continue  # ours, or released for Jazzy
            assert key in ROSDISTRO["rosdep"], (
                f"{package}: {key} is neither a Jazzy package nor a rosdep key:"
                " run scripts/rosdep_snapshot.py on a rosdistro checkout"
            )
            rule = ROSDISTRO["rosdep"][key]
            assert _resolves_on_noble(rule.get("ubuntu")), (package, key, rule)
            assert rule.get("debian"), (package, key, rule)


#: import name -> the PyPI distribution that provides it
PYPI_NAMES = {
    "numpy": "numpy",
    "scipy": "scipy",
    "serial": "pyserial",
    "yaml": "PyYAML",
    "matplotlib": "matplotlib",
    "rosbags": "rosbags",
    "gpiod": "gpiod",
}
#: imports that are an extra, not a requirement: name -> extra
OPTIONAL = {"gpiod": "gpio"}


def setup_call(package: str) -> dict[str, object]:
    tree = ast.parse((ROOT / "src" / package / "setup.py").read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    (call,) = [n for n in calls if getattr(n.func, "id", "") == "setup"]
    return {k.arg: ast.literal_eval(k.value) for k in call.keywords
            if k.arg in ("install_requires", "extras_require")}  # fmt: skip


@pytest.mark.parametrize("package", PACKAGES)
def test_install_requires_is_what_the_code_imports_from_pypi(package):
    """So that ``pip install src/<package>`` gives a package that imports
    (rclpy and the messages come from ROS 2 itself)."""
    setup = setup_call(package)
    required = {r.split(">")[0].split("=")[0] for r in setup["install_requires"]} - {"setuptools"}
    extras = {name: {r.split(">")[0] for r in reqs}
              for name, reqs in setup.get("extras_require", {}).items()}  # fmt: skip
    needed, optional = set(), {}
    for module in imported_top_modules(package):
        if module in PACKAGES and module != package:
            needed.add(module)
        elif module in OPTIONAL:
            optional.setdefault(OPTIONAL[module], set()).add(PYPI_NAMES[module])
        elif module in PYPI_NAMES:
            needed.add(PYPI_NAMES[module])
    assert required == needed
    assert extras == optional
