#!/usr/bin/env python3
"""The live chain's CPU budget: every node and the recorder at the bench's rates.

Runs the emulated bench (``legdrop-emulated-bench``: encoder_node with its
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
total, which the budget wants within --budget % of one core here. The
emulated bench's own process is the Arduino stand-in: printed, not
counted; this process only listens.

    .venv/bin/python bench/live_chain.py [--setup hydraulic_1214H] [--trials 6]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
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
    names = [Path(c.decode()).name for c in cmdline if c]
    if len(names) > 1 and names[0].startswith("python"):
        return names[1]  # a console script run by its interpreter
    return names[0] if names else "?"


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


def descendants(pid: int) -> dict[str, int]:
    """The processes below ``pid`` by name (a node's child as "node: child")."""
    out: dict[str, int] = {}
    for child in children(pid):
        name = process_name(child)
        out[name] = child
        for grandchild in children(child):
            out[f"{name}: {process_name(grandchild)}"] = grandchild
    return out


def run(args: argparse.Namespace, work: Path) -> int:
    """Start everything, measure over the campaign, stop, print (see the module docstring).

    Long because it is one measurement, written in the order it happens.
    """
    from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

    lease = reserve_domain_id()
    os.environ.update(sandbox_env(lease.domain_id, work))
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from legdrop_analysis.drop_messages import figures_of
    from legdrop_daq.bag.record import message_class
    from legdrop_daq.contract import DROP_TOPIC, RESULT_QOS, rclpy_qos, topic_spec

    bin_dir = Path(sys.executable).parent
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

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)

    consumers: dict[str, subprocess.Popen[bytes]] = {}
    bench = None
    truth = work / "truth.json"
    try:
        consumers["analysis_node"] = start("analysis_node", [], work, bin_dir)
        consumers["stream_monitor_node"] = start("stream_monitor_node", [], work, bin_dir)
        consumers["legdrop-record"] = start("legdrop-record", [str(work / "bag")], work, bin_dir)
        # The emulated bench in a process of its own: its Arduino stand-in
        # (a thread that writes 1000 frames a second) is not in this one's way.
        log = open(work / "legdrop-emulated-bench.log", "wb")  # noqa: SIM115 - closed below
        bench = subprocess.Popen(
            [sys.executable, __file__, "--bench-child", str(work), "--setup", args.setup,
             "--mode", args.mode, "--trials", str(args.trials), "--seed", str(args.seed),
             "--rt-priority", str(args.rt_priority), "--lead-s", str(args.lead_s)],
            stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ),
        )  # fmt: skip
        log.close()
        while not truth.exists() and bench.poll() is None:
            spin_for(0.1)
        spin_for(0.5)
        drops = json.loads(truth.read_text())
        campaign_start = min(d["t_start_s"] for d in drops)
        campaign_end = max(d["t_end_s"] for d in drops)
        print(
            f"live chain: {args.trials} {args.mode} drops of {args.setup},"
            f" {campaign_end - campaign_start:.1f} s of campaign, starting"
            f" {campaign_start - time.time():.1f} s from now ({load()})",
            flush=True,
        )
        spin_for(max(0.0, campaign_start + args.settle_s - time.time()))
        pids = {name: p.pid for name, p in consumers.items()}
        pids["legdrop-emulated-bench"] = bench.pid
        pids.update(descendants(bench.pid))
        pids = {n: p for n, p in pids.items() if "resource tracker" not in n}
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        wall0 = time.monotonic()
        while time.time() < campaign_end:
            failed = next(
                (n for n, p in {**consumers, "bench": bench}.items() if p.poll() is not None), None
            )
            if failed:
                print(f"  {failed} exited early: see {work}")
                return 1
            executor.spin_once(timeout_sec=0.05)
        wall = time.monotonic() - wall0
        cpu1 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        load_end = load()
        while bench.poll() is None:  # the bench stops its nodes and prints its drops
            spin_for(0.1)
        spin_for(2.0)  # the last results
    finally:
        status = stop(consumers | ({"bench": bench} if bench is not None else {}))
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown()
        lease.release()

    share = {name: 100.0 * (cpu1[name] - cpu0[name]) / wall for name in pids}
    bench_process = share.pop("legdrop-emulated-bench", math.nan)
    sampler = share.pop("encoder_node: sampler", math.nan)
    print(f"  measured over {wall:.1f} s of the campaign ({load_end}); CPU in % of one core:")
    for name in sorted(share):
        print(f"    {name:34s} {share[name]:6.1f}")
    total = sum(share.values())
    print(f"    {'total but the sampler':34s} {total:6.1f}   (target <= {args.budget:g})")
    print(f"    {'the sampler':34s} {sampler:6.1f}   (its own core on the Pi: not counted)")
    print(f"    {'the Arduino stand-in':34s} {bench_process:6.1f}   (not on the Pi)")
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


def bench_child(args: argparse.Namespace) -> int:
    """The emulated bench, run in its own process: nodes, Arduino stand-in, truth file."""
    from legdrop_sim.emulated_bench import EmulatedBench, EmulatedBenchConfig

    work = Path(args.bench_child)
    config = EmulatedBenchConfig(
        setup=args.setup, mode=args.mode, trials=args.trials, seed=args.seed,
        encoder_rt_priority=args.rt_priority, lead_s=args.lead_s,
    )  # fmt: skip
    with EmulatedBench(config, workdir=work, log_dir=work) as bench:
        (work / "truth.json").write_text(json.dumps([d.to_dict() for d in bench.truth]))
        bench.wait()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setup", default="hydraulic_1214H")
    parser.add_argument("--mode", choices=("free", "slow"), default="free")
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--rt-priority", type=int, default=50, help="the sampler's SCHED_FIFO")
    parser.add_argument("--settle-s", type=float, default=2.0, help="of the campaign, not measured")
    parser.add_argument("--budget", type=float, default=60.0, help="target, %% of one core")
    parser.add_argument(
        "--lead-s", type=float, default=15.0, help="nodes started this long before the campaign"
    )
    parser.add_argument("--keep", type=Path, help="keep the logs and the bag in this folder")
    parser.add_argument("--bench-child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.bench_child:
        return bench_child(args)
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
        return run(args, args.keep)
    with tempfile.TemporaryDirectory(prefix="legdrop-budget-") as tmp:
        return run(args, Path(tmp))


if __name__ == "__main__":
    sys.exit(main())
