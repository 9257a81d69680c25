"""legdrop_daq.contract.dashboard_cdr: the dashboard messages' bytes, read back
by rclpy's deserialiser and by rosbags', and byte for byte what rosbags'
serialiser writes for the same message."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from legdrop_daq.contract.dashboard_cdr import JointStateCdr, WrenchStampedCdr, stamp_parts

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STAMPS = [0.0, 1.5, 1_797_539_714.350355, 12.999_999_999_9, 3.0000000004]


def rosbags_stamp(stamp_s: float):
    sec, nanosec = stamp_parts(stamp_s)
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def rosbags_header(stamp_s: float, frame_id: str):
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=rosbags_stamp(stamp_s), frame_id=frame_id)


def test_stamp_parts_keep_the_nanoseconds_within_their_range():
    assert stamp_parts(3.25) == (3, 250_000_000)
    assert stamp_parts(12.999_999_999_9) == (12, 999_999_999)
    sec, nanosec = stamp_parts(1_797_539_714.350355)
    assert sec == 1_797_539_714 and abs(nanosec - 350_355_000) < 300  # the float's spacing


@pytest.mark.parametrize(
    ("names", "frame_id", "arrays"),
    [
        (["leg"], "", (True, True, True)),
        (["slider"], "", (True, True, False)),
        (["slider"], "plate", (True, False, False)),
        (["a", "knee_joint", "abc"], "base_link", (True, True, True)),
    ],
)
def test_joint_state_reads_back_in_rclpy_and_rosbags_and_matches_rosbags_bytes(
    names, frame_id, arrays
):
    rng = np.random.default_rng(len(names) + len(frame_id))
    cdr = JointStateCdr(names, frame_id=frame_id, position=arrays[0], velocity=arrays[1],
                        effort=arrays[2])  # fmt: skip
    for stamp in STAMPS:
        values = [list(rng.normal(size=len(names))) if on else [] for on in arrays]
        raw = cdr.encode(stamp, *values)

        msg = deserialize_message(raw, JointState)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp_parts(stamp)
        assert msg.header.frame_id == frame_id and list(msg.name) == names
        assert [list(msg.position), list(msg.velocity), list(msg.effort)] == values

        theirs = TYPESTORE.types["sensor_msgs/msg/JointState"](
            header=rosbags_header(stamp, frame_id), name=names,
            position=np.array(values[0], dtype=np.float64),
            velocity=np.array(values[1], dtype=np.float64),
            effort=np.array(values[2], dtype=np.float64),
        )  # fmt: skip
        assert raw == bytes(TYPESTORE.serialize_cdr(theirs, "sensor_msgs/msg/JointState"))
        back = TYPESTORE.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
        assert back.name == names and list(back.position) == values[0]


def test_joint_state_refuses_an_array_of_another_length():
    cdr = JointStateCdr(["leg"], effort=False)
    with pytest.raises(ValueError, match="expected 0"):
        cdr.encode(1.0, [0.1], [0.2], [0.3])
    with pytest.raises(ValueError, match="expected 1"):
        cdr.encode(1.0, [], [0.2])


@pytest.mark.parametrize("frame_id", ["", "force_plate", "abc"])
def test_wrench_stamped_reads_back_in_rclpy_and_rosbags_and_matches_rosbags_bytes(frame_id):
    cdr = WrenchStampedCdr(frame_id)
    for k, stamp in enumerate(STAMPS):
        force, torque = (0.5 * k, -1.25, 98.1 + k), (0.0, 1e-3 * k, -2.0)
        raw = cdr.encode(stamp, force, torque)

        msg = deserialize_message(raw, WrenchStamped)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp_parts(stamp)
        assert msg.header.frame_id == frame_id
        f, t = msg.wrench.force, msg.wrench.torque
        assert ((f.x, f.y, f.z), (t.x, t.y, t.z)) == (force, torque)

        vector = TYPESTORE.types["geometry_msgs/msg/Vector3"]
        theirs = TYPESTORE.types["geometry_msgs/msg/WrenchStamped"](
            header=rosbags_header(stamp, frame_id),
            wrench=TYPESTORE.types["geometry_msgs/msg/Wrench"](
                force=vector(*force), torque=vector(*torque)
            ),
        )
        assert raw == bytes(TYPESTORE.serialize_cdr(theirs, "geometry_msgs/msg/WrenchStamped"))
