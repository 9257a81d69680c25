"""The launch files name executables and parameter files that exist.

``ros2 launch`` is not on PyPI, so the launch files cannot run here. They
are imported with a stand-in for the launch API that records what each
action was given; the test then checks every Node against the packages'
console scripts and every parameter file against what setup.py installs.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / "src").glob("*/launch/*.launch.py"))


class Recorded:
    """Any launch action or substitution: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class FindPackageShare(Recorded):
    pass


class PathJoinSubstitution(Recorded):
    pass


class LaunchConfiguration(Recorded):
    pass


class DeclareLaunchArgument(Recorded):
    pass


class Node(Recorded):
    pass


@pytest.fixture
def launch_api(monkeypatch):
    """Stand-in modules for launch and launch_ros, visible to the launch file's imports."""
    modules = {
        "launch": {"LaunchDescription": Recorded},
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument},
        "launch.conditions": {"IfCondition": Recorded},
        "launch.substitutions": {
            "LaunchConfiguration": LaunchConfiguration,
            "PathJoinSubstitution": PathJoinSubstitution,
        },
        "launch_ros": {},
        "launch_ros.actions": {"Node": Node},
        "launch_ros.substitutions": {"FindPackageShare": FindPackageShare},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        for key, value in attrs.items():
            setattr(module, key, value)
        monkeypatch.setitem(sys.modules, name, module)


def load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem.replace(".", "_"), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def installed_share_files(package: str) -> dict[str, Path]:
    """share-relative path -> source file, from setup.py's data_files as setup()
    receives them (setup.py runs with setuptools.setup replaced)."""
    import os

    import setuptools

    folder = ROOT / "src" / package
    seen: dict = {}
    saved, cwd = setuptools.setup, os.getcwd()
    setuptools.setup = lambda **kwargs: seen.update(kwargs)
    try:
        os.chdir(folder)
        exec(compile((folder / "setup.py").read_text(), "setup.py", "exec"), {"__name__": "x"})
    finally:
        setuptools.setup = saved
        os.chdir(cwd)
    return {
        f"{target}/{Path(name).name}": (folder / name).resolve()
        for target, names in seen["data_files"]
        for name in names
    }


def console_scripts(package: str) -> set[str]:
    dist = importlib.metadata.distribution(package)
    return {ep.name for ep in dist.entry_points if ep.group == "console_scripts"}


def test_there_is_a_bench_and_a_simulated_bench_launch_file():
    names = {p.name for p in LAUNCH_FILES}
    assert {"bench.launch.py", "sim_bench.launch.py"} <= names


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_names_executables_and_parameter_files_that_exist(launch_api, path):
    description = load(path)
    (entities,) = description.args
    nodes = [e for e in entities if isinstance(e, Node)]
    arguments = {e.args[0]: e.kwargs for e in entities if isinstance(e, DeclareLaunchArgument)}
    assert nodes
    for node in nodes:
        package, executable = node.kwargs["package"], node.kwargs["executable"]
        assert executable in console_scripts(package), f"{package} has no {executable}"
        for params in node.kwargs["parameters"]:
            if not isinstance(params, LaunchConfiguration):
                continue  # a dict of launch arguments
            default = arguments[params.args[0]]["default_value"]
            assert isinstance(default, PathJoinSubstitution)
            share, *parts = default.args[0]
            assert isinstance(share, FindPackageShare)
            installed = installed_share_files(share.args[0])
            relative = "share/" + share.args[0] + "/" + "/".join(parts)
            assert relative in installed, f"{share.args[0]} does not install {relative}"
            source = installed[relative]
            assert source.is_file(), source
            sections = yaml.safe_load(source.read_text())
            # (a section for the node in any namespace: the launch file's namespace argument)
            name = node.kwargs["name"]
            assert f"/**/{name}" in sections, f"{source.name} has no /**/{name}"


@pytest.mark.parametrize("package", ["legdrop_daq", "legdrop_sim"])
def test_launch_files_are_installed_where_ros2_launch_finds_them(package):
    installed = installed_share_files(package)
    for path in (ROOT / "src" / package / "launch").glob("*.launch.py"):
        assert f"share/{package}/launch/{path.name}" in installed
