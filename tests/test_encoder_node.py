"""encoder_node with the emulated chip: over DDS as its own process, and in process."""

from __future__ import annotations

import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from legdrop_daq import as5311
from legdrop_daq.as5311_emulator import SineMotion
from legdrop_daq.contract import (
    BATCH_QOS,
    DASHBOARD_QOS,
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_TOPIC,
    ENCODER,
    ENCODER_JOINT_STATE_TOPIC,
    FLAGS,
    INDEX,
    STAMP,
    VALUE,
    rclpy_qos,
)
from legdrop_daq.encoder_node import EncoderNode

ROOT = Path(__file__).resolve().parents[1]
LSB = as5311.METRES_PER_COUNT


class Listener:
    def __init__(self, node) -> None:
        self.tables: list[np.ndarray] = []
        self.joint_states: list[JointState] = []
        self.diagnostics: list[DiagnosticArray] = []
        node.create_subscription(
            Float64MultiArray, ENCODER.topic,
            lambda m: self.tables.append(ENCODER.from_msg(m)), rclpy_qos(BATCH_QOS),
        )  # fmt: skip
        node.create_subscription(
            JointState, ENCODER_JOINT_STATE_TOPIC, self.joint_states.append,
            rclpy_qos(DASHBOARD_QOS),
        )  # fmt: skip
        node.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self.diagnostics.append,
            rclpy_qos(DIAGNOSTICS_QOS),
        )  # fmt: skip

    def count(self) -> int:
        return sum(len(t) for t in self.tables)

    def table(self) -> np.ndarray:
        return np.concatenate(self.tables)


def test_encoder_node_process_delivers_8_khz_without_gaps_equal_to_the_motion(
    make_node, spin, launch
):
    motion = SineMotion(amplitude_m=0.006, frequency_hz=0.04, offset_m=0.0)  # <= 1.5 mm/s
    receiver = make_node("legdrop_encoder_receiver")
    listener = Listener(receiver)
    node = launch(
        "encoder_node", "--ros-args", "-p", "backend:=emulated", "-p", "wait_for_subscribers:=1",
        "-p", f"emulated_amplitude_m:={motion.amplitude_m}",
        "-p", f"emulated_frequency_hz:={motion.frequency_hz}",
    )  # fmt: skip
    # 10 s of stamps after the first sample that arrived
    assert spin(
        [receiver],
        lambda: (
            listener.count() > 1000
            and listener.tables[-1][-1, STAMP] - listener.tables[0][0, STAMP] > 10.2
        ),
        60.0,
    ), node.output()
    node.process.send_signal(signal.SIGINT)
    assert spin([receiver], lambda: node.process.poll() is not None, 20.0), node.output()
    spin([receiver], lambda: False, 1.0)  # the last batch
    assert node.process.returncode == 0, node.output()

    table = listener.table()
    n = len(table)
    index = table[:, INDEX].astype(np.int64)
    assert index[0] == 0, "the first batch did not arrive"
    gaps = np.flatnonzero(np.diff(index) != 1)
    assert not len(gaps), (
        f"index gaps or repeats after {index[gaps[:5]].tolist()}: {node.output()[-3000:]}"
    )
    published = re.search(r"published (\d+) samples", node.output())
    assert published and int(published.group(1)) == n, node.output()

    stamps = table[:, STAMP]
    # Rate over 10 s, between the first and the last on-time sample of the
    # window: an on-time stamp is within half a period of its deadline, while
    # a LATE one at an end (a 10 ms stall at start-up under load) would move
    # an end-to-end figure by its lateness / 10 s (seen: 8008.6 Hz).
    window = np.flatnonzero((stamps < stamps[0] + 10.0) & (table[:, FLAGS] == 0))
    first, last = window[0], window[-1]
    assert stamps[last] - stamps[first] > 9.9
    rate = (index[last] - index[first]) / (stamps[last] - stamps[first])
    assert rate == pytest.approx(8000.0, rel=1e-3)

    # a good chip: no flag but the host's: LATE (a busy machine stalls the
    # sampler), and after a stall long enough to put the wrap count in doubt
    # the doubt flag, on a read that is LATE too
    flags = table[:, FLAGS].astype(np.int64)
    late, doubt = int(as5311.EncoderFlag.LATE), int(as5311.JUMP_FLAG)
    assert np.all(flags & ~(late | doubt) == 0)
    assert np.all((flags & doubt == 0) | (flags & late != 0))
    # Positions: the motion at the sample's stamp, up to a whole number of pole pairs
    # (the unwrapped origin is the pole pair the magnet was in at start-up).
    expected = np.array([motion(t) for t in stamps])
    offset = table[:, VALUE] - expected
    pole_pairs = np.round(np.median(offset) / as5311.POLE_PAIR_M)
    error = offset - pole_pairs * as5311.POLE_PAIR_M
    # Every good sample; a LATE one may have been read long after its stamp
    # (the sampler was preempted during the read on this shared machine).
    # How many are late depends on the machine's load, not on this code: at
    # normal priority under the whole suite's load it was 35 to 65 % here.
    good = table[:, FLAGS] == 0
    assert good.sum() > 1000, f"only {good.sum()} of {n} samples on time"
    ten_s = np.searchsorted(stamps, stamps[0] + 10.0)
    end_to_end = (ten_s - 1) / (stamps[ten_s - 1] - stamps[0])
    worst = np.abs(error[good]).max()
    assert worst <= LSB, f"max error {worst / LSB:.2f} counts"
    assert np.abs(error).max() < as5311.POLE_PAIR_M / 4  # late ones: no pole-pair slip
    print(
        f"encoder_node over DDS: {n} samples, rate from stamps over 10 s {rate:.3f} Hz"
        f" (first to last sample of the window: {end_to_end:.3f} Hz),"
        f" late {100 * (1 - good.mean()):.1f} %, worst on-time error {worst / LSB:.2f} counts"
    )
    travel = np.ptp(expected)
    assert travel > as5311.POLE_PAIR_M  # the test crossed pole pairs

    # batches of 10 ms (the node wakes every 20 ms and publishes two)
    sizes = np.array([len(t) for t in listener.tables])
    assert abs(np.median(sizes) - 80) <= 2, np.bincount(sizes)
    assert listener.joint_states, "no joint_state"
    js = listener.joint_states[-1]
    assert js.name == ["slider"] and np.isfinite(js.position[0]) and len(js.velocity) == 1
    # the joint state at its 100 Hz on the samples' stamps, two a wake too
    js_stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in listener.joint_states]
    js_rate = (len(js_stamps) - 1) / (js_stamps[-1] - js_stamps[0])
    assert 85.0 <= js_rate <= 101.0, js_rate
    statuses = [s for d in listener.diagnostics for s in d.status if s.name.startswith("encoder")]
    assert statuses, "no diagnostics"
    values = {kv.key: kv.value for kv in statuses[-1].values}
    assert float(values["rate_hz"]) == pytest.approx(8000.0, rel=0.01)
    assert values["magnet"] == "OK" and values["magnitude"] == "2000"


def bench_parameters() -> dict:
    data = yaml.safe_load((ROOT / "config" / "bench.yaml").read_text())
    return data["/**/encoder_node"]["ros__parameters"]


def test_zero_service_makes_the_current_position_zero_and_bench_file_names_match(make_node, spin):
    params = bench_parameters()
    # The bench's file, with the emulated chip and without real-time priority here.
    params.update(backend="emulated", rt_priority=0, cpu=-1)
    node = make_node(
        EncoderNode,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
    )
    for key in bench_parameters():
        assert node.has_parameter(key), f"bench.yaml encoder_node.{key} is no parameter"
    client_node = make_node("legdrop_zero_client")
    listener = Listener(client_node)
    client = client_node.create_client(Trigger, "encoder_node/zero")
    assert spin([node, client_node], lambda: listener.count() > 800, 20.0)
    before = listener.table()[-1, VALUE]
    future = client.call_async(Trigger.Request())
    assert spin([node, client_node], future.done, 10.0)
    assert future.result().success, future.result().message
    zero = node.get_parameter("zero_offset_m").value
    assert zero == pytest.approx(before, abs=0.0005)  # the motion moves slowly
    first_after = node.pipeline.next_index  # batches before it may still be on the way
    assert spin([node, client_node], lambda: listener.table()[-1, INDEX] > first_after + 800, 10.0)
    table = listener.table()
    after = table[table[:, INDEX] >= first_after]
    assert abs(after[:, VALUE]).max() < 0.0002  # near 0 now, at 1.5 mm/s at most


def test_a_parameter_change_of_direction_is_checked():
    # the callback alone, without a running sampler
    node = EncoderNode.__new__(EncoderNode)

    class Pipeline:
        zero_offset_m = 0.0
        direction = 1

    node.pipeline = Pipeline()
    result = EncoderNode._check_parameters(node, [Parameter("direction", value=2)])
    assert not result.successful and "1 or -1" in result.reason
    result = EncoderNode._check_parameters(node, [Parameter("direction", value=-1)])
    assert result.successful and node.pipeline.direction == -1


@pytest.mark.parametrize(
    ("args", "device"),
    [
        (["-p", "backend:=spidev", "-p", "bus:=9"], "/dev/spidev9.0"),
        (
            [
                "-p",
                "backend:=gpio",
                "-p",
                "gpio_chip:=/dev/gpiochip9",
                "-p",
                "csn_line:=8",
                "-p",
                "clk_line:=11",
                "-p",
                "do_line:=9",
            ],
            "/dev/gpiochip9",
        ),
    ],
)
def test_missing_hardware_is_one_line_and_exit_status_2(launch, args, device):
    node = launch("encoder_node", "--ros-args", *args)
    assert node.wait(timeout=60) == 2
    lines = [line for line in node.output().splitlines() if line.strip()]
    assert len(lines) == 1, node.output()
    assert lines[0].startswith("encoder_node: ") and device in lines[0]
    assert "Traceback" not in node.output()


def test_sampling_keeps_running_while_the_node_is_slow(make_node, spin):
    # The executor stalls for 0.3 s; the sampler, in its own process, does not.
    node = make_node(EncoderNode, parameter_overrides=[Parameter("backend", value="emulated")])
    client_node = make_node("legdrop_stall_listener")
    listener = Listener(client_node)
    assert spin([node, client_node], lambda: listener.count() > 400, 20.0)
    time.sleep(0.3)
    start = listener.count()
    assert spin([node, client_node], lambda: listener.count() > start + 4000, 20.0)
    table = listener.table()
    index = table[:, INDEX].astype(np.int64)
    assert np.all(np.diff(index) == 1)
    steps = np.diff(table[:, STAMP])
    assert steps.max() < 0.05  # no 0.3 s hole in the stamps: read on time, published late
