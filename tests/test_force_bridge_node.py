"""force_bridge_node as a process, on a real pseudo-terminal with the Arduino stand-in."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from legdrop_daq.arduino_standin import ArduinoStandIn
from legdrop_daq.contract import (
    BATCH_QOS,
    DASHBOARD_QOS,
    DIAGNOSTICS_QOS,
    FLAGS,
    FORCE,
    FORCE_WRENCH_TOPIC,
    INDEX,
    STAMP,
    VALUE,
    ForceFlag,
    rclpy_qos,
)
from legdrop_daq.force_bridge_node import ForceBridgeNode
from legdrop_daq.force_channel import ForceCalibration

ROOT = Path(__file__).resolve().parents[1]

CAL = ForceCalibration(newtons_per_volt=80.0)  # 0.39 N per count
CAL_ARGS = ["-p", f"newtons_per_volt:={CAL.newtons_per_volt}"]


def drop_force(t: float) -> float:
    """A force in newtons over device time: impacts every 0.4 s, with rails."""
    phase = t % 0.4
    return -5.0 + 450.0 * math.exp(-(((phase - 0.1) / 0.03) ** 2))


class Listener:
    """Subscribes to what the bridge publishes."""

    def __init__(self, node) -> None:
        self.tables: list[np.ndarray] = []
        self.wrenches: list[WrenchStamped] = []
        self.diagnostics: list[tuple[float, DiagnosticStatus]] = []
        node.create_subscription(
            Float64MultiArray,
            FORCE.topic,
            lambda m: self.tables.append(FORCE.from_msg(m)),
            rclpy_qos(BATCH_QOS),
        )
        node.create_subscription(
            WrenchStamped, FORCE_WRENCH_TOPIC, self.wrenches.append, rclpy_qos(DASHBOARD_QOS)
        )
        node.create_subscription(
            DiagnosticArray, "/diagnostics", self._on_diagnostics, rclpy_qos(DIAGNOSTICS_QOS)
        )

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith("force_bridge_node"):
                self.diagnostics.append((time.monotonic(), status))

    def table(self) -> np.ndarray:
        return np.concatenate(self.tables) if self.tables else np.empty((0, 4))

    def count(self) -> int:
        return sum(len(t) for t in self.tables)


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


@pytest.fixture
def standin(tmp_path):
    device = ArduinoStandIn(
        drop_force,
        calibration=CAL,
        link=tmp_path / "ttyFORCE",
        crystal_ppm=120.0,
        micros_start_us=2**32 - 1_500_000,  # micros() wraps 1.5 s in
        seed=5,
    )
    yield device
    device.stop()


def start_bridge(launch, spin, listener_node, standin, *args: str):
    """The bridge node on the stand-in's port, and the stand-in once the
    listener is connected (so that it sees the first sample)."""
    bridge = launch("force_bridge_node", "--ros-args", "-p", f"port:={standin.port}",
                    "-p", "retry_period_s:=0.2", *CAL_ARGS, *args)  # fmt: skip
    found = spin([listener_node], lambda: listener_node.count_publishers(FORCE.topic) > 0, 15.0)
    assert found, bridge.output()
    spin_for(spin, listener_node, 0.5)
    standin.start()
    assert spin([listener_node], lambda: standin.boots > 0, 10.0), bridge.output()
    return bridge


def spin_for(spin, node, seconds: float) -> None:
    spin([node], lambda: False, seconds)


def sent_rows(standin: ArduinoStandIn, boot: int) -> np.ndarray:
    truth = standin.truth()  # boot, seq, host_s, t_us, counts, sent
    return truth[(truth[:, 0] == boot) & (truth[:, 5] == 1)]


def test_every_frame_arrives_in_order_in_newtons(make_node, spin, launch, standin):
    listener_node = make_node("force_listener")
    listener = Listener(listener_node)
    start_bridge(launch, spin, listener_node, standin)
    spin_for(spin, listener_node, 3.0)
    standin.mute()  # the end of the stream
    spin_for(spin, listener_node, 0.3)
    standin.unplug()  # the port closes: the bridge delivers the last frame too
    sent = sent_rows(standin, boot=1)
    last = sent[-1, 1]
    assert spin([listener_node], lambda: listener.table()[-1, INDEX] >= last, 5.0)
    table = listener.table()
    FORCE.check(table)

    # Every frame the device sent, in order: the index is its seq.
    assert table[:, INDEX].astype(int).tolist() == sent[:, 1].astype(int).tolist()
    assert len(table) > 2500  # and the stream passed micros()'s wrap
    assert sent[0, 3] < 2**32 < sent[-1, 3]
    # In newtons, as the calibration says of the counts sent.
    counts = sent[:, 4]
    assert table[:, VALUE] == pytest.approx(CAL.to_newtons(counts))
    saturated = CAL.at_rail(counts)
    assert saturated.any()
    assert np.array_equal(table[:, FLAGS].astype(int) & ForceFlag.SATURATED != 0, saturated)
    assert not np.any(table[:, FLAGS].astype(int) & ForceFlag.SAMPLES_LOST)
    # Stamps on the node's clock: the host time each sample was taken (the
    # stand-in's 120 ppm crystal and its burst writes), once settled.
    error = table[:, STAMP] - sent[:, 2]
    assert np.percentile(np.abs(error[2000:]), 99) < 2e-3
    assert np.all(np.diff(table[:, STAMP]) > 0)

    # batches of 10 ms of samples (the node wakes every 20 ms and publishes two)
    sizes = np.array([len(t) for t in listener.tables])
    assert abs(np.median(sizes) - 10) <= 3, np.bincount(sizes)

    # The dashboard topic at about 100 Hz, and /diagnostics.
    assert 150 < len(listener.wrenches) < 450
    assert_peaks_kept(listener.wrenches, table, rate_hz=100.0)
    assert listener.diagnostics
    _, status = listener.diagnostics[-1]
    assert values(status)["crc_errors"] == "0"
    assert status.level != DiagnosticStatus.ERROR


def test_at_the_force_rate_the_wrench_carries_every_sample(make_node, spin, launch, standin):
    listener_node = make_node("force_listener")
    listener = Listener(listener_node)
    start_bridge(launch, spin, listener_node, standin, "-p", "dashboard_rate_hz:=1000.0")
    spin_for(spin, listener_node, 2.0)
    standin.mute()
    spin_for(spin, listener_node, 0.5)

    def stamp(m: WrenchStamped) -> float:
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

    # (the listener reads one message a callback: let it catch up with the wrenches)
    last = listener.table()[-1, STAMP]
    spin([listener_node], lambda: stamp(listener.wrenches[-1]) >= last - 1e-6, 20.0)
    table = listener.table()
    w = np.array([(stamp(m), m.wrench.force.z) for m in listener.wrenches])
    assert len(table) > 1500
    assert len(w) == len(table)
    assert np.allclose(w[:, 0], table[:, STAMP], rtol=0, atol=2e-9)
    assert np.array_equal(w[:, 1], table[:, VALUE])


def assert_peaks_kept(wrenches: list[WrenchStamped], table: np.ndarray, rate_hz: float) -> None:
    """Each wrench is one of the samples, and each window of 1 / rate_hz s of
    the samples that the wrenches cover has its largest magnitude among them."""
    w = np.array(
        [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.wrench.force.z) for m in wrenches]
    )
    row = np.searchsorted(table[:, STAMP], w[:, 0] - 1e-9)
    assert np.allclose(table[row, STAMP], w[:, 0], rtol=0, atol=2e-9)
    assert np.array_equal(table[row, VALUE], w[:, 1])
    windows = np.floor(table[:, STAMP] * rate_hz)
    sent = set(np.floor(w[:, 0] * rate_hz).tolist())
    covered = [k for k in np.unique(windows) if k in sent]
    assert len(covered) > 0.9 * len(wrenches)
    for k in covered:
        f = table[windows == k, VALUE]
        ours = w[np.floor(w[:, 0] * rate_hz) == k, 1]
        assert np.max(np.abs(f)) == np.max(np.abs(ours)), k


def test_the_port_closed_and_reopened_under_the_node_recovers(make_node, spin, launch, standin):
    listener_node = make_node("force_listener")
    listener = Listener(listener_node)
    bridge = start_bridge(launch, spin, listener_node, standin)
    spin_for(spin, listener_node, 1.5)
    standin.unplug()
    unplugged = time.monotonic()
    spin_for(spin, listener_node, 2.5)
    before = listener.count()
    standin.replug()  # the node opens it again: the device restarts, as an Uno does
    assert spin([listener_node], lambda: listener.count() > before + 1000, 10.0), bridge.output()
    standin.unplug()
    spin_for(spin, listener_node, 0.5)

    table = listener.table()
    FORCE.check(table)
    index = table[:, INDEX].astype(int)
    jumps = np.flatnonzero(np.diff(index) != 1)
    assert len(jumps) == 1, "one gap, at the outage"
    after = jumps[0] + 1
    assert int(table[after, FLAGS]) & ForceFlag.SAMPLES_LOST
    # What the device sent before and after, in newtons; but for the frames
    # still in flight when the cable was pulled (the bytes the node had not
    # read yet: a few ms of them, more when the machine is busy).
    first, second = sent_rows(standin, 1), sent_rows(standin, 2)
    n_after = len(table) - after
    assert 0 <= len(first) - after <= 50 and 0 <= len(second) - n_after <= 50
    assert table[:after, VALUE] == pytest.approx(CAL.to_newtons(first[:after, 4]))
    assert table[after:, VALUE] == pytest.approx(CAL.to_newtons(second[:n_after, 4]))
    # The index jump says how long the device was away (2.5 s unplugged,
    # until the node's next try to open the port).
    outage_s = table[after, STAMP] - table[after - 1, STAMP]
    assert 2.4 < outage_s < 4.0
    assert second[0, 2] - first[after - 1, 2] == pytest.approx(outage_s, abs=0.01)
    assert index[after] - index[after - 1] == pytest.approx(outage_s * 1000, abs=5)
    assert np.all(np.diff(table[:, STAMP]) > 0)

    errors = [s for t, s in listener.diagnostics if unplugged + 1.0 < t < unplugged + 2.4]
    assert errors and all(s.level == DiagnosticStatus.ERROR for s in errors)
    assert "lost" in errors[0].message or "lost" in values(errors[0])["link"]
    log = bridge.output()
    assert log.count("lost ") == 2 and "again after" in log, log


def test_tare_zeroes_the_force_from_the_next_samples(make_node, spin, launch, tmp_path):
    resting = 37.0  # N on the plate, as counts of the calibration
    with ArduinoStandIn(lambda t: resting, calibration=CAL, link=tmp_path / "tty0") as device:
        node = make_node("force_tare_client")
        listener = Listener(node)
        bridge = launch(
            "force_bridge_node", "--ros-args", "-p", f"port:={device.port}", *CAL_ARGS,
            "-p", "tare_samples:=100",
        )  # fmt: skip
        assert spin([node], lambda: listener.count() > 100, 15.0), bridge.output()
        assert listener.table()[-1, VALUE] == pytest.approx(resting, abs=CAL.newtons_per_count)
        client = node.create_client(Trigger, "/force_bridge_node/tare")
        assert spin([node], client.service_is_ready, 10.0)
        future = client.call_async(Trigger.Request())
        assert spin([node], future.done, 10.0), bridge.output()
        response = future.result()
        assert response.success, response.message
        counts = int(CAL.to_counts(resting))
        assert f"{counts * CAL.newtons_per_count:.6g}" in response.message
        # Samples taken after the tare read 0 N (those it averaged, and the
        # ones batched while it ran, still carry the old zero).
        seen = listener.count()
        assert spin([node], lambda: listener.count() > seen + 500, 5.0)
        assert listener.table()[-300:, VALUE] == pytest.approx(0.0, abs=1e-9)


def test_a_port_that_never_opens_says_so_once_and_keeps_trying(launch, tmp_path):
    missing = tmp_path / "ttyNONE"
    bridge = launch("force_bridge_node", "--ros-args", "-p", f"port:={missing}", *CAL_ARGS,
                    "-p", "retry_period_s:=0.2")  # fmt: skip
    time.sleep(3.0)
    assert bridge.process.poll() is None, "it must keep retrying"
    log = bridge.output()
    assert log.count("cannot open") == 1, log
    assert "no such port" in log


def test_a_port_that_never_opens_ends_the_node_with_open_timeout(launch, tmp_path):
    bridge = launch("force_bridge_node", "--ros-args", "-p", f"port:={tmp_path / 'none'}",
                    *CAL_ARGS, "-p", "open_timeout_s:=1.0")  # fmt: skip
    assert bridge.wait(timeout=20.0) == 1
    assert "did not open within open_timeout_s" in bridge.output()


def test_without_a_calibration_the_node_refuses_to_start_in_one_line(launch, tmp_path):
    bridge = launch("force_bridge_node", "--ros-args", "-p", f"port:={tmp_path / 'x'}")
    assert bridge.wait(timeout=20.0) == 2
    lines = [line for line in bridge.output().splitlines() if line.strip()]
    assert lines == [lines[0]] and "newtons_per_volt is not set" in lines[0]


def test_the_bench_file_sets_only_parameters_the_node_has(make_node, tmp_path):
    bench = yaml.safe_load((ROOT / "config" / "bench.yaml").read_text())
    params = bench["/**/force_bridge_node"]["ros__parameters"]
    assert "newtons_per_volt" not in params  # the user's own figure
    node = make_node(
        ForceBridgeNode,
        parameter_overrides=[
            Parameter("port", value=str(tmp_path / "none")),
            Parameter("newtons_per_volt", value=50.0),
        ],
    )
    try:
        declared = {name: node.get_parameter(name).value for name in params}
    finally:
        node.link.stop()
    # Every key is a parameter of the node, and its defaults are the file's, but
    # for the port and the bench's priorities (the defaults leave scheduling alone).
    assert declared.pop("port") == str(tmp_path / "none")
    assert (declared.pop("nice"), declared.pop("reader_rt_priority")) == (0, 0)
    mine = ("port", "nice", "reader_rt_priority")
    assert declared == {k: v for k, v in params.items() if k not in mine}


def test_calibration_changes_at_run_time_and_other_parameters_do_not(make_node, tmp_path):
    node = make_node(
        ForceBridgeNode,
        parameter_overrides=[
            Parameter("port", value=str(tmp_path / "none")),
            Parameter("newtons_per_volt", value=50.0),
        ],
    )
    try:
        ok, refused, bad = node.set_parameters(
            [
                Parameter("zero_n", value=1.5),
                Parameter("dashboard_rate_hz", value=50.0),
                Parameter("newtons_per_volt", value=0.0),
            ]
        )
    finally:
        node.link.stop()
    assert ok.successful
    assert node.bridge.calibration == ForceCalibration(newtons_per_volt=50.0, zero_n=1.5)
    assert not refused.successful and "read-only" in refused.reason
    assert not bad.successful and "newtons_per_volt must not be 0" in bad.reason
