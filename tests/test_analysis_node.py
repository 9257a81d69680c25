"""analysis_node as its own process over DDS, fed from a bag: the same figures
as legdrop-analyze on that bag, replay loops, run-time parameters."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, sample
from bag_tools import write_bag
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from written_digits import uncertainty_half_step

from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_QOS,
    CONDITION_TOPIC,
    CONTACT_QOS,
    CONTACT_TOPIC,
    DIAGNOSTICS_TOPIC,
    DROP_TOPIC,
    ENCODER,
    FORCE,
    RESULT_QOS,
    WORK_LOOP,
    WORK_LOOP_TOPIC,
    Condition,
    rclpy_qos,
)

BIN = Path(sys.executable).parent
CONDITION = Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14)
ENERGIES = ("e_effective_j", "e_loading_j", "e_return_j")


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=2, bounces=1)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(11))
    return write_bag(tmp_path_factory.mktemp("node") / "bag", encoder, force, condition=CONDITION)


class Player:
    """Publishes a bag's messages (and /clock from their log times) like a replay."""

    def __init__(self, node, path: Path) -> None:
        from rosbags.highlevel import AnyReader

        self.node = node
        self.pubs = {
            "encoder": node.create_publisher(
                Float64MultiArray, ENCODER.topic, rclpy_qos(BATCH_QOS)
            ),
            "force": node.create_publisher(Float64MultiArray, FORCE.topic, rclpy_qos(BATCH_QOS)),
            "condition": node.create_publisher(String, CONDITION_TOPIC, rclpy_qos(CONDITION_QOS)),
        }
        self.clock = node.create_publisher(Clock, "/clock", 10)
        self.messages = []
        with AnyReader([path]) as reader:
            for conn, stamp, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic.endswith("encoder/samples"):
                    self.messages.append(
                        (stamp, "encoder", ENCODER.to_rclpy(ENCODER.from_msg(msg)))
                    )
                elif conn.topic.endswith("force/samples"):
                    self.messages.append((stamp, "force", FORCE.to_rclpy(FORCE.from_msg(msg))))
                else:
                    self.messages.append((stamp, "condition", String(data=msg.data)))

    def play(self, executor, real_time: bool = False) -> None:
        start = time.monotonic()
        for k, (stamp, role, msg) in enumerate(self.messages):
            if real_time:  # at the pace of the recording, reading all the while
                due = start + (stamp - self.messages[0][0]) * 1e-9
                while time.monotonic() < due:
                    executor.spin_once(timeout_sec=max(0.0, min(0.005, due - time.monotonic())))
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)
            self.clock.publish(clock)
            self.pubs[role].publish(msg)
            if k % 4 == 0 and not real_time:
                executor.spin_once(timeout_sec=0.0)
                time.sleep(0.002)


def contact_rows(messages: list[JointState]) -> np.ndarray:
    """(stamp, compression, force) of legdrop/contact messages."""
    return np.array(
        [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[0], m.effort[0])
         for m in messages]
    ).reshape(-1, 3)  # fmt: skip


def offline(path: Path) -> list[dict]:
    done = subprocess.run(
        [str(BIN / "legdrop-analyze"), str(path), "--json"],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)["drops"]


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


#: Half the step each figure is written to in a legdrop/drop message
#: (docs/analysis.md, "Digits"): 1 uJ, 0.1 um, 1 mN, 1 us, 0.01 mm/s, 1e-4 BW.
ROUNDING = {"_j": 0.5e-6, "_m": 0.5e-7, "_n": 0.5e-3, "_s": 0.5e-6, "_mps": 0.5e-5, "_bw": 0.5e-4}


def rounding(key: str, figures: dict | None = None) -> float:
    """Half the step a figure is written to: the second digit of its
    uncertainty where it has one, else its kind's resolution."""
    if figures and (step := uncertainty_half_step(key, figures)):
        return step + 1e-12
    return next(v for unit, v in ROUNDING.items() if key.endswith(unit)) + 1e-12


def test_live_node_gives_the_offline_figures_and_survives_a_looped_replay(make_node, launch, bag):
    from rclpy.executors import SingleThreadedExecutor

    expected = offline(bag)
    assert len(expected) == 4
    node = launch(
        "analysis_node", "--ros-args", "-p", "use_sim_time:=true", "-p", "idle_exit_s:=2.0"
    )
    feeder = make_node("legdrop_bag_player")
    player = Player(feeder, bag)
    drops, loops, diagnostics, contact = [], [], [], []
    feeder.create_subscription(DiagnosticArray, DROP_TOPIC, drops.append, rclpy_qos(RESULT_QOS))
    feeder.create_subscription(
        Float64MultiArray,
        WORK_LOOP_TOPIC,
        lambda m: loops.append(WORK_LOOP.from_msg(m)),
        rclpy_qos(RESULT_QOS),
    )
    feeder.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, diagnostics.append, 10)
    feeder.create_subscription(JointState, CONTACT_TOPIC, contact.append, rclpy_qos(CONTACT_QOS))
    executor = SingleThreadedExecutor(context=feeder.context)
    executor.add_node(feeder)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (
            player.pubs["encoder"].get_subscription_count()
            and player.pubs["force"].get_subscription_count()
            and feeder.count_publishers(DROP_TOPIC)
        ):
            executor.spin_once(timeout_sec=0.05)
        # The publishers see the node's subscriptions; give the node the time
        # to see the publishers too (discovery runs both ways), or the first
        # reliable samples can go to a reader that does not know the writer.
        settle = time.monotonic() + 2.0
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        player.play(executor)
        player.play(executor)  # the replay loops: stamps jump back
        deadline = time.monotonic() + 30
        # (each work loop follows its drop message: wait for the loops too,
        # and for a health report from after the reset)

        def reset_reported() -> bool:
            return any(values_of(d.status[0]).get("resets") == "1" for d in diagnostics)

        while time.monotonic() < deadline and (
            len(drops) < 8 or len(loops) < 8 or not reset_reported()
        ):
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(feeder)
        executor.shutdown()
    assert node.wait(timeout=30) == 0, node.output()
    assert len(drops) == 8, node.output()
    assert "analysis reset" in node.output() and "jumped back" in node.output()
    for k, array in enumerate(drops):
        want = expected[k % 4]
        (status,) = array.status
        got = values_of(status)
        stamp = array.header.stamp.sec + array.header.stamp.nanosec * 1e-9
        assert abs(stamp - want["t_touch_down_s"]) < 1e-6
        assert status.hardware_id == "hydraulic"
        assert int(got["bounce"]) == want["bounce"]
        assert int(got["index"]) == k // 2 + 1
        assert status.name == ("legdrop bounce" if k % 2 else "legdrop drop")
        for key in (
            *ENERGIES,
            "t_touch_down_s",
            "max_compression_m",
            "peak_force_n",
            "contact_time_s",
            "touch_down_speed_mps",
            "peak_force_bw",
        ):
            assert abs(float(got[key]) - want[key]) <= rounding(key, want), (k, key)
        assert got["lifted_off"] == "1" and got["mode"] == "free"
        # the summary: E_eff with its uncertainty, then c_max
        e_text, u_text = status.message.split(" mJ, c_max")[0].removeprefix("E_eff ").split(" +- ")
        assert float(u_text) == pytest.approx(want["e_effective_uncertainty_j"] * 1e3, rel=0.05)
        assert float(e_text) == pytest.approx(want["e_effective_j"] * 1e3, abs=float(u_text) / 10)
    assert len(loops) == 8 and all(loop.shape[1] == 2 for loop in loops)
    # the live work loop (played ten times faster than real time to a feeder
    # that reads one message per spin: completeness is checked at real time
    # below): rows of the contacts only, none deeper than the drop's
    assert {tuple(m.name) for m in contact} == {("leg",)}
    rows = contact_rows(contact)
    spans = [(float(values_of(a.status[0])["t_touch_down_s"]),
              float(values_of(a.status[0])["t_lift_off_s"]),
              float(values_of(a.status[0])["max_compression_m"])) for a in drops]  # fmt: skip
    assert len(rows) > 20
    for t, c, _ in rows:
        (c_max,) = [cm for td, lo, cm in spans if td - 2e-4 <= t <= lo][:1]
        assert c <= c_max + 0.2e-3
    assert reset_reported()
    # the node's latency: drops published within 100 ms of stream time after lift-off
    for array in drops:
        got = values_of(array.status[0])
        assert float(got["stream_time_at_publish_s"]) - float(got["t_lift_off_s"]) < 0.1


def test_the_contact_stream_carries_every_force_sample_of_each_contact(make_node, launch, bag):
    """legdrop/contact at real time: a row per force sample from touch-down to
    the last sample before lift-off."""
    from rclpy.executors import SingleThreadedExecutor

    node = launch(
        "analysis_node", "--ros-args", "-p", "use_sim_time:=true", "-p", "force_alignment:=none"
    )
    feeder = make_node("legdrop_contact_listener")
    player = Player(feeder, bag)
    arrivals = []  # (topic, message) in arrival order
    feeder.create_subscription(
        JointState, CONTACT_TOPIC, lambda m: arrivals.append(("contact", m)),
        rclpy_qos(CONTACT_QOS),
    )  # fmt: skip
    feeder.create_subscription(
        DiagnosticArray, DROP_TOPIC, lambda m: arrivals.append(("drop", m)),
        rclpy_qos(RESULT_QOS),
    )  # fmt: skip
    executor = SingleThreadedExecutor(context=feeder.context)
    executor.add_node(feeder)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (
            player.pubs["force"].get_subscription_count() and feeder.count_publishers(DROP_TOPIC)
        ):
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 2.0
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        player.play(executor, real_time=True)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and sum(t == "drop" for t, _ in arrivals) < 4:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(feeder)
        executor.shutdown()
    drops = [m for t, m in arrivals if t == "drop"]
    assert len(drops) == 4, node.output()
    forces = np.concatenate([FORCE.from_msg(m) for _, role, m in player.messages
                             if role == "force"])  # fmt: skip
    rows = contact_rows([m for t, m in arrivals if t == "contact"])
    for array in drops:
        got = values_of(array.status[0])
        td, lo = float(got["t_touch_down_s"]), float(got["t_lift_off_s"])
        mine = rows[(rows[:, 0] >= td - 2e-4) & (rows[:, 0] <= lo)]
        # the force samples of the contact (force_alignment none: same stamps)
        inside = forces[(forces[:, 1] > mine[0, 0]) & (forces[:, 1] < lo)]
        assert mine[0, 1] == 0.0  # touch-down first
        np.testing.assert_allclose(mine[1:, 0], inside[: len(mine) - 1, 1], rtol=0, atol=2e-9)
        assert len(inside) - 2 <= len(mine) - 1 <= len(inside)
        assert mine[:, 1].max() == pytest.approx(float(got["max_compression_m"]), abs=0.2e-3)


def test_parameters_change_at_run_time_and_bad_values_are_refused(make_node, spin, launch):
    node = launch("analysis_node")
    probe = make_node("legdrop_param_probe")
    client = AsyncParameterClient(probe, "analysis_node")
    assert client.wait_for_services(timeout_sec=20.0), node.output()

    def set_parameter(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        assert spin([probe], future.done, 10.0)
        return future.result().results[0]

    assert set_parameter("force_span_samples", 5).successful
    assert set_parameter("filter_preset", "study").successful
    result = set_parameter("encoder_span_samples", 0)
    assert not result.successful and "encoder span" in result.reason
    result = set_parameter("filter_preset", "matlab")
    assert not result.successful and "unknown filter preset" in result.reason
    result = set_parameter("mode", "fast")
    assert not result.successful and "mode" in result.reason
    assert spin(
        [probe], lambda: "parameters changed: filter_preset='study'" in node.output(), 10.0
    ), node.output()


def test_bad_parameter_at_start_is_one_line_and_exit_2(launch):
    node = launch("analysis_node", "--ros-args", "-p", "mass_kg:=-1.0")
    assert node.wait(timeout=30) == 2
    output = node.output()
    assert "analysis_node: parameter mass_kg must be > 0" in output
    assert "Traceback" not in output


def test_force_alignment_from_the_command_line(make_node, spin, launch):
    # ROS reads a parameter's text as YAML, where "off" is false: the mode
    # that leaves the stamps alone is "none", and "off" gets a one-line reason.
    node = launch(
        "analysis_node", "--ros-args", "-p", "force_alignment:=none",
        "-p", "force_lag_s:=-0.0003",
    )  # fmt: skip
    probe = make_node("legdrop_alignment_probe")
    client = AsyncParameterClient(probe, "analysis_node")
    assert client.wait_for_services(timeout_sec=20.0), node.output()
    future = client.get_parameters(["force_alignment", "force_lag_s"])
    assert spin([probe], future.done, 10.0)
    mode, lag = future.result().values
    assert (mode.string_value, lag.double_value) == ("none", -0.0003)
    off = launch("analysis_node", "--ros-args", "-p", "force_alignment:=off")
    assert off.wait(timeout=30) == 2
    assert "parameter force_alignment must be a string, got False (ROS reads off" in off.output()
    assert "Traceback" not in off.output()
