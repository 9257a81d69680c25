"""Quality of service of the legdrop topics, as plain data.

A :class:`QosSpec` is written into a bag's metadata as well as turned into
an rclpy profile; rclpy and rosbags are imported only when a profile is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data, so that it can be written into a bag's
    metadata as well as turned into an rclpy profile (:func:`rclpy_qos`)."""

    reliability: str  # "reliable" or "best_effort"
    durability: str  # "volatile" or "transient_local"
    depth: int
    history: str = "keep_last"

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"unknown reliability {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"unknown durability {self.durability!r}")
        if self.history != "keep_last":
            raise ValueError(f"unsupported history {self.history!r}")
        if self.depth < 1:
            raise ValueError(f"depth must be at least 1, got {self.depth}")


#: Full-rate batch topics: nothing may be lost. Reliable keep-last drops the
#: oldest batch a subscriber has not yet acknowledged once ``depth`` newer
#: ones are queued, so the depth is how long a subscriber may stall (a
#: recorder flushing to disk, a busy workstation) before it loses data: ten
#: seconds of 10 ms batches. (With 100, one second, the emulated bench's
#: listener lost 1.6 s of force batches while the machine was overloaded.)
BATCH_QOS = QosSpec("reliable", "volatile", 1000)
#: legdrop/condition: the last condition reaches nodes that start later
#: (a recorder, an analysis node started mid-session).
CONDITION_QOS = QosSpec("reliable", "transient_local", 1)
#: legdrop/drop and legdrop/work_loop: one message per drop, none lost.
RESULT_QOS = QosSpec("reliable", "volatile", 100)
#: Decimated dashboard topics (joint_state, wrench). Reliable publishers
#: serve best-effort subscribers (plotting tools) as well as reliable ones.
DASHBOARD_QOS = QosSpec("reliable", "volatile", 10)
#: /diagnostics, as the ROS diagnostics tools expect it.
DIAGNOSTICS_QOS = QosSpec("reliable", "volatile", 10)


def rclpy_qos(spec: QosSpec) -> Any:
    """The rclpy ``QoSProfile`` for ``spec`` (imports rclpy on first use)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if spec.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if spec.durability == "transient_local"
            else DurabilityPolicy.VOLATILE
        ),
    )


def rosbags_qos(spec: QosSpec) -> Any:
    """The rosbags ``Qos`` for ``spec``: what a bag records as the offered QoS."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    # RMW_DURATION_INFINITE (2**63 - 1 ns), as Jazzy's rosbag2 records it
    infinite = QosTime(sec=9223372036, nsec=854775807)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=spec.depth,
        reliability=(
            QosReliability.RELIABLE
            if spec.reliability == "reliable"
            else QosReliability.BEST_EFFORT
        ),
        durability=(
            QosDurability.TRANSIENT_LOCAL
            if spec.durability == "transient_local"
            else QosDurability.VOLATILE
        ),
        deadline=infinite,
        lifespan=infinite,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )
