#!/usr/bin/env python3
"""Encoder sampling at 8 kHz: the sampler's own cost and its deadlines against a bare loop.

In one run, in a private ROS 2 session:

1. The sampler's own cost: the sampler process (no node) for --cost-s
   seconds each, in alternating rounds, with the null transfer (backend
   ``null``: a chip at rest that costs nothing) and with the emulated chip,
   without busy-wait (spin_s 0, so its CPU time is its work and its sleeps)
   and at --spin-s; beside them a bare loop that only sleeps to each
   deadline and reads the clock. The sampler's overhead per sample is its
   CPU per sample with the null transfer minus the bare loop's (the cost
   of sleeping to 8000 deadlines a second, which is the machine's); the
   emulated chip's cost is the difference between the two transfers.
2. Lateness against the machine's own limit, at normal priority and at
   --rt-priority: --rounds rounds, each a bare busy-wait loop (its own
   process, same priority, CPU and timer slack as the sampler, spinning on
   the deadlines t0 + k T and doing nothing else) for --chunk-s seconds,
   then encoder_node (sampler process + node, emulated chip by default)
   publishing to a subscriber in this process for as long. It prints both
   late fractions (late = read more than half a period after its deadline;
   a deadline without a sample counts as late too), their ratio, the
   jitter against the deadlines (p50, p99, max) and the CPU per sample.
3. The naive way, for --naive-duration seconds: an rclpy timer of period
   1/8000 s in the executor whose callback reads the same emulated chip and
   publishes a batch every 80 reads.
4. The GPIO bit-banging backend against a line request that costs nothing
   (the emulated chip's pins): the rate this code allows, and the line
   operations per read that a real libgpiod request multiplies.

The first second of every run is start-up and not counted. On a shared
machine note the load average it prints: the rounds alternate so that both
contenders see the same load.

Run: .venv/bin/python bench/encoder_rate.py [--rounds 4 --chunk-s 5] [--rt-priority 50]
On the Pi: add --backend spidev (and --rt-priority 80 --cpu 3 --spin-s 1 for
an isolated core; see docs/bench-and-pi.md).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from array import array

import numpy as np

RATE_HZ = 8000.0


def load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


class Tally:
    """Late reads, deadlines, read lateness and CPU time summed over rounds."""

    def __init__(self) -> None:
        self.late = 0
        self.expected = 0
        self.lateness_us: list[np.ndarray] = []
        self.cpu: dict[str, float] = {}

    def add(self, late: int, expected: int, lateness_us: np.ndarray, cpu: dict) -> None:
        self.late += late
        self.expected += expected
        self.lateness_us.append(np.asarray(lateness_us, dtype=float))
        for key, value in cpu.items():
            self.cpu[key] = self.cpu.get(key, 0.0) + value

    @property
    def fraction(self) -> float:
        return self.late / max(1, self.expected)

    def print(self, name: str) -> None:
        lateness = np.concatenate(self.lateness_us) if self.lateness_us else np.empty(0)
        figures(name, self.late, self.expected, lateness, self.cpu)


def figures(name: str, late: int, expected: int, lateness_us: np.ndarray, cpu: dict) -> None:
    p50, p99, top = np.percentile(lateness_us, [50, 99, 100]) if len(lateness_us) else [np.nan] * 3
    print(f"{name}:")
    print(f"  samples {len(lateness_us)} of {expected} deadlines,"
          f" late {late} ({100.0 * late / max(1, expected):.3f} %)")  # fmt: skip
    print(f"  jitter (read time - deadline): p50 {p50:.1f} us, p99 {p99:.1f} us, max {top:.1f} us")
    per = ", ".join(f"{k} {v * 1e6 / max(1, len(lateness_us)):.2f} us" for k, v in cpu.items())
    print(f"  CPU per sample: {per}")


# --------------------------------------------------------------------------
# The bare loop: its own process, run as the sampler is (same real-time set-up)


def bare_loop(kind: str, seconds: float, spin_s: float, rt_priority: int, cpu: int) -> dict:
    """Read the clock on the deadlines t0 + k T and nothing else.

    ``spin``: busy-wait the whole period; ``sleep``: clock_nanosleep until
    ``spin_s`` before each deadline and busy-wait the rest, as the sampler
    waits. A loop behind its deadlines answers the missed ones at once, as
    the sampler does. Runs ``seconds`` plus one second of start-up, which is
    not counted.
    """
    import gc

    from legdrop_daq.encoder.sampler import SamplerConfig, absolute_sleeper, apply_realtime

    warnings = apply_realtime(SamplerConfig(rt_priority=rt_priority, cpu=cpu))
    sleep_until = absolute_sleeper()
    mono = time.monotonic_ns
    period = 1e9 / RATE_HZ
    spin_ns = int(spin_s * 1e9) if kind == "sleep" else 1 << 62
    skip = int(RATE_HZ)
    n = skip + int(seconds * RATE_HZ)
    lateness = array("q", bytes(8 * n))
    gc.collect()
    gc.disable()
    t0 = mono() + 2_000_000

    def run(k_from: int, k_to: int) -> None:
        for k in range(k_from, k_to):
            deadline = t0 + int(k * period)
            now = mono()
            if now < deadline:
                if now < deadline - spin_ns:
                    sleep_until(deadline - spin_ns)
                while mono() < deadline:
                    pass
            lateness[k] = mono() - deadline

    run(0, skip)
    cpu0 = time.process_time()
    run(skip, n)
    cpu_s = time.process_time() - cpu0
    gc.enable()
    counted = np.frombuffer(lateness, dtype=np.int64)[skip:] / 1e3
    return {
        "late": int(np.count_nonzero(counted > period / 2e3)),
        "expected": len(counted),
        "lateness_us": counted.tolist(),
        "cpu_s": cpu_s,
        "warnings": warnings,
    }


def run_bare(kind: str, seconds: float, spin_s: float, rt_priority: int, cpu: int) -> dict:
    """bare_loop in a fresh process of its own (this script, --bare-loop)."""
    out = subprocess.run(
        [sys.executable, __file__, "--bare-loop", kind, "--chunk-s", repr(seconds),
         "--spin-s", repr(spin_s), "--rt-priority", str(rt_priority), "--cpu", str(cpu)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for warning in result["warnings"]:
        print(f"  bare loop: {warning}")
    return result


# --------------------------------------------------------------------------
# 1. The sampler's own cost


def run_sampler_alone(backend: str, seconds: float, spin_s: float, rt_priority: int, cpu: int):
    """The sampler process alone (no node) for ``seconds`` after a second of start-up.

    Returns the counted part's figures, as :func:`bare_loop` does.
    """
    from legdrop_daq.encoder.backends import BackendConfig
    from legdrop_daq.encoder.sampler import Sampler, SamplerConfig

    sampler = Sampler(SamplerConfig(
        backend=BackendConfig(backend=backend), rate_hz=RATE_HZ, spin_s=spin_s,
        rt_priority=rt_priority, cpu=cpu,
    ))  # fmt: skip
    drained = []
    try:
        time.sleep(1.0)
        sampler.drain()
        cpu0 = sampler.cpu_seconds()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(0.01)
            drained.append(sampler.drain())
        cpu_s = sampler.cpu_seconds() - cpu0
    finally:
        sampler.close()
    slots = np.concatenate(drained)
    index = slots["index"].astype(np.int64)
    info = sampler.info
    expected = int(index[-1] - index[0] + 1) if len(index) else 0
    return {
        "late": int(np.count_nonzero(slots["flags"] & 64)) + expected - len(slots),
        "expected": expected,
        "samples": len(slots),
        "lateness_us": (slots["t_ns"] - (info.t0_ns + index * info.period_ns)) / 1e3,
        "cpu_s": cpu_s,
        "warnings": list(info.warnings),
    }


def run_cost(args) -> None:
    """Item 1: CPU per sample of the bare loop and of the sampler with each transfer."""
    transfers = ["null", "emulated"] + (
        [args.backend] if args.backend not in ("null", "emulated") else []
    )
    runs = [("bare loop (sleep to each deadline, read the clock)", None, 0.0)]
    for spin_s in (0.0, args.spin_s):
        runs += [
            (f"sampler, {b} transfer, spin_s {spin_s * 1e6:g} us", b, spin_s) for b in transfers
        ]
    cpu = {name: 0.0 for name, _, _ in runs}
    count = {name: 0 for name, _, _ in runs}
    late = {name: 0 for name, _, _ in runs}
    for _ in range(args.cost_rounds):
        for name, backend, spin_s in runs:
            if backend is None:
                r = run_bare("sleep", args.cost_s, 0.0, 0, args.cpu)
                cpu[name] += r["cpu_s"]
                count[name] += r["expected"]
                late[name] += r["late"]
            else:
                r = run_sampler_alone(backend, args.cost_s, spin_s, 0, args.cpu)
                cpu[name] += r["cpu_s"]
                count[name] += r["samples"]
                late[name] += r["late"]
    per = {name: 1e6 * cpu[name] / max(1, count[name]) for name in cpu}
    print(f"1. the sampler's own cost at 8 kHz, normal priority, cpu {args.cpu},"
          f" {args.cost_rounds} rounds of {args.cost_s:g} s each ({load()}):")  # fmt: skip
    for name, _, _ in runs:
        print(f"  {name:52s} CPU {per[name]:6.2f} us per sample"
              f" ({100 * late[name] / max(1, count[name]):.1f} % late)")  # fmt: skip
    bare = per[runs[0][0]]
    null = per[runs[1][0]]
    print(f"  the sampler's overhead per sample (null transfer - bare loop, spin_s 0):"
          f" {null - bare:.2f} us (target <= 10 us)")  # fmt: skip
    for name, backend, _ in runs[2 : 1 + len(transfers)]:
        print(f"  the {backend} transfer's cost per read ({backend} - null, spin_s 0):"
              f" {per[name] - null:.2f} us")  # fmt: skip


def run_sampler(args, make_subscriber, seconds: float, rt_priority: int, tally: Tally) -> str:
    """encoder_node for one round: ``seconds`` after a second of start-up, into ``tally``."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from legdrop_daq.contract import STAMP
    from legdrop_daq.encoder_node import EncoderNode

    overrides = {
        "backend": args.backend, "spi_mode": args.spi_mode, "bus": args.bus,
        "device": args.device, "wait_for_subscribers": 1, "spin_s": args.spin_s,
        "rt_priority": rt_priority, "cpu": args.cpu,
    }  # fmt: skip
    node = EncoderNode(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    # Keep every slot the node drains from the sampler's ring (index, read
    # time, flags): the sampler's own figures, whatever DDS then delivers.
    drained: list[np.ndarray] = []
    process = node.pipeline.process

    def keep(slots, clock):
        drained.append(slots[["index", "t_ns", "flags"]].copy())
        return process(slots, clock)

    node.pipeline.process = keep
    sub_node, tables = make_subscriber("bench_encoder_listener")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(sub_node)

    def spin_for(s: float) -> None:
        end = time.monotonic() + s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)

    while not tables and node.sampler.alive():
        executor.spin_once(timeout_sec=0.1)
    spin_for(1.0)  # start-up, not counted
    first = len(drained)
    cpu0, sampler0 = time.process_time(), node.sampler.cpu_seconds()
    spin_for(seconds)
    cpu = {
        "sampler process": node.sampler.cpu_seconds() - sampler0,
        "node process + subscriber": time.process_time() - cpu0,
    }
    last = len(drained)
    node.finish()
    spin_for(1.0)
    slots = np.concatenate(drained)
    received = sum(len(t) for t in tables)
    if received != len(slots) or not np.all(np.diff(np.concatenate(tables)[:, STAMP]) > 0):
        print(f"  WARNING: the subscriber received {received} of {len(slots)} samples"
              " or their stamps do not rise")  # fmt: skip
    counted = np.concatenate(drained[first:last])
    index = counted["index"].astype(np.int64)
    info = node.sampler.info
    lateness_us = (counted["t_ns"] - (info.t0_ns + index * info.period_ns)) / 1e3
    late = int(np.count_nonzero(counted["flags"] & 64))
    expected = int(index[-1] - index[0] + 1)
    tally.add(late + expected - len(counted), expected, lateness_us, cpu)
    executor.remove_node(node)
    node.destroy_node()
    sub_node.destroy_node()
    return node.device


def run_lateness(args, make_subscriber, rt_priority: int) -> None:
    """Item 2: the bare busy-wait loop and the sampler, in alternating rounds."""
    bare, sleeping, alone, sampler = Tally(), Tally(), Tally(), Tally()
    device = ""
    for _ in range(args.rounds):
        r = run_bare("spin", args.chunk_s, 0.0, rt_priority, args.cpu)
        bare.add(r["late"], r["expected"], r["lateness_us"], {"bare loop": r["cpu_s"]})
        r = run_bare("sleep", args.chunk_s, args.spin_s, rt_priority, args.cpu)
        sleeping.add(r["late"], r["expected"], r["lateness_us"], {"bare loop": r["cpu_s"]})
        r = run_sampler_alone(args.backend, args.chunk_s, args.spin_s, rt_priority, args.cpu)
        alone.add(r["late"], r["expected"], r["lateness_us"], {"sampler": r["cpu_s"]})
        device = run_sampler(args, make_subscriber, args.chunk_s, rt_priority, sampler)
    print(f"2. lateness against the bare loop, rt_priority {rt_priority}, cpu {args.cpu},"
          f" {args.rounds} rounds of {args.chunk_s:g} s each ({load()}):")  # fmt: skip
    spin = f"spin_s {args.spin_s * 1e6:g} us"
    bare.print("  bare busy-wait loop")
    sleeping.print(f"  bare loop that waits as the sampler does ({spin})")
    alone.print(f"  sampler process alone ({device}, {spin})")
    sampler.print(f"  sampler in encoder_node, publishing to a subscriber ({device}, {spin})")

    def ratio(a: Tally, b: Tally) -> str:
        return f"{a.fraction / b.fraction:.2f}" if b.fraction else "inf"

    print(f"  late: sampler in the node {100 * sampler.fraction:.3f} %, alone"
          f" {100 * alone.fraction:.3f} %; bare busy-wait {100 * bare.fraction:.3f} %,"
          f" bare sleep-and-spin {100 * sleeping.fraction:.3f} %")  # fmt: skip
    print(f"  ratio to the bare busy-wait loop: node {ratio(sampler, bare)}, alone"
          f" {ratio(alone, bare)} (target <= 1.5); to the bare sleep-and-spin loop:"
          f" node {ratio(sampler, sleeping)}, alone {ratio(alone, sleeping)}")  # fmt: skip


def run_naive(args, make_subscriber) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from legdrop_daq.as5311_emulator import EmulatedChip, EmulatedSpi, SineMotion
    from legdrop_daq.contract import BATCH_QOS, ENCODER, rclpy_qos
    from legdrop_daq.encoder_sampler import SLOT_DTYPE
    from legdrop_daq.encoder_stream import ClockMap, EncoderPipeline

    period_ns = 1e9 / 8000.0
    node = Node("bench_naive_timer")
    clock = ClockMap()
    clock.update(node.get_clock().now().nanoseconds, time.monotonic_ns(), time.monotonic_ns())
    spi = EmulatedSpi(EmulatedChip(SineMotion()), 2)
    publisher = node.create_publisher(Float64MultiArray, ENCODER.topic, rclpy_qos(BATCH_QOS))
    t0 = time.monotonic_ns() + 50_000_000
    pipeline = EncoderPipeline(spi.frame_format(), t0_ns=t0, period_ns=period_ns)
    reads: list[tuple[int, int]] = []
    pending: list[tuple[int, int, int]] = []

    def tick() -> None:
        t = time.monotonic_ns()
        if t < t0:
            return
        frame = int.from_bytes(spi.read(), "big")
        k = int((t - t0) // period_ns)  # the deadline this read answers
        reads.append((k, t))
        pending.append((k, t, frame))
        if len(pending) >= 80:
            slots = np.zeros(len(pending), dtype=SLOT_DTYPE)
            slots["index"] = [p[0] for p in pending]
            slots["t_ns"] = [p[1] for p in pending]
            slots["frame"] = [p[2] for p in pending]
            publisher.publish(ENCODER.to_rclpy(pipeline.process(slots, clock)))
            pending.clear()

    node.create_timer(period_ns * 1e-9, tick)
    sub_node, _tables = make_subscriber("bench_naive_listener")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(sub_node)
    cpu0 = time.process_time()
    end = time.monotonic_ns() + int(args.naive_duration * 1e9) + 50_000_000
    while time.monotonic_ns() < end:
        executor.spin_once(timeout_sec=0.01)
    cpu = time.process_time() - cpu0
    k = np.array([r[0] for r in reads])
    t = np.array([r[1] for r in reads])
    expected = int((end - t0) // period_ns)
    lateness_us = (t - (t0 + k * period_ns)) / 1e3
    answered = len(np.unique(k))  # deadlines with a read
    late = (expected - answered) + int(np.count_nonzero(lateness_us > period_ns / 2e3))
    figures(
        f"naive timer callback in the ROS executor, {args.naive_duration:g} s",
        late, expected, lateness_us, {"process": cpu},
    )  # fmt: skip
    executor.remove_node(node)
    node.destroy_node()
    sub_node.destroy_node()


def run_real_bitbang(chip: str, lines: str, seconds: float = 2.0) -> None:
    from legdrop_daq import as5311
    from legdrop_daq.encoder_backends import BitBangTransfer

    csn, clk, do = (int(x) for x in lines.split(","))
    with BitBangTransfer(chip, csn_line=csn, clk_line=clk, do_line=do) as bb:
        fmt = bb.frame_format()
        n, bad = 0, 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            frame = int.from_bytes(bb.read(), "big")
            bad += not fmt.lead_ok(frame) or bool(as5311.decode(fmt.word(frame)).flags)
            n += 1
        rate = n / (time.perf_counter() - start)
    print(f"GPIO bit-banging on {chip} lines {lines}: {rate:.0f} reads/s, {bad} flagged of {n}")


def run_bitbang(seconds: float = 1.0) -> None:
    import gpiod
    from gpiod.line import Direction, Value

    from legdrop_daq import as5311
    from legdrop_daq.as5311_emulator import EmulatedChip
    from legdrop_daq.encoder_backends import BitBangTransfer

    chip = EmulatedChip(lambda t: 0.0123, clock=time.perf_counter)
    calls = [0]

    class Lines:
        def __init__(self, config) -> None:
            for line, s in config.items():
                if s.direction == Direction.OUTPUT:
                    self.set_value(line, s.output_value)

        def set_value(self, line, value) -> None:
            calls[0] += 1
            (chip.set_csn if line == 5 else chip.set_clk)(1 if value == Value.ACTIVE else 0)

        def get_value(self, line):
            calls[0] += 1
            return Value.ACTIVE if chip.do() else Value.INACTIVE

        def release(self) -> None:
            pass

    bb = BitBangTransfer("/dev/gpiochip0", csn_line=5, clk_line=6, do_line=13,
                         request_lines=lambda path, consumer, config: Lines(config))  # fmt: skip
    fmt = bb.frame_format()
    n = 0
    calls[0] = 0
    end = time.perf_counter() + seconds
    start = time.perf_counter()
    while time.perf_counter() < end:
        frame = int.from_bytes(bb.read(), "big")
        n += 1
    rate = n / (time.perf_counter() - start)
    assert as5311.decode(fmt.word(frame)).flags == 0 and chip.timing_violations == 0
    print("GPIO bit-banging (code path, line request that costs nothing):")
    print(f"  {rate:.0f} reads/s on this machine; {calls[0] / n:.0f} line operations per read")
    print("  with libgpiod each operation is one ioctl: reads/s on a board ="
          " 1 / (operations per read x time of one gpiod set_value/get_value there)")  # fmt: skip
    del gpiod


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4, help="lateness: alternating rounds")
    parser.add_argument("--chunk-s", type=float, default=5.0, help="lateness: seconds per round")
    parser.add_argument("--cost-s", type=float, default=4.0, help="cost: seconds per run")
    parser.add_argument("--cost-rounds", type=int, default=2, help="cost: alternating rounds")
    parser.add_argument("--naive-duration", type=float, default=5.0, help="0: skip")
    parser.add_argument("--spin-s", type=float, default=50e-6)
    parser.add_argument(
        "--rt-priority", type=int, default=50,
        help="lateness also at this SCHED_FIFO priority; 0: normal priority only",
    )  # fmt: skip
    parser.add_argument("--cpu", type=int, default=-1)
    parser.add_argument("--backend", default="emulated")
    parser.add_argument("--spi-mode", type=int, default=2)
    parser.add_argument("--bus", type=int, default=0)
    parser.add_argument("--device", type=int, default=0)
    parser.add_argument("--skip", default="", help="comma-separated parts to leave out: cost,late")
    parser.add_argument(
        "--gpio-chip", default="", help="also bit-bang a real chip, e.g. /dev/gpiochip0"
    )
    parser.add_argument("--gpio-lines", default="8,11,9", help="CSn,CLK,DO line numbers")
    parser.add_argument("--bare-loop", choices=["spin", "sleep"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.bare_loop:
        result = bare_loop(args.bare_loop, args.chunk_s, args.spin_s, args.rt_priority, args.cpu)
        print(json.dumps(result))
        return 0
    skip = set(args.skip.split(","))

    from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

    lease = reserve_domain_id()
    log_dir = tempfile.mkdtemp(prefix="legdrop-bench-roslog-")
    os.environ.update(sandbox_env(lease.domain_id, log_dir))
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from legdrop_daq.contract import BATCH_QOS, ENCODER, rclpy_qos

    def make_subscriber(name: str):
        node = Node(name)
        tables: list[np.ndarray] = []
        node.create_subscription(
            Float64MultiArray, ENCODER.topic, lambda m: tables.append(ENCODER.from_msg(m)),
            rclpy_qos(BATCH_QOS),
        )  # fmt: skip
        return node, tables

    print(f"start: {load()}, {os.cpu_count()} CPUs")
    if "cost" not in skip:
        run_cost(args)
    rclpy.init()
    try:
        if "late" not in skip:
            for priority in sorted({0, args.rt_priority}):
                run_lateness(args, make_subscriber, priority)
        if args.naive_duration > 0:
            run_naive(args, make_subscriber)
            print(f"  ({load()})")
    finally:
        rclpy.try_shutdown()
        lease.release()
    run_bitbang()
    if args.gpio_chip:
        run_real_bitbang(args.gpio_chip, args.gpio_lines)
    print(f"end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
