"""rosbag2 bags of a recording, written with the rosbags library (Jazzy types).

What a recorder on the bench would have written: legdrop/encoder/samples and
legdrop/force/samples as batches of 10 ms, each a std_msgs/Float64MultiArray
holding a row-major N x 4 table with the layout of DESIGN.md 4 (built here
from the design's words, not with legdrop_daq.contract), logged when it
would have arrived (its last sample's stamp plus the publisher's delay);
legdrop/condition as std_msgs/String at each change. mcap or sqlite3.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from second_bench.campaign import Recording

ENCODER_TOPIC = "/legdrop/encoder/samples"
FORCE_TOPIC = "/legdrop/force/samples"
CONDITION_TOPIC = "/legdrop/condition"
LABELS = {
    ENCODER_TOPIC: "index,stamp_s,position_m,flags",
    FORCE_TOPIC: "index,stamp_s,force_n,flags",
}
ARRAY = "std_msgs/msg/Float64MultiArray"
STRING = "std_msgs/msg/String"
#: Rows per batch (10 ms) and how long after its last sample a batch is logged (s):
#: the encoder node publishes at once; the force bridge sees USB bursts.
BATCHES = {ENCODER_TOPIC: (80, 0.0004), FORCE_TOPIC: (10, 0.0021)}


def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def batch_message(store, table: np.ndarray, label: str):
    """A Float64MultiArray of ``table`` (N x 4) with DESIGN.md 4's layout."""
    types = store.types
    dim = types["std_msgs/msg/MultiArrayDimension"]
    n = len(table)
    layout = types["std_msgs/msg/MultiArrayLayout"](
        dim=[dim(label="sample", size=n, stride=4 * n), dim(label=label, size=4, stride=4)],
        data_offset=0,
    )
    return types[ARRAY](layout=layout, data=np.ascontiguousarray(table, dtype=np.float64).ravel())


def write_bag(path: Path, recording: Recording, *, storage: str = "mcap") -> Path:
    """Write ``recording`` to the bag folder ``path`` (storage "mcap" or "sqlite3")."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    messages: list[tuple[int, str, object]] = []
    for topic, table in ((ENCODER_TOPIC, recording.encoder), (FORCE_TOPIC, recording.force)):
        rows, delay = BATCHES[topic]
        for k in range(0, len(table), rows):
            batch = table[k : k + rows]
            stamp = round((batch[-1, 1] + delay) * 1e9)
            messages.append((stamp, topic, batch_message(store, batch, LABELS[topic])))
    string = store.types[STRING]
    for stamp, text in recording.conditions:
        messages.append((round(stamp * 1e9), CONDITION_TOPIC, string(data=text)))
    messages.sort(key=lambda m: m[0])
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = {
            topic: writer.add_connection(topic, kind, typestore=store)
            for topic, kind in (
                (ENCODER_TOPIC, ARRAY),
                (FORCE_TOPIC, ARRAY),
                (CONDITION_TOPIC, STRING),
            )
        }
        for stamp, topic, msg in messages:
            kind = STRING if topic == CONDITION_TOPIC else ARRAY
            writer.write(connections[topic], stamp, store.serialize_cdr(msg, kind))
    return path


def read_tables(path: Path) -> dict[str, object]:
    """The tables and condition texts of a bag, read back with rosbags'
    AnyReader: {encoder topic: N x 4, force topic: M x 4, condition topic: [(stamp, text)]}."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {ENCODER_TOPIC: [], FORCE_TOPIC: [], CONDITION_TOPIC: []}
    with AnyReader([Path(path)], default_typestore=typestore()) as reader:
        for conn, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == CONDITION_TOPIC:
                out[CONDITION_TOPIC].append((stamp, msg.data))
            else:
                out[conn.topic].append(np.asarray(msg.data).reshape(-1, 4))
    return {
        ENCODER_TOPIC: np.concatenate(out[ENCODER_TOPIC]),
        FORCE_TOPIC: np.concatenate(out[FORCE_TOPIC]),
        CONDITION_TOPIC: out[CONDITION_TOPIC],
    }
