"""Synthetic rosbag2 bags of a simulated campaign, written with rosbags (no ROS runtime).

The bag holds what sim_node publishes for the same campaign (the same
frames, :mod:`legdrop_sim.publication`): both batch streams, the decimated
joint state and wrench, the condition (once, at the start) and
/diagnostics; topics fully qualified in ``namespace`` ("/" by default),
offered QoS from the contract (so that ``ros2 bag play`` offers the
condition transient-local), message types from the ROS 2 Jazzy type store.
Each message is logged at its frame's end time (when the node would have
published it). The truth of every drop is in the bag's metadata
(custom_data "legdrop_sim.truth", a JSON list).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
    QosSpec,
)
from legdrop_sim.campaign import Campaign, campaign_frames
from legdrop_sim.messages import MSGTYPES, rosbags_condition, rosbags_messages, stamp_ns

STORAGES = ("mcap", "sqlite3")
TRUTH_KEY = "legdrop_sim.truth"

_QOS = {
    ENCODER.topic: BATCH_QOS,
    FORCE.topic: BATCH_QOS,
    ENCODER_JOINT_STATE_TOPIC: DASHBOARD_QOS,
    FORCE_WRENCH_TOPIC: DASHBOARD_QOS,
    CONDITION_TOPIC: CONDITION_QOS,
    DIAGNOSTICS_TOPIC: DIAGNOSTICS_QOS,
}


class BagError(ValueError):
    """The bag cannot be written (the message says why)."""


@dataclass(frozen=True)
class BagSummary:
    path: Path
    storage: str
    messages: dict[str, int]  # topic -> count
    t0: float
    duration_s: float


def qualified(topic: str, namespace: str = "/") -> str:
    """A relative topic name as a node in ``namespace`` resolves it."""
    if topic.startswith("/"):
        return topic
    ns = "/" + namespace.strip("/")
    return f"{ns.rstrip('/')}/{topic}"


def rosbags_qos(spec: QosSpec) -> Any:
    """The rosbags Qos of a contract QoS (deadline, lifespan and lease infinite)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    infinite = QosTime(2147483647, 4294967295)
    return Qos(
        QosHistory.KEEP_LAST,
        spec.depth,
        QosReliability.RELIABLE if spec.reliability == "reliable" else QosReliability.BEST_EFFORT,
        (
            QosDurability.TRANSIENT_LOCAL
            if spec.durability == "transient_local"
            else QosDurability.VOLATILE
        ),
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        avoid_ros_namespace_conventions=False,
    )


def write_bag(
    campaign: Campaign,
    path: str | Path,
    storage: str = "mcap",
    *,
    t0: float = 0.0,
    namespace: str = "/",
    dashboard_rate_hz: float = 100.0,
) -> BagSummary:
    """Write ``campaign`` as a rosbag2 bag at ``path`` (a new folder), stamps from ``t0``."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    from rosbags.typesys import Stores, get_typestore

    if storage not in STORAGES:
        raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists already; a bag is written to a new folder")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    hardware_id = campaign.setup.name
    counts = {topic: 0 for topic in MSGTYPES}
    try:
        with Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin) as writer:
            writer.set_custom_data(
                TRUTH_KEY, json.dumps([d.to_dict() for d in campaign.drops], sort_keys=True)
            )
            connections = {
                topic: writer.add_connection(
                    qualified(topic, namespace),
                    msgtype,
                    typestore=typestore,
                    offered_qos_profiles=[rosbags_qos(_QOS[topic])],
                )
                for topic, msgtype in MSGTYPES.items()
            }

            def write(topic: str, msg: Any, stamp_s: float) -> None:
                data = typestore.serialize_cdr(msg, MSGTYPES[topic])
                writer.write(connections[topic], stamp_ns(stamp_s), data)
                counts[topic] += 1

            write(CONDITION_TOPIC, rosbags_condition(campaign.condition.to_json(), typestore), t0)
            for frame in campaign_frames(campaign, t0, dashboard_rate_hz):
                for topic, msg in rosbags_messages(frame, hardware_id, typestore):
                    write(topic, msg, t0 + frame.t_end_s)
    except WriterError as exc:
        raise BagError(f"cannot write the bag {path}: {exc}") from None
    except OSError as exc:
        raise BagError(f"cannot write the bag {path}: {exc.strerror}") from None
    return BagSummary(
        path=path,
        storage=storage,
        messages={qualified(t, namespace): n for t, n in counts.items()},
        t0=t0,
        duration_s=campaign.duration_s,
    )
