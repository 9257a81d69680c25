#!/usr/bin/env python3
"""make demo: legdrop nodes as separate processes, talking over DDS.

First the transport:
- condition_node (legdrop_daq) publishes the condition of config/sim.yaml;
- stream_monitor_node (legdrop_analysis) subscribes to both batch streams
  and the condition, prints what came through and checks it is whole;
- pattern_node (legdrop_sim) publishes DEMO_SECONDS of the test pattern on
  legdrop/encoder/samples (8 kHz) and legdrop/force/samples (1 kHz).

Then the simulated bench:
- sim_node (legdrop_sim) publishes SIM_TRIALS drops of SIM_SETUP in real time,
  as the encoder node, the force bridge and the condition node would, with
  the condition of the drops;
- stream_monitor_node checks that every sample arrived, and the demo prints
  the true energies of the simulated drops (the analysis comes with issue 4).

With ``--install-base DIR`` it starts the executables of a colcon install
(DIR/<package>/lib/<package>/<node>, where ``ros2 run`` finds them) instead
of the virtual environment's commands; .ci/run uses this to prove the colcon
install.

The demo runs in a private ROS 2 session (own domain ID, discovery on this
machine only) and exits 0 when every sample arrived, in both parts: the
exact count, no gap, no duplicate, no rejected batch, and the condition.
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
SIM_SETUP = "hydraulic_1214H"
SIM_TRIALS = 1
SIM_SEED = 1


NODES = {
    "condition_node": "legdrop_daq",
    "stream_monitor_node": "legdrop_analysis",
    "pattern_node": "legdrop_sim",
    "sim_node": "legdrop_sim",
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


def check_summary(
    summary_path: Path, expected: dict[str, int], what: str, monitor_status: int
) -> dict | None:
    """The monitor's summary if every expected sample and the condition arrived."""
    if not summary_path.exists():
        print(f"demo: FAILED, the stream monitor wrote no summary ({what})", file=sys.stderr)
        return None
    summary = json.loads(summary_path.read_text())
    problems = []
    for stream in (ENCODER, FORCE):
        figures = summary["streams"][stream.name]
        if figures["samples"] != expected[stream.name] or not figures["intact"]:
            problems.append(
                f"{stream.name}: {figures['samples']} of {expected[stream.name]} samples,"
                f" {figures['missing_samples']} missing, {figures['duplicates']} duplicates,"
                f" {figures['rejected_batches']} rejected batches"
            )
    if summary["condition"] is None:
        problems.append("no condition arrived")
    if problems or monitor_status != 0:
        print(
            f"demo: FAILED ({what}): " + "; ".join(problems or ["the monitor reported a problem"]),
            file=sys.stderr,
        )
        return None
    return summary


def run_pattern(env: dict[str, str], tmp: Path, install_base: Path | None) -> bool:
    summary_path = tmp / "summary.json"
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
        return False
    finally:
        for process in reversed(processes):
            stop(process)
    expected = {s.name: round(DEMO_SECONDS * s.rate_hz) for s in (ENCODER, FORCE)}
    summary = check_summary(summary_path, expected, "test pattern", monitor_status)
    if summary is None:
        return False
    enc, frc = summary["streams"]["encoder"], summary["streams"]["force"]
    print(
        f"demo: OK: {enc['samples']} encoder samples ({enc['rate_from_stamps_hz']:.2f} Hz)"
        f" and {frc['samples']} force samples ({frc['rate_from_stamps_hz']:.2f} Hz) crossed"
        " DDS between separate processes, none lost, and the condition with them.",
        flush=True,
    )
    return True


def run_simulator(env: dict[str, str], tmp: Path, install_base: Path | None) -> bool:
    from legdrop_sim.campaign import simulate_campaign
    from legdrop_sim.config import config_from_parameters, load_parameter_file

    # the same campaign in this process: its truth, and the sample counts to expect
    config = config_from_parameters(load_parameter_file(ROOT / "config" / "sim.yaml"))
    model = simulate_campaign(SIM_SETUP, "free", SIM_TRIALS, 0.14, seed=SIM_SEED, config=config)
    summary_path = tmp / "summary_sim.json"
    processes = []
    try:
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
        sim = start(
            "sim_node",
            "-p",
            f"setup:={SIM_SETUP}",
            "-p",
            f"trials:={SIM_TRIALS}",
            "-p",
            f"seed:={SIM_SEED}",
            "-p",
            "wait_for_subscribers:=1",
            env=env,
            install_base=install_base,
        )
        processes.append(sim)
        sim_status = sim.wait(timeout=TIMEOUT_S)
        monitor_status = monitor.wait(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        print(f"demo: FAILED, the simulator did not finish within {TIMEOUT_S:g} s", file=sys.stderr)
        return False
    finally:
        for process in reversed(processes):
            stop(process)
    if sim_status != 0:
        print(f"demo: FAILED, sim_node exited with status {sim_status}", file=sys.stderr)
        return False
    expected = {"encoder": len(model.encoder), "force": len(model.force)}
    if check_summary(summary_path, expected, "simulator", monitor_status) is None:
        return False
    print(
        f"demo: OK: sim_node published {SIM_TRIALS} simulated drop(s) of {SIM_SETUP}:"
        f" {expected['encoder']} encoder and {expected['force']} force samples over"
        f" {model.duration_s:.2f} s, none lost. The model's truth:",
        flush=True,
    )
    for d in model.drops:
        print(
            f"  drop {d.trial}: E_T {d.e_total_j * 1e3:.1f} mJ, work loop {d.e_loop_j * 1e3:.1f} mJ"
            f" = Coulomb friction {d.e_cfriction_j * 1e3:.1f} + impact"
            f" {d.e_impact_loop_j * 1e3:.1f} + viscous {d.e_viscous_j * 1e3:.1f} mJ;"
            f" peak force {d.peak_force_n:.1f} N",
            flush=True,
        )
    return True


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--install-base", type=Path, help="a colcon install folder")
    install_base = parser.parse_args().install_base
    with reserve_domain_id() as lease, tempfile.TemporaryDirectory(prefix="legdrop-demo-") as tmp:
        env = sandbox_env(lease.domain_id, Path(tmp) / "ros_log")
        print(f"demo: ROS_DOMAIN_ID={lease.domain_id}, discovery on this machine only", flush=True)
        if not run_pattern(env, Path(tmp), install_base):
            return 1
        if not run_simulator(env, Path(tmp), install_base):
            return 1
        return 0


if __name__ == "__main__":
    sys.exit(main())
