"""Test fixtures: a private ROS 2 session per test run, nodes and processes.

At start-up (before anything initialises rclpy) the session reserves a
ROS_DOMAIN_ID that no other legdrop session on this machine holds, keeps DDS
discovery on localhost and points ROS_LOG_DIR at a temporary folder. The
settings go into os.environ, so node processes started by tests inherit them.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings as hypothesis_settings

from legdrop_daq.ros_sandbox import DomainLease, reserve_domain_id, sandbox_env, spin_until

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

# The property tests draw the same examples on every run (a failure is one
# that repeats, not luck); `pytest --hypothesis-seed N` or
# HYPOTHESIS_PROFILE=explore draws fresh ones.
hypothesis_settings.register_profile("repeatable", derandomize=True)
hypothesis_settings.register_profile("explore", derandomize=False)
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

_lease: DomainLease | None = None
_log_dir: str | None = None


def pytest_configure(config: pytest.Config) -> None:
    global _lease, _log_dir
    _lease = reserve_domain_id()
    _log_dir = tempfile.mkdtemp(prefix="legdrop-test-roslog-")
    # (Built before the clear: sandbox_env starts from this environment, PATH included.)
    env = sandbox_env(_lease.domain_id, _log_dir)
    os.environ.clear()
    os.environ.update(env)


#: Modules of the long checks: the emulated bench's campaigns through the
#: real nodes, the paper's composition table through legdrop-sim and
#: legdrop-analyze, the colcon install. `make test-bench` runs them (pytest
#: -m campaign), `make test` leaves them out (pytest.ini).
CAMPAIGN_MODULES = (
    "test_emulated_bench.py",
    "test_bench_record_replay.py",
    "test_sim_composition.py",
    "test_colcon_install.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in CAMPAIGN_MODULES:
            item.add_marker(pytest.mark.campaign)


def pytest_report_header(config: pytest.Config) -> str:
    return (
        f"ROS 2 sandbox: ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')},"
        f" discovery {os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')},"
        f" ROS_LOG_DIR={os.environ.get('ROS_LOG_DIR')}"
    )


def pytest_unconfigure(config: pytest.Config) -> None:
    if _lease is not None:
        _lease.release()
    if _log_dir is not None:
        shutil.rmtree(_log_dir, ignore_errors=True)


@pytest.fixture(scope="session")
def ros() -> Iterator[Any]:
    """rclpy initialised for the test session; shut down at the end."""
    import rclpy

    rclpy.init()
    try:
        yield rclpy
    finally:
        rclpy.try_shutdown()


@pytest.fixture
def make_node(ros: Any) -> Iterator[Callable[..., Any]]:
    """Build rclpy nodes (``make_node(NodeClass_or_name, **kw)``); destroyed after the test."""
    from rclpy.node import Node

    nodes: list[Any] = []

    def factory(kind: Any = "legdrop_test", **kwargs: Any) -> Any:
        node = Node(kind, **kwargs) if isinstance(kind, str) else kind(**kwargs)
        nodes.append(node)
        return node

    yield factory
    for node in reversed(nodes):
        node.destroy_node()


@pytest.fixture
def spin() -> Callable[..., bool]:
    """``spin(nodes, condition, timeout_s)``: see legdrop_daq.ros_sandbox.spin_until."""
    return spin_until


class NodeProcess:
    """A node executable of the venv running as its own process."""

    def __init__(self, name: str, args: list[str], log_path: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        executable = BIN / name
        if not executable.exists():
            raise FileNotFoundError(f"no executable {executable}: run make setup")
        self.process = subprocess.Popen(
            [str(executable), *args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=dict(os.environ),
        )

    def wait(self, timeout: float) -> int:
        return self.process.wait(timeout=timeout)

    def stop(self, timeout: float = 10.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
        return self.process.returncode

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Callable[..., NodeProcess]]:
    """Start node executables as processes (``launch(name, *ros_args)``);
    every one is stopped (SIGINT, then SIGKILL) after the test."""
    started: list[NodeProcess] = []

    def start(name: str, *args: str) -> NodeProcess:
        process = NodeProcess(name, list(args), tmp_path / f"{name}-{len(started)}.log")
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()
