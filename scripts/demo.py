#!/usr/bin/env python3
"""make demo: three legdrop nodes as separate processes, talking over DDS.

- condition_node (legdrop_daq) publishes the condition of config/sim.yaml;
- stream_monitor_node (legdrop_analysis) subscribes to both batch streams
  and the condition, prints what came through and checks it is whole;
- pattern_node (legdrop_sim) publishes DEMO_SECONDS of the test pattern on
  legdrop/encoder/samples (8 kHz) and legdrop/force/samples (1 kHz).

With ``--install-base DIR`` it starts the executables of a colcon install
(DIR/<package>/lib/<package>/<node>, where ``ros2 run`` finds them) instead
of the virtual environment's commands; .ci/run uses this to prove the colcon
install.

The demo runs in a private ROS 2 session (own domain ID, discovery on this
machine only) and exits 0 when every sample arrived: the exact count, no gap,
no duplicate, no rejected batch, and the condition.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from legdrop_daq.contract import ENCODER, FORCE
from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PARAMS = ["--ros-args", "--params-file", str(ROOT / "config" / "sim.yaml")]
DEMO_SECONDS = 3.0
TIMEOUT_S = 60.0


NODES = {
    "condition_node": "legdrop_daq",
    "stream_monitor_node": "legdrop_analysis",
    "pattern_node": "legdrop_sim",
}


def executable(name: str, install_base: Path | None) -> Path:
    if install_base is None:
        return BIN / name
    package = NODES[name]
    return install_base / package / "lib" / package / name


def start(
    name: str, *extra: str, env: dict[str, str], install_base: Path | None
) -> subprocess.Popen[bytes]:
    path = executable(name, install_base)
    if not path.exists():
        raise FileNotFoundError(f"demo: no executable {path}")
    return subprocess.Popen([str(path), *PARAMS, *extra], env=env)


def stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--install-base", type=Path, help="a colcon install folder")
    install_base = parser.parse_args().install_base
    with reserve_domain_id() as lease, tempfile.TemporaryDirectory(prefix="legdrop-demo-") as tmp:
        env = sandbox_env(lease.domain_id, Path(tmp) / "ros_log")
        summary_path = Path(tmp) / "summary.json"
        print(f"demo: ROS_DOMAIN_ID={lease.domain_id}, discovery on this machine only", flush=True)
        processes = []
        try:
            processes.append(start("condition_node", env=env, install_base=install_base))
            monitor = start(
                "stream_monitor_node",
                "-p",
                "idle_exit_s:=1.0",
                "-p",
                f"duration_s:={TIMEOUT_S}",
                "-p",
                f"summary_path:={summary_path}",
                env=env,
                install_base=install_base,
            )
            processes.append(monitor)
            pattern = start(
                "pattern_node",
                "-p",
                f"duration_s:={DEMO_SECONDS}",
                "-p",
                "wait_for_subscribers:=1",
                env=env,
                install_base=install_base,
            )
            processes.append(pattern)
            pattern.wait(timeout=TIMEOUT_S)
            monitor_status = monitor.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            print(f"demo: FAILED, the nodes did not finish within {TIMEOUT_S:g} s", file=sys.stderr)
            return 1
        finally:
            for process in reversed(processes):
                stop(process)

        if not summary_path.exists():
            print("demo: FAILED, the stream monitor wrote no summary", file=sys.stderr)
            return 1
        summary = json.loads(summary_path.read_text())
        problems = []
        for stream in (ENCODER, FORCE):
            figures = summary["streams"][stream.name]
            expected = round(DEMO_SECONDS * stream.rate_hz)
            if figures["samples"] != expected or not figures["intact"]:
                problems.append(
                    f"{stream.name}: {figures['samples']} of {expected} samples,"
                    f" {figures['missing_samples']} missing, {figures['duplicates']} duplicates,"
                    f" {figures['rejected_batches']} rejected batches"
                )
        if summary["condition"] is None:
            problems.append("no condition arrived")
        if problems or monitor_status != 0:
            print(
                "demo: FAILED: " + "; ".join(problems or ["the monitor reported a problem"]),
                file=sys.stderr,
            )
            return 1
        enc, frc = summary["streams"]["encoder"], summary["streams"]["force"]
        print(
            f"demo: OK: {enc['samples']} encoder samples ({enc['rate_from_stamps_hz']:.2f} Hz)"
            f" and {frc['samples']} force samples ({frc['rate_from_stamps_hz']:.2f} Hz) crossed"
            " DDS between separate processes, none lost, and the condition with them.",
            flush=True,
        )
        return 0


if __name__ == "__main__":
    sys.exit(main())
