"""Private ROS 2 sessions for the tests, the demo and the benchmarks.

A shared machine may run several legdrop test sessions (and other people's
ROS 2 nodes) at once. Each session here gets

- a ROS_DOMAIN_ID that no other legdrop session on this machine holds (a lock
  file per domain ID, held for the life of the session),
- discovery kept on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST),
- its own ROS_LOG_DIR,

and a helper that spins a set of nodes until a condition holds or a timeout
passes. rclpy is imported only by :func:`spin_until`.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

# Domain IDs 1..101 are valid with the default DDS port mapping on Linux;
# 0 is left to whatever real bench runs on this machine.
_FIRST_DOMAIN = 1
_LAST_DOMAIN = 101


class DomainLease:
    """A ROS_DOMAIN_ID held for this process until :meth:`release`."""

    def __init__(self, domain_id: int, handle: Any) -> None:
        self.domain_id = domain_id
        self._handle = handle

    def release(self) -> None:
        if self._handle is not None:
            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def reserve_domain_id(lock_dir: str | os.PathLike[str] | None = None) -> DomainLease:
    """Reserve a ROS_DOMAIN_ID that no other legdrop session here holds.

    The search starts at a place derived from the process id, so that
    sessions started together do not all contend for the same ID.
    """
    folder = Path(lock_dir or Path(tempfile.gettempdir()) / "legdrop-ros-domains")
    folder.mkdir(parents=True, exist_ok=True)
    count = _LAST_DOMAIN - _FIRST_DOMAIN + 1
    start = os.getpid() % count
    for step in range(count):
        domain_id = _FIRST_DOMAIN + (start + step) % count
        handle = open(folder / f"{domain_id}.lock", "a+")  # noqa: SIM115 - held by the lease
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        return DomainLease(domain_id, handle)
    raise RuntimeError(
        f"all ROS domain IDs {_FIRST_DOMAIN}..{_LAST_DOMAIN} are held by other legdrop"
        f" sessions (lock files in {folder})"
    )


def sandbox_env(
    domain_id: int,
    log_dir: str | os.PathLike[str],
    base: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """Environment variables for a ROS 2 process of this session.

    Starts from ``base`` (default: this process's environment, which also
    carries the LD_LIBRARY_PATH that the ROS wheels' start-up hook set).
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; conflicts with the above
    env.pop("ROS_STATIC_PEERS", None)
    env["ROS_LOG_DIR"] = os.fspath(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def spin_until(
    nodes: Iterable[Any],
    condition: Callable[[], bool],
    timeout_s: float,
    *,
    poll_s: float = 0.02,
) -> bool:
    """Spin ``nodes`` in one SingleThreadedExecutor until ``condition()`` is
    true (returns True) or ``timeout_s`` has passed (returns False).

    The condition is checked before every spin step and once after the
    deadline, so a condition that became true during the last step counts.
    """
    from rclpy.executors import SingleThreadedExecutor

    nodes = list(nodes)
    if not nodes:
        raise ValueError("spin_until needs at least one node")
    executor = SingleThreadedExecutor(context=nodes[0].context)
    for node in nodes:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            executor.spin_once(timeout_sec=poll_s)
        return bool(condition())
    finally:
        for node in nodes:
            executor.remove_node(node)
        executor.shutdown()
