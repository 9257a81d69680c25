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
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from legdrop_daq.bags import STORAGES, BagError, BagWriter, typestore
from legdrop_daq.contract import CONDITION_TOPIC
from legdrop_sim.campaign import Campaign, campaign_frames
from legdrop_sim.messages import MSGTYPES, rosbags_condition, rosbags_messages, stamp_ns

TRUTH_KEY = "legdrop_sim.truth"

__all__ = ["STORAGES", "TRUTH_KEY", "BagError", "BagSummary", "qualified", "write_bag"]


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


def write_bag(
    campaign: Campaign,
    path: str | Path,
    storage: str = "mcap",
    *,
    t0: float = 0.0,
    namespace: str = "/",
    dashboard_rate_hz: float = 100.0,
) -> BagSummary:
    """Write ``campaign`` as a rosbag2 bag at ``path`` (a new folder), stamps from ``t0``.

    Through :class:`legdrop_daq.bags.BagWriter`, so the connections carry the
    contract's types and QoS like every other legdrop bag.
    """
    path = Path(path)
    ts = typestore()
    hardware_id = campaign.setup.name
    writer = BagWriter(path, storage)  # (refuses a folder that exists)
    try:
        with writer as bag:
            bag.set_custom_data(
                TRUTH_KEY, json.dumps([d.to_dict() for d in campaign.drops], sort_keys=True)
            )

            def write(topic: str, msg: Any, stamp_s: float) -> None:
                bag.write(qualified(topic, namespace), stamp_ns(stamp_s), msg)

            write(CONDITION_TOPIC, rosbags_condition(campaign.condition.to_json(), ts), t0)
            for frame in campaign_frames(campaign, t0, dashboard_rate_hz):
                for topic, msg in rosbags_messages(frame, hardware_id, ts):
                    write(topic, msg, t0 + frame.t_end_s)
            counts = dict(bag.counts)
    except OSError as exc:
        shutil.rmtree(path, ignore_errors=True)  # nothing half-written is left behind
        raise BagError(f"cannot write the bag {path}: {exc.strerror}") from None
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        raise
    return BagSummary(
        path=path,
        storage=storage,
        messages={
            qualified(t, namespace): counts.get(qualified(t, namespace), 0) for t in MSGTYPES
        },
        t0=t0,
        duration_s=campaign.duration_s,
    )
