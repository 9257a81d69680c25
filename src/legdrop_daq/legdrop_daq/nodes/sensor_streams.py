"""What a sensor node publishes, created in one place: its batch stream (as
CDR bytes), its dashboard topic and /diagnostics, with the contract's QoS;
and how many batches the samples of one wake make."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from legdrop_daq.contract import (
    BATCH_QOS,
    DASHBOARD_QOS,
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_TOPIC,
    BatchStream,
    CdrBatches,
    rclpy_qos,
)
from legdrop_daq.nodes.cdr import rclpy_batches


@dataclass(frozen=True)
class SensorStreams:
    """A sensor node's publishers: ``cdr`` turns a batch into the bytes
    ``batches`` publishes; ``dashboard`` (JointState, WrenchStamped, ...) and
    ``diagnostics``."""

    cdr: CdrBatches
    batches: Any
    dashboard: Any
    diagnostics: Any


def sensor_streams(
    node: Node, stream: BatchStream, dashboard_type: type, dashboard_topic: str
) -> SensorStreams:
    """Create ``stream``'s batch publisher, the dashboard topic and /diagnostics on ``node``."""
    return SensorStreams(
        cdr=rclpy_batches(stream),
        batches=node.create_publisher(Float64MultiArray, stream.topic, rclpy_qos(BATCH_QOS)),
        dashboard=node.create_publisher(dashboard_type, dashboard_topic, rclpy_qos(DASHBOARD_QOS)),
        diagnostics=node.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, rclpy_qos(DIAGNOSTICS_QOS)
        ),
    )


def batch_count(samples: int, batch_samples: float) -> int:
    """The batches of about ``batch_samples`` each that ``samples`` make (at
    least one): a wake of the node publishes its samples as that many."""
    return max(1, round(samples / batch_samples))
