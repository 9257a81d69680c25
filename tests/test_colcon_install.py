"""The Pi's install path: colcon builds the three packages, and every node starts as
``ros2 run`` would start it (the ament index finds the package, the executable is
``<prefix>/lib/<package>/<name>``, the environment is install/setup.bash's), with
the parameter files the packages installed, in a namespace: the parameter
files' sections reach it, and its /diagnostics status names carry the
namespace.

No ``ros2`` CLI here (ROS 2 from PyPI): the lookup is ament_index_python's, which is
what ros2run calls. On the Pi, ``ros2 run`` itself does the same.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / "colcon"

#: namespace, package, executable, ROS arguments (share/... = the installed
#: files), its status name. encoder_node, pattern_node and sim_node all
#: publish the bench's streams: one namespace each.
NODES = [
    ("/bench7", "legdrop_daq", "condition_node",
     ["--params-file", "share/legdrop_daq/config/bench.yaml"], None),
    ("/bench7", "legdrop_daq", "encoder_node",
     ["-p", "backend:=emulated", "-p", "rt_priority:=0", "-p", "cpu:=-1"],
     "bench7/encoder_node: AS5311"),
    ("/bench7", "legdrop_daq", "force_bridge_node",
     ["-p", "port:=/nonexistent/ttyACM9", "-p", "newtons_per_volt:=80.0"],
     "bench7/force_bridge_node: force"),
    ("/bench7", "legdrop_analysis", "stream_monitor_node", [],
     "bench7/stream_monitor_node: encoder"),
    ("/bench7", "legdrop_analysis", "analysis_node",
     ["--params-file", "share/legdrop_daq/config/bench.yaml"], "bench7/analysis_node: analysis"),
    ("/bench8", "legdrop_sim", "pattern_node", [], None),
    ("/bench9", "legdrop_sim", "sim_node",
     ["--params-file", "share/legdrop_sim/config/sim.yaml", "-p", "trials:=1"],
     "bench9/sim_node: simulator"),
]  # fmt: skip

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    """colcon build of src/ into a fresh install folder."""
    work = tmp_path_factory.mktemp("colcon")
    done = subprocess.run(
        [str(COLCON), "--log-base", str(work / "log"), "build", "--base-paths", str(ROOT / "src"),
         "--build-base", str(work / "build"), "--install-base", str(work / "install")],
        cwd=work, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return work / "install"


def sourced(install: Path, command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``command`` in bash after ``source install/setup.bash``."""
    return subprocess.run(
        ["bash", "-c", f"source {install}/setup.bash && {command}"],
        capture_output=True, text=True, timeout=timeout, check=False, env=dict(os.environ),
    )  # fmt: skip


def test_the_packages_install_their_files_where_ros2_finds_them(install):
    for package in ("legdrop_daq", "legdrop_analysis", "legdrop_sim"):
        share = install / package / "share"
        assert (share / "ament_index/resource_index/packages" / package).is_file()
        assert (share / package / "package.xml").is_file()
    # the parameter files and the PlotJuggler layout are the packages' own, and
    # the repository's config/ links to them
    for package, name in (("legdrop_daq", "bench.yaml"), ("legdrop_sim", "sim.yaml"),
                          ("legdrop_analysis", "plotjuggler_bench.xml")):  # fmt: skip
        installed = install / package / "share" / package / "config" / name
        assert installed.read_bytes() == (ROOT / "src" / package / "config" / name).read_bytes()
        assert (ROOT / "config" / name).resolve() == (ROOT / "src" / package / "config" / name)
    # the code comes from the install, not from the venv's editable copies
    done = sourced(install, f"{sys.executable} -c 'import legdrop_sim, legdrop_analysis;"
                            " print(legdrop_sim.__file__, legdrop_analysis.__file__)'")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.count(str(install)) == 2, done.stdout


def test_every_node_starts_as_ros2_run_starts_it(install, tmp_path):
    from legdrop_daq.ros_sandbox import reserve_domain_id

    lookup = (
        f"{sys.executable} -c 'import sys; from ament_index_python.packages import"
        " get_package_prefix as p; print(*(p(n) for n in sys.argv[1:]))'"
        " legdrop_daq legdrop_analysis legdrop_sim"
    )
    found = sourced(install, lookup)
    assert found.returncode == 0, found.stderr
    prefixes = dict(zip(("legdrop_daq", "legdrop_analysis", "legdrop_sim"),
                        found.stdout.split(), strict=True))  # fmt: skip
    with reserve_domain_id() as lease:
        env = {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id)}
        started = []
        for namespace, package, name, given, _ in NODES:
            exe = Path(prefixes[package]) / "lib" / package / name
            assert exe.is_file() and os.access(exe, os.X_OK), exe
            args = [str(Path(prefixes[a.split("/")[1]]) / a) if a.startswith("share/") else a
                    for a in given]  # fmt: skip
            log = open(tmp_path / f"{name}.log", "wb")  # noqa: SIM115 - closed below
            command = " ".join([str(exe), "--ros-args", "-r", f"__ns:={namespace}", *args])
            process = subprocess.Popen(
                ["bash", "-c", f"source {install}/setup.bash && exec {command}"],
                stdout=log, stderr=subprocess.STDOUT, env=env,
            )  # fmt: skip
            started.append((name, process, log))
        names = diagnostics_names(env, expect={n for *_, n in NODES if n}, timeout=90.0)
        time.sleep(1.0)
        alive = {name: process.poll() is None for name, process, _ in started}
        for name, process, _ in started:
            if alive[name]:
                process.send_signal(signal.SIGINT)
        codes = {}
        deadline = time.monotonic() + 30.0  # (seven nodes stop together on two cores)
        for name, process, log in started:
            try:
                left = max(1.0, deadline - time.monotonic())
                codes[name] = (alive[name], process.wait(timeout=left))
            except subprocess.TimeoutExpired:
                process.kill()
                codes[name] = (alive[name], process.wait())
            log.close()
    outputs = {n: (tmp_path / f"{n}.log").read_text(errors="replace") for _, _, n, *_ in NODES}
    for name, (alive, code) in codes.items():
        # sim_node's one drop may end it on its own, with status 0;
        # stream_monitor_node's status says whether the streams were whole (1:
        # the emulated chip's late reads on a shared machine): it ended cleanly
        # when it printed its final figures
        ok = code == 0 or (name == "stream_monitor_node" and "final:" in outputs[name])
        assert (alive or name == "sim_node") and ok, (name, code, outputs[name][-2000:])
    missing = {n for *_, n in NODES if n} - names
    assert not missing, (missing, names)
    assert all(n.startswith(("bench7/", "bench8/", "bench9/")) for n in names), names


def diagnostics_names(env: dict[str, str], expect: set[str], timeout: float) -> set[str]:
    """The /diagnostics status names seen (in a listener process) until all of
    ``expect`` came or ``timeout`` passed."""
    script = (
        "import sys, time, rclpy\n"
        "from diagnostic_msgs.msg import DiagnosticArray\n"
        "rclpy.init(); node = rclpy.create_node('colcon_test_listener')\n"
        "names = set(); expect = set(sys.argv[1:])\n"
        "node.create_subscription(DiagnosticArray, '/diagnostics',"
        " lambda m: names.update(s.name for s in m.status), 10)\n"
        f"end = time.monotonic() + {timeout}\n"
        "while time.monotonic() < end and not expect <= names:\n"
        "    rclpy.spin_once(node, timeout_sec=0.1)\n"
        "print('\\n'.join(sorted(names)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, *sorted(expect)], capture_output=True, text=True,
        timeout=timeout + 30, env=env, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return set(filter(None, done.stdout.splitlines()))
