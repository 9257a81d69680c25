"""sim_node: the simulated bench, publishing what the hardware nodes publish.

    ros2 run legdrop_sim sim_node --ros-args --params-file config/sim.yaml \\
        -p setup:=hydraulic_1214H -p mode:=free -p trials:=10

A campaign of drops (:mod:`legdrop_sim.campaign`) set by the parameters
``setup``, ``orifice`` (the setup's orifice setting, '' = the one of the
paper's table), ``mode`` (free / slow), ``trials``, ``height_m``, ``mass_kg``,
``seed``, ``pause_s`` (the leg held still before each drop) and every
bench, sensor and setup figure of the sim_node section of config/sim.yaml
(:data:`legdrop_sim.config.PARAMETERS`). It publishes, as the encoder node,
the force bridge and the condition node would:

- legdrop/encoder/samples and legdrop/force/samples: 8 kHz and 1 kHz
  samples in 10 ms batches, stamped on the node clock (t0 + index / rate,
  t0 = the clock when the first drop starts);
- legdrop/encoder/joint_state and legdrop/force/wrench at
  ``dashboard_rate_hz`` (100; 0 = off);
- legdrop/condition (transient local) at start-up;
- /diagnostics once a second of simulated time.

Real time by default. ``speed`` > 1 runs that many times faster than real
time and publishes /clock (rosgraph_msgs/Clock) with the simulated time,
for consumers started with use_sim_time; ``start_time_s`` sets the stamp of
the campaign's start (default: the node clock at start), so that campaigns
run one after the other can continue one simulated clock. ``wait_for_subscribers`` holds the
first drop until that many subscribers listen to each batch topic. The
drops are simulated in a background thread while earlier ones are
published; the node exits 0 after the last batch (1 if the simulation
failed).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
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
    diagnostics_status_name,
    rclpy_qos,
)
from legdrop_daq.node_main import run_node
from legdrop_daq.params import declare_float, declare_int, warn_unknown_parameters
from legdrop_sim.campaign import CampaignBuilder, CampaignError, status_function
from legdrop_sim.config import NODE_DEFAULTS, PARAMETERS, config_from_parameters
from legdrop_sim.messages import rclpy_condition, rclpy_messages, rclpy_time
from legdrop_sim.publication import Batcher

_TICK_S = 0.005


class SimNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("sim_node", **kwargs)
        self._status_name = diagnostics_status_name(self.get_fully_qualified_name(), "simulator")
        values = self._declare_bench_parameters()
        dashboard_rate_hz = self._declare_node_parameters()
        warn_unknown_parameters(self)
        config = config_from_parameters(values)
        self.builder = CampaignBuilder(
            values["setup"],
            values["mode"],
            values["trials"],
            values["height_m"],
            mass_kg=values["mass_kg"],
            seed=values["seed"],
            config=config,
            orifice=values["orifice"] or None,
        )
        self.config = config
        self._dashboard_rate_hz = dashboard_rate_hz
        batch_qos = rclpy_qos(BATCH_QOS)
        dash_qos = rclpy_qos(DASHBOARD_QOS)
        self._outputs = {
            ENCODER.topic: self.create_publisher(Float64MultiArray, ENCODER.topic, batch_qos),
            FORCE.topic: self.create_publisher(Float64MultiArray, FORCE.topic, batch_qos),
            ENCODER_JOINT_STATE_TOPIC: self.create_publisher(
                JointState, ENCODER_JOINT_STATE_TOPIC, dash_qos
            ),
            FORCE_WRENCH_TOPIC: self.create_publisher(WrenchStamped, FORCE_WRENCH_TOPIC, dash_qos),
            DIAGNOSTICS_TOPIC: self.create_publisher(
                DiagnosticArray, DIAGNOSTICS_TOPIC, rclpy_qos(DIAGNOSTICS_QOS)
            ),
        }
        self._condition = self.create_publisher(String, CONDITION_TOPIC, rclpy_qos(CONDITION_QOS))
        self._clock_out = None
        if self.speed != 1.0:
            self._clock_out = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
            )
        self._condition.publish(rclpy_condition(self.builder.condition.to_json()))
        self.get_logger().info(f"condition: {self.builder.condition.to_json()}")

        self._chunks: deque[tuple[Any, Any]] = deque()
        self._lock = threading.Lock()
        self._error: str | None = None
        self._simulated_all = False
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._simulate, name="sim_node-campaign", daemon=True
        )
        self._thread.start()

        self._batcher: Batcher | None = None
        self._wall0 = 0.0
        self._published_until = 0.0
        self._frames: deque[Any] = deque()
        self._behind_warned = False
        self.status = 0
        self.finished = Future()
        self._burst = max(2, math.ceil(2.0 * self.speed * _TICK_S / config.batch_period_s))
        self.create_timer(_TICK_S, self._tick)

    def _declare_bench_parameters(self) -> dict[str, Any]:
        """The simulated bench's parameters (legdrop_sim.config.PARAMETERS)."""
        values: dict[str, Any] = {}
        for p in PARAMETERS:  # (all of them act at start only)
            if isinstance(p.default, (bool, str)):
                descriptor = ParameterDescriptor(description=p.description, read_only=True)
                values[p.name] = self.declare_parameter(p.name, p.default, descriptor).value
            elif isinstance(p.default, int):
                values[p.name] = declare_int(self, p.name, p.default, p.description, read_only=True)
            else:
                values[p.name] = declare_float(
                    self, p.name, p.default, p.description, read_only=True
                )
        return values

    def _declare_node_parameters(self) -> float:
        """The publication's parameters; returns the dashboard rate."""
        self.speed = declare_float(
            self, "speed", NODE_DEFAULTS["speed"], "1 = real time; > 1 faster, publishing /clock",
            positive=True, read_only=True,
        )  # fmt: skip
        self.start_time_s = declare_float(
            self, "start_time_s", NODE_DEFAULTS["start_time_s"],
            "stamp (s) of the campaign's start; 0 = the node clock when it starts. With"
            " speed > 1, chains campaigns on one simulated clock",
            minimum=0.0, read_only=True,
        )  # fmt: skip
        self.wait_for_subscribers = declare_int(
            self, "wait_for_subscribers", NODE_DEFAULTS["wait_for_subscribers"],
            "start once this many subscribers listen", minimum=0, read_only=True,
        )  # fmt: skip
        return declare_float(
            self, "dashboard_rate_hz", NODE_DEFAULTS["dashboard_rate_hz"],
            "joint_state and wrench rate; 0 = off", minimum=0.0, read_only=True,
        )  # fmt: skip

    # -- the campaign, in a background thread

    def _simulate(self) -> None:
        b = self.builder
        try:
            while not b.finished and not self._stop.is_set():
                truth = b.next_trial()
                encoder, force = b.sample()
                with self._lock:
                    self._chunks.append((encoder, force))
                figures = f"E_dissipated {truth.e_dissipated_j * 1e3:.1f} mJ"
                if truth.e_loop_j is not None:
                    figures += f", loop {truth.e_loop_j * 1e3:.1f} mJ"
                self.get_logger().info(
                    f"simulated drop {truth.trial} of {b.trials}: "
                    + (figures if truth.lifted_off else f"{figures}, no lift-off")
                )
        except CampaignError as exc:
            self._error = str(exc)
        finally:
            self._simulated_all = True

    # -- publishing

    def _take_chunks(self) -> None:
        with self._lock:
            chunks = list(self._chunks)
            self._chunks.clear()
        assert self._batcher is not None
        for encoder, force in chunks:
            self._batcher.push(encoder, force)
        self._frames.extend(self._batcher.frames())

    def _start(self) -> bool:
        if any(
            self._outputs[s.topic].get_subscription_count() < self.wait_for_subscribers
            for s in (ENCODER, FORCE)
        ):
            return False
        with self._lock:
            if not self._chunks and not self._simulated_all:
                return False  # the first drop is still being simulated
        t0 = self.start_time_s or self.get_clock().now().nanoseconds * 1e-9
        cfg = self.config
        b = self.builder
        self._batcher = Batcher(
            cfg.encoder_rate_hz,
            cfg.force_rate_hz,
            cfg.batch_period_s,
            t0=t0,
            dashboard_rate_hz=self._dashboard_rate_hz,
            status=status_function(b.setup.label, b.mode, b.trials, b.drops, cfg),
        )
        self._wall0 = time.monotonic()
        self.get_logger().info(
            f"publishing {b.trials} {b.mode} drops of {b.setup.label}"
            + (
                f" at {self.speed:g} x real time, with /clock"
                if self._clock_out
                else " in real time"
            )
        )
        return True

    def _tick(self) -> None:
        if self.finished.done():
            return
        if self._batcher is None and not self._start():
            if self._error is not None:
                self._fail()
            return
        self._take_chunks()
        due = (time.monotonic() - self._wall0) * self.speed
        # after a stall (a busy machine) catch up at twice the pace, not in one
        # burst that would overflow the subscribers' queues (BATCH_QOS depth)
        budget = self._burst
        while self._frames and self._frames[0].t_end_s <= due + 1e-9 and budget > 0:
            budget -= 1
            frame = self._frames.popleft()
            for topic, msg in rclpy_messages(frame, self.builder.setup.name, self._status_name):
                self._outputs[topic].publish(msg)
            self._published_until = frame.t_end_s
        assert self._batcher is not None
        if self._clock_out is not None:
            self._clock_out.publish(
                Clock(clock=rclpy_time(self._batcher.t0 + self._published_until))
            )
        if self._frames or not self._simulated_all:
            if not self._frames and due - self._published_until > 1.0 and not self._behind_warned:
                self._behind_warned = True
                self.get_logger().warning("the simulation runs behind the requested speed")
            return
        with self._lock:
            pending = bool(self._chunks)
        if pending:
            return
        if self._error is not None:
            self._fail()
            return
        for s in (ENCODER, FORCE):
            # reliable QoS: do not exit before the subscribers have it all
            self._outputs[s.topic].wait_for_all_acked(Duration(seconds=5.0))
        b = self.builder
        self.get_logger().info(
            f"published {b.trials} drops: {b.encoder_samples} encoder and {b.force_samples} force"
            f" samples, {self._published_until:.2f} s"
        )
        self.finished.set_result(True)

    def _fail(self) -> None:
        self.get_logger().error(f"simulation failed: {self._error}")
        self.status = 1
        self.finished.set_result(False)

    def finish(self) -> int:
        self._stop.set()
        return self.status


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args, prog="sim_node")


if __name__ == "__main__":
    sys.exit(main())
