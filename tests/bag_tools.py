"""Writing rosbag2 bags of legdrop topics with rosbags, for the tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from analytic_drops import batches

from legdrop_daq.contract import CONDITION_TOPIC, ENCODER, FORCE, Condition


def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def write_bag(
    path: Path,
    encoder: np.ndarray,
    force: np.ndarray,
    *,
    condition: Condition | None = None,
    storage: str = "mcap",
    namespace: str = "",
    period_s: float = 0.01,
) -> Path:
    """A bag as a recorder of the bench would write it: batches of
    ``period_s``, each logged at its last sample's stamp, the condition first."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    prefix = namespace.rstrip("/") + "/" if namespace else "/"
    messages = []
    for stream, table, rate in ((ENCODER, encoder, 8000.0), (FORCE, force, 1000.0)):
        for batch in batches(table, rate, period_s):
            messages.append((round(batch[-1, 1] * 1e9), stream, batch))
    messages.sort(key=lambda m: (m[0], m[1].name))
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {
            s.name: writer.add_connection(
                prefix + s.topic, "std_msgs/msg/Float64MultiArray", typestore=store
            )
            for s in (ENCODER, FORCE)
        }
        if condition is not None:
            conn = writer.add_connection(
                prefix + CONDITION_TOPIC, "std_msgs/msg/String", typestore=store
            )
            msg = store.types["std_msgs/msg/String"](data=condition.to_json())
            first = messages[0][0] - 1 if messages else 0
            writer.write(conn, first, store.serialize_cdr(msg, "std_msgs/msg/String"))
        for stamp, stream, batch in messages:
            msg = stream.to_rosbags(batch, store)
            writer.write(
                conns[stream.name],
                stamp,
                store.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"),
            )
    return path
