#!/usr/bin/env python3
"""The live chain's CPU budget: every node and the recorder at the bench's rates.

Runs the emulated bench (legdrop_sim.emulated_bench: encoder_node with its
sampler process reading the emulated AS5311 at 8 kHz, force_bridge_node
reading the Arduino stand-in on a pseudo-terminal at 1 kHz,
condition_node) with analysis_node, stream_monitor_node and legdrop-record
beside it, each its own process over DDS, as on the bench Pi, through one
simulated campaign. Over the campaign (after --settle-s of start-up) it
measures each process's CPU share from /proc/<pid>/stat (user + system
time over wall time, in % of one core), and the latency of each
legdrop/drop message after the lift-off it reports: in wall time (arrival
in this process minus the lift-off stamp, both on the host clock) and in
stream time (the stamp the node had reached when it published, minus the
lift-off).

The sampler process has a core of its own on the Pi (isolcpus, see
docs/bench-and-pi.md): its share is printed apart and left out of the
total, which the budget wants within --budget % of one core here. This
process (the Arduino stand-in's thread and the listener) stands for the
Arduino and the measurement: printed, not counted.

    .venv/bin/python bench/live_chain.py [--setup hydraulic_1214H] [--trials 6]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

CLK_TCK = os.sysconf("SC_CLK_TCK")


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of one process so far (NaN when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(int(entry.name))
    return out


def process_name(pid: int) -> str:
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "?"
    text = b" ".join(cmdline).decode(errors="replace")
    if "multiprocessing" in text and "resource_tracker" in text:
        return "resource tracker"
    if "multiprocessing" in text:
        return "sampler"
    return Path(cmdline[0].decode()).name


def start(name: str, args: list[str], logs: Path, bin_dir: Path) -> subprocess.Popen[bytes]:
    log = open(logs / f"{name}.log", "wb")  # noqa: SIM115 - closed below
    process = subprocess.Popen(
        [str(bin_dir / name), *args], stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ)
    )
    log.close()
    return process


def stop(processes: dict[str, subprocess.Popen[bytes]]) -> dict[str, int]:
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    status = {}
    for name, process in processes.items():
        try:
            status[name] = process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            status[name] = process.wait()
    return status


def run(args: argparse.Namespace, work: Path) -> int:
    from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

    lease = reserve_domain_id()
    os.environ.update(sandbox_env(lease.domain_id, work))
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from legdrop_analysis.drop_messages import figures_of
    from legdrop_daq.bag.record import message_class
    from legdrop_daq.contract import DROP_TOPIC, RESULT_QOS, rclpy_qos, topic_spec
    from legdrop_sim.emulated_bench import EmulatedBench, EmulatedBenchConfig

    config = EmulatedBenchConfig(
        setup=args.setup, mode=args.mode, trials=args.trials, seed=args.seed,
        encoder_rt_priority=args.rt_priority, encoder_spin_s=args.spin_s,
    )  # fmt: skip
    bench = EmulatedBench(config, workdir=work)
    bin_dir = bench.bin_dir
    rclpy.init()
    listener = rclpy.create_node("legdrop_budget_listener")
    arrivals: list[tuple[float, dict]] = []

    def on_drop(msg) -> None:
        for status in getattr(msg, "status", [msg]):  # a DiagnosticStatus or an array of them
            arrivals.append((time.time(), figures_of(status)))

    listener.create_subscription(
        message_class(topic_spec(DROP_TOPIC).msgtype), DROP_TOPIC, on_drop, rclpy_qos(RESULT_QOS)
    )
    executor = SingleThreadedExecutor()
    executor.add_node(listener)
    extra: dict[str, subprocess.Popen[bytes]] = {}
    try:
        extra["analysis_node"] = start("analysis_node", [], work, bin_dir)
        extra["stream_monitor_node"] = start("stream_monitor_node", [], work, bin_dir)
        extra["legdrop-record"] = start("legdrop-record", [str(work / "bag")], work, bin_dir)
        bench.start()
        processes = {**bench.processes, **extra}
        print(
            f"live chain: {args.trials} {args.mode} drops of {args.setup},"
            f" {bench.campaign.duration_s:.1f} s of campaign ({load()})",
            flush=True,
        )
        measure_from = time.time() + args.settle_s
        while time.time() < measure_from:
            executor.spin_once(timeout_sec=0.05)
        pids = {name: p.pid for name, p in processes.items()}
        for child in children(processes["encoder_node"].pid):
            pids[f"encoder_node: {process_name(child)}"] = child
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        own0, wall0 = time.process_time(), time.monotonic()
        end = bench.end_time + 1.0
        while time.time() < end:
            failed = bench.failed() or next(
                (n for n, p in extra.items() if p.poll() is not None), None
            )
            if failed:
                print(f"  {failed} exited early: see {work / (failed + '.log')}")
                return 1
            executor.spin_once(timeout_sec=0.05)
        wall = time.monotonic() - wall0
        cpu1 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        own = time.process_time() - own0
        load_end = load()
    finally:
        # the acquisition first (it publishes what it still holds), listening
        # meanwhile; then what consumes its topics
        stopper = threading.Thread(target=bench.stop)
        stopper.start()
        while stopper.is_alive():
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 2.0
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        status = stop(extra)
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown()
        lease.release()

    share = {name: 100.0 * (cpu1[name] - cpu0[name]) / wall for name in pids}
    sampler = share.get("encoder_node: sampler", 0.0)
    counted = {n: s for n, s in share.items() if n != "encoder_node: sampler"}
    print(f"  measured over {wall:.1f} s ({load_end}); CPU in % of one core:")
    for name in sorted(share):
        note = "  (its own core on the Pi: not counted)" if name == "encoder_node: sampler" else ""
        print(f"    {name:34s} {share[name]:6.1f}{note}")
    total = sum(counted.values())
    print(f"    {'total but the sampler':34s} {total:6.1f}   (target <= {args.budget:g})")
    print(f"    {'sampler':34s} {sampler:6.1f}")
    print(
        f"    {'this process (stand-in, listener)':34s} {100.0 * own / wall:6.1f}  (not on the Pi)"
    )
    lifted = [(arrival, f) for arrival, f in arrivals if isinstance(f.get("t_lift_off_s"), float)]
    print(f"  legdrop/drop: {len(arrivals)} contacts, {len(lifted)} with a lift-off")
    if lifted:
        wall_ms = np.array([1e3 * (a - f["t_lift_off_s"]) for a, f in lifted])
        stream_ms = np.array(
            [1e3 * (f["stream_time_at_publish_s"] - f["t_lift_off_s"]) for _, f in lifted
             if isinstance(f.get("stream_time_at_publish_s"), float)]
        )  # fmt: skip
        print(
            f"    latency after lift-off, wall time: median {np.median(wall_ms):.1f} ms,"
            f" max {wall_ms.max():.1f} ms"
        )
        if len(stream_ms):
            print(
                f"    latency after lift-off, stream time: median {np.median(stream_ms):.1f} ms,"
                f" max {stream_ms.max():.1f} ms"
            )
    recorder = status.get("legdrop-record")
    print(
        f"  legdrop-record exit status {recorder}"
        + (" (every message in the bag, no index gap)" if recorder == 0 else
           f": see {work / 'legdrop-record.log'}")
    )  # fmt: skip
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setup", default="hydraulic_1214H")
    parser.add_argument("--mode", choices=("free", "slow"), default="free")
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--rt-priority", type=int, default=50, help="the sampler's SCHED_FIFO")
    parser.add_argument("--spin-s", type=float, default=50e-6, help="the sampler's busy-wait")
    parser.add_argument("--settle-s", type=float, default=8.0, help="start-up, not measured")
    parser.add_argument("--budget", type=float, default=60.0, help="target, % of one core")
    parser.add_argument("--keep", type=Path, help="keep the logs and the bag in this folder")
    args = parser.parse_args()
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
        return run(args, args.keep)
    with tempfile.TemporaryDirectory(prefix="legdrop-budget-") as tmp:
        return run(args, Path(tmp))


if __name__ == "__main__":
    sys.exit(main())
