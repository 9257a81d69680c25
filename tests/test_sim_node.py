"""sim_node over DDS, as its own process: what a second node receives is the model's."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_QOS,
    CONDITION_TOPIC,
    DASHBOARD_QOS,
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_TOPIC,
    ENCODER,
    ENCODER_JOINT_STATE_TOPIC,
    FORCE,
    FORCE_WRENCH_TOPIC,
    SLIDER_JOINT,
    parse_condition,
    rclpy_qos,
)
from legdrop_sim.campaign import simulate_campaign
from legdrop_sim.config import config_from_parameters, load_parameter_file

SIM_YAML = Path(__file__).resolve().parents[1] / "config" / "sim.yaml"


class Receiver:
    """Everything sim_node publishes, with the wall time each batch arrived."""

    def __init__(self, node, clock: bool = False, dashboards: bool = True) -> None:
        self.tables = {ENCODER.name: [], FORCE.name: []}
        self.arrivals: list[float] = []
        self.joint: list[JointState] = []
        self.wrench: list[WrenchStamped] = []
        self.conditions: list[str] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.clock: list[float] = []
        for stream in (ENCODER, FORCE):
            node.create_subscription(
                Float64MultiArray,
                stream.topic,
                lambda msg, s=stream: self._batch(s, msg),
                rclpy_qos(BATCH_QOS),
            )
        if dashboards:
            dash = rclpy_qos(DASHBOARD_QOS)
            node.create_subscription(JointState, ENCODER_JOINT_STATE_TOPIC, self.joint.append, dash)
            node.create_subscription(WrenchStamped, FORCE_WRENCH_TOPIC, self.wrench.append, dash)
        node.create_subscription(
            String, CONDITION_TOPIC, lambda m: self.conditions.append(m.data),
            rclpy_qos(CONDITION_QOS),
        )  # fmt: skip
        node.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self.diagnostics.append, rclpy_qos(DIAGNOSTICS_QOS)
        )
        if clock:
            node.create_subscription(
                Clock, "/clock",
                lambda m: self.clock.append(m.clock.sec + m.clock.nanosec * 1e-9),
                QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
            )  # fmt: skip

    def _batch(self, stream, msg) -> None:
        self.tables[stream.name].append(stream.from_msg(msg))
        if stream is ENCODER:
            self.arrivals.append(time.monotonic())

    def count(self, name: str) -> int:
        return sum(len(t) for t in self.tables[name])

    def table(self, name: str) -> np.ndarray:
        return np.concatenate(self.tables[name])


def model_of(**campaign) -> object:
    params = load_parameter_file(SIM_YAML)
    return simulate_campaign(
        campaign["setup"], "free", campaign["trials"], 0.14, seed=campaign["seed"],
        config=config_from_parameters(params | {"pause_s": campaign["pause_s"]}),
        orifice=campaign.get("orifice"),
    )  # fmt: skip


def test_a_second_node_receives_ten_seconds_of_the_models_streams(make_node, spin, launch):
    campaign = {"setup": "hydraulic_1214H", "orifice": "a", "trials": 2, "seed": 3, "pause_s": 1.5}
    model = model_of(**campaign)
    assert model.duration_s >= 10.0
    receiver = make_node("legdrop_sim_receiver")
    got = Receiver(receiver)
    node = launch(
        "sim_node", "--ros-args", "--params-file", str(SIM_YAML),
        "-p", f"setup:={campaign['setup']}", "-p", f"trials:={campaign['trials']}",
        "-p", f"seed:={campaign['seed']}", "-p", f"pause_s:={campaign['pause_s']}",
        "-p", f"orifice:={campaign['orifice']}", "-p", "wait_for_subscribers:=1",
    )  # fmt: skip
    n_enc, n_frc = 80000, 10000  # ten seconds
    assert spin(
        [receiver], lambda: got.count("encoder") >= n_enc and got.count("force") >= n_frc, 60.0
    ), node.output()

    for stream, n in ((ENCODER, n_enc), (FORCE, n_frc)):
        table = got.table(stream.name)[:n]
        np.testing.assert_array_equal(table[:, 0], np.arange(n))  # no gap, no repeat
        stamps = table[:, 1]
        rate = (n - 1) / (stamps[-1] - stamps[0])
        assert rate == pytest.approx(stream.rate_hz, rel=1e-7)  # float64 stamps: 0.24 us
        # the values are the model's, bit for bit
        want = model.encoder if stream is ENCODER else model.force
        np.testing.assert_array_equal(table[:, 2], want[:n, 2])
        np.testing.assert_array_equal(table[:, 3], want[:n, 3])
        assert abs(stamps[0] - time.time()) < 60.0  # node clock stamps, not campaign seconds
    t0 = got.table("encoder")[0, 1]
    assert got.table("force")[0, 1] == t0  # both streams on one clock reading
    # real time: ten seconds of data take ten seconds to come
    assert got.arrivals[n_enc // 80 - 1] - got.arrivals[0] > 9.0

    condition = parse_condition(got.conditions[0])
    assert (condition.setup, condition.orifice) == ("hydraulic_1214H", "a")
    assert json.loads(got.conditions[0])["drop"] == "free"
    assert len(got.joint) >= 900 and len(got.wrench) >= 900
    assert got.joint[0].name == [SLIDER_JOINT]
    assert got.wrench[0].header.frame_id == "force_plate"
    assert got.diagnostics and got.diagnostics[0].status[0].hardware_id == "hydraulic_1214H"
    node.stop()


def test_faster_than_real_time_publishes_clock_and_every_sample(make_node, spin, launch):
    campaign = {"setup": "overdamped", "trials": 1, "seed": 8, "pause_s": 0.5}
    model = model_of(**campaign)
    receiver = make_node("legdrop_sim_fast_receiver")
    # batches and /clock only: a Python subscriber must keep up with the speed-up
    got = Receiver(receiver, clock=True, dashboards=False)
    node = launch(
        "sim_node", "--ros-args", "--params-file", str(SIM_YAML),
        "-p", f"setup:={campaign['setup']}", "-p", f"trials:={campaign['trials']}",
        "-p", f"seed:={campaign['seed']}", "-p", f"pause_s:={campaign['pause_s']}",
        "-p", "wait_for_subscribers:=1", "-p", "speed:=2.5",
    )  # fmt: skip
    n_enc, n_frc = len(model.encoder), len(model.force)
    assert spin(
        [receiver], lambda: got.count("encoder") >= n_enc and got.count("force") >= n_frc, 60.0
    ), (got.count("encoder"), n_enc, got.count("force"), n_frc, _gaps(got), node.output())
    assert node.wait(timeout=30) == 0, node.output()
    enc = got.table("encoder")
    np.testing.assert_array_equal(enc[:, 0], np.arange(n_enc))
    np.testing.assert_array_equal(enc[:, 2], model.encoder[:, 2])
    np.testing.assert_array_equal(got.table("force")[:, 2], model.force[:, 2])
    # faster than real time
    span = got.arrivals[-1] - got.arrivals[0]
    assert span < model.duration_s / 1.5
    # /clock carries the simulated time: it never goes back and keeps up with the stamps
    assert spin([receiver], lambda: got.clock and got.clock[-1] >= enc[-1, 1], 5.0)
    clock = np.array(got.clock)
    assert np.all(np.diff(clock) >= 0)
    t0 = enc[0, 1]
    assert clock[-1] == pytest.approx(t0 + model.duration_s, abs=1e-6)
    assert "no lift-off" in node.output()


def _gaps(got: Receiver) -> list[tuple[int, int]]:
    """(first missing index, how many) of the encoder stream, for failure messages."""
    index = got.table("encoder")[:, 0] if got.tables["encoder"] else np.empty(0)
    jumps = np.flatnonzero(np.diff(index) != 1)
    return [(int(index[j] + 1), int(index[j + 1] - index[j] - 1)) for j in jumps][:5]


def test_bad_parameter_stops_the_node_with_one_line(launch):
    node = launch("sim_node", "--ros-args", "-p", "setup:=hydraulic_9999")
    assert node.wait(timeout=30) == 2
    out = node.output()
    assert "sim_node: unknown setup 'hydraulic_9999'" in out
    assert "Traceback" not in out
    node = launch("sim_node", "--ros-args", "-p", "setup:=hydraulic_1214H", "-p", "orifice:=z")
    assert node.wait(timeout=30) == 2
    assert "hydraulic_1214H has orifices a, b, c, got 'z'" in node.output()
    node = launch("sim_node", "--ros-args", "-p", "joint_friction_nm:=-1.0")
    assert node.wait(timeout=30) == 2
    assert "joint_friction_nm must be >= 0" in node.output()
