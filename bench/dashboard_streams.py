#!/usr/bin/env python3
"""What the users' streams cost: the peak-keeping wrench and the live contact.

1. legdrop/force/wrench's PeakKeeper (legdrop_daq.force.peaks) on a 1 kHz
   force in 10-sample batches, at 100 Hz and at 1000 Hz, against the old
   dashboard's "take the newest sample" in the same run: CPU per second of
   stream.
2. legdrop/contact's LiveContact (legdrop_analysis.live_contact) on a
   simulated campaign (hydraulic_1214H free drops from 14 cm, each bouncing
   until it rests), fed batch by batch: the analyser alone against the
   analyser with the live contact, same run, best of three.
3. The messages: building and publishing a JointState (legdrop/contact) and a
   WrenchStamped (legdrop/force/wrench) with rclpy, a subscriber in another
   process: microseconds per message, and what the rates cost (the contact
   at 1 kHz while the leg is on the plate; the wrench at 100 and 1000 Hz).
4. With ``--live-s S``: the analysis_node process at real time
   (bench/analyze_bag.py's replay) with contact_stream true and false, in
   the same run: its CPU share.

    .venv/bin/python bench/dashboard_streams.py [--drops 10] [--live-s 20]

Note the machine's load average (printed): the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from legdrop_analysis.live_contact import LiveContact  # noqa: E402
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser  # noqa: E402
from legdrop_daq.contract import ENCODER, FORCE  # noqa: E402
from legdrop_daq.force.peaks import PeakKeeper  # noqa: E402


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def batches(table: np.ndarray, n: int) -> list[np.ndarray]:
    return [table[i : i + n] for i in range(0, len(table), n)]


def bench_peaks(seconds: float = 60.0) -> None:
    rng = np.random.default_rng(1)
    n = int(seconds * 1000)
    force = np.zeros((n, 4))
    force[:, 0] = np.arange(n)
    force[:, 1] = 1000.0 + np.arange(n) * 1e-3 + rng.normal(0, 20e-6, n)
    force[:, 2] = rng.normal(0, 0.05, n)
    parts = batches(force, 10)

    def newest() -> float:
        t0 = time.perf_counter()
        out = [(float(b[-1, 1]), float(b[-1, 2])) for b in parts]
        assert len(out) == len(parts)
        return time.perf_counter() - t0

    def keeper(rate: float) -> float:
        k = PeakKeeper(rate)
        t0 = time.perf_counter()
        for b in parts:
            k.add(b)
        return time.perf_counter() - t0

    base = min(newest() for _ in range(3))
    print(f"1. wrench decimation, {seconds:.0f} s of a 1 kHz force in 10-sample batches")
    print(f"   ({load()}):")
    print(f"   newest sample (the old dashboard): {1e6 * base / seconds:7.1f} us per second")
    for rate in (100.0, 1000.0):
        t = min(keeper(rate) for _ in range(3))
        print(
            f"   PeakKeeper at {rate:6.0f} Hz:       {1e6 * t / seconds:7.1f} us per second"
            f" ({100 * t / seconds:.3f} % of a core; {t / base:.0f} x the newest sample)"
        )


def campaign_tables(drops: int) -> tuple[np.ndarray, np.ndarray, float]:
    from legdrop_sim.campaign import simulate_campaign

    run = simulate_campaign("hydraulic_1214H", "free", trials=drops, height_m=0.14, seed=1)
    return run.encoder_table(1.7e9), run.force_table(1.7e9), run.duration_s


def bench_live_contact(drops: int) -> None:
    encoder, force, duration = campaign_tables(drops)
    enc, frc = batches(encoder, 80), batches(force, 10)
    order = sorted([(b[-1, 1], 0, i) for i, b in enumerate(enc)]
                   + [(b[-1, 1], 1, i) for i, b in enumerate(frc)])  # fmt: skip

    def run(with_live: bool) -> tuple[float, int, int]:
        analyser, live = DropAnalyser(AnalysisSettings()), LiveContact()
        rows = contacts = 0
        t0 = time.perf_counter()
        for _, which, i in order:
            got = analyser.add_encoder(enc[i]) if which == 0 else analyser.add_force(frc[i])
            contacts += len(got)
            if with_live:
                r = live.update(analyser)
                rows += 0 if r is None else len(r)
        contacts += len(analyser.finish())
        return time.perf_counter() - t0, rows, contacts

    alone = min(run(False)[0] for _ in range(3))
    timed = [run(True) for _ in range(3)]
    with_live = min(t for t, _, _ in timed)
    _, rows, contacts = timed[0]
    extra = with_live - alone
    print(
        f"2. live contact, {drops} simulated drops ({contacts} contacts, {duration:.0f} s of data,"
        f" {rows} rows; {load()}):"
    )
    print(f"   analyser alone:          {alone:.3f} s ({duration / alone:.0f} x real time)")
    print(
        f"   analyser + live contact: {with_live:.3f} s: the live contact adds"
        f" {100 * extra / alone:.1f} %, {1e6 * extra / max(rows, 1):.1f} us per row,"
        f" {100 * extra / duration:.2f} % of a core at real time"
    )


_SUBSCRIBER = """
import sys, rclpy
from sensor_msgs.msg import JointState
from geometry_msgs.msg import WrenchStamped
from legdrop_daq.contract import CONTACT_QOS, DASHBOARD_QOS, rclpy_qos
rclpy.init()
node = rclpy.create_node("bench_stream_listener")
count = [0]
def seen(msg):
    count[0] += 1
node.create_subscription(JointState, "bench/contact", seen, rclpy_qos(CONTACT_QOS))
node.create_subscription(WrenchStamped, "bench/wrench", seen, rclpy_qos(DASHBOARD_QOS))
print("ready", flush=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def bench_messages(n: int = 5000) -> None:
    from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

    with reserve_domain_id() as lease, tempfile.TemporaryDirectory() as logs:
        os.environ.update(sandbox_env(lease.domain_id, logs))
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        from legdrop_daq.contract import CONTACT_QOS, DASHBOARD_QOS, rclpy_qos

        listener = subprocess.Popen(
            [sys.executable, "-c", _SUBSCRIBER], stdout=subprocess.PIPE, text=True,
            env=dict(os.environ),
        )  # fmt: skip
        try:
            assert listener.stdout is not None and listener.stdout.readline().strip() == "ready"
            rclpy.init()
            node = rclpy.create_node("bench_stream_publisher")
            contact = node.create_publisher(JointState, "bench/contact", rclpy_qos(CONTACT_QOS))
            wrench = node.create_publisher(WrenchStamped, "bench/wrench", rclpy_qos(DASHBOARD_QOS))
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not (
                contact.get_subscription_count() and wrench.get_subscription_count()
            ):
                time.sleep(0.05)
            time.sleep(1.0)

            def joint_states() -> float:
                # as the node does: one message refilled (a new one costs 15 us more)
                msg = JointState(name=["leg"], position=[0.0], velocity=[0.0], effort=[0.0])
                t0 = time.perf_counter()
                for k in range(n):
                    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k
                    msg.position[0], msg.velocity[0], msg.effort[0] = 1e-3 * k, 0.1, 20.0
                    contact.publish(msg)
                    if k % 10 == 9:
                        time.sleep(0.002)  # bursts of one batch, as the node sends them
                return time.perf_counter() - t0 - 0.002 * (n // 10)

            def wrenches() -> float:
                t0 = time.perf_counter()
                for k in range(n):
                    msg = WrenchStamped()
                    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k
                    msg.header.frame_id = "force_plate"
                    msg.wrench.force.z = 20.0
                    wrench.publish(msg)
                    if k % 10 == 9:
                        time.sleep(0.002)
                return time.perf_counter() - t0 - 0.002 * (n // 10)

            per_joint = min(joint_states() for _ in range(3)) / n
            per_wrench = min(wrenches() for _ in range(3)) / n
            node.destroy_node()
            rclpy.try_shutdown()
        finally:
            listener.terminate()
            listener.wait(timeout=10)
    print(f"3. messages, built and published with rclpy to a subscriber process ({load()}):")
    print(
        f"   legdrop/contact JointState: {1e6 * per_joint:.1f} us each: at 1 kHz while the leg"
        f" is on the plate {100 * per_joint * 1000:.1f} % of a core"
    )
    print(
        f"   legdrop/force/wrench WrenchStamped: {1e6 * per_wrench:.1f} us each: at 100 Hz"
        f" {100 * per_wrench * 100:.2f} % of a core, at 1000 Hz {100 * per_wrench * 1000:.1f} %"
    )


def bench_node(live_s: float, drops: int) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    sys.path.insert(0, str(ROOT / "tests"))
    from analyze_bag import build_bag, live

    with tempfile.TemporaryDirectory(prefix="legdrop-bench-") as tmp:
        path, _, _ = build_bag(Path(tmp), drops, "sim")
        print(f"4. analysis_node at real time, {live_s:.0f} s of the bag, contact_stream on, off:")
        on = live(path, live_s, "none", ("-p", "contact_stream:=true"))
        off = live(path, live_s, "none", ("-p", "contact_stream:=false"))
    print(
        f"   contact_stream true {on['cpu_share']:.1f} %, false {off['cpu_share']:.1f} % of a"
        f" core: the stream costs {on['cpu_share'] - off['cpu_share']:.1f} points"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=10, help="simulated drops for part 2 and 4")
    parser.add_argument("--live-s", type=float, default=0.0, help="part 4: seconds of replay")
    args = parser.parse_args()
    assert FORCE.rate_hz == 1000.0 and ENCODER.rate_hz == 8000.0
    bench_peaks()
    bench_live_contact(args.drops)
    bench_messages()
    if args.live_s > 0:
        bench_node(args.live_s, args.drops)
    return 0


if __name__ == "__main__":
    sys.exit(main())
