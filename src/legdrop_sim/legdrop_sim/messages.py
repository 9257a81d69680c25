"""Frames (:mod:`legdrop_sim.publication`) as ROS messages: rclpy for the node,
rosbags for bags, field by field the same.

Message conventions of the simulator (the hardware nodes' own are theirs):
- joint_state: header.stamp = the position's sample, frame_id "", name
  ["slider"], position [m], velocity [m/s], no effort;
- wrench: the peak of each dashboard window (as the force bridge's):
  header.stamp = that force sample's, frame_id "force_plate",
  wrench.force.z = vertical ground reaction force, every other field 0;
- /diagnostics: one DiagnosticStatus named "<node>: simulator" (the
  node's name with its namespace; "sim_node: simulator" in a bag), with
  hardware_id = the setup.

rclpy and the message packages are imported on first use.
"""

from __future__ import annotations

from typing import Any

from legdrop_daq.contract import (
    CONDITION_TOPIC,
    DIAGNOSTICS_TOPIC,
    ENCODER,
    ENCODER_JOINT_STATE_TOPIC,
    FORCE,
    FORCE_WRENCH_TOPIC,
    SLIDER_JOINT,
    diagnostics_status_name,
    topic_spec,
)
from legdrop_sim.publication import Frame, JointSample, Status, WrenchSample

WRENCH_FRAME = "force_plate"
#: /diagnostics status name of a bag written without a node (a sim_node
#: names its status after itself, namespace and all)
STATUS_NAME = diagnostics_status_name("/sim_node", "simulator")

#: topic -> message type of everything the simulator publishes (not /clock),
#: as the contract gives them.
MSGTYPES = {
    topic: topic_spec(topic).msgtype
    for topic in (
        ENCODER.topic,
        FORCE.topic,
        ENCODER_JOINT_STATE_TOPIC,
        FORCE_WRENCH_TOPIC,
        CONDITION_TOPIC,
        DIAGNOSTICS_TOPIC,
    )
}


def stamp_ns(stamp_s: float) -> int:
    return round(stamp_s * 1e9)


def _sec_nanosec(stamp_s: float) -> tuple[int, int]:
    ns = stamp_ns(stamp_s)
    return ns // 1_000_000_000, ns % 1_000_000_000


# -- rclpy ----------------------------------------------------------------


def rclpy_time(stamp_s: float) -> Any:
    from builtin_interfaces.msg import Time

    sec, nanosec = _sec_nanosec(stamp_s)
    return Time(sec=sec, nanosec=nanosec)


def rclpy_joint_state(sample: JointSample) -> Any:
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp = rclpy_time(sample.stamp_s)
    msg.header.frame_id = ""
    msg.name = [SLIDER_JOINT]
    msg.position = [sample.position_m]
    msg.velocity = [sample.velocity_mps]
    return msg


def rclpy_wrench(sample: WrenchSample) -> Any:
    from geometry_msgs.msg import WrenchStamped

    msg = WrenchStamped()
    msg.header.stamp = rclpy_time(sample.stamp_s)
    msg.header.frame_id = WRENCH_FRAME
    msg.wrench.force.z = sample.force_n
    return msg


def rclpy_status(status: Status, hardware_id: str, name: str = STATUS_NAME) -> Any:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    array = DiagnosticArray()
    array.header.stamp = rclpy_time(status.stamp_s)
    array.status = [
        DiagnosticStatus(
            level=bytes([status.level]),
            name=name,
            message=status.message,
            hardware_id=hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in status.values],
        )
    ]
    return array


def rclpy_condition(text: str) -> Any:
    from std_msgs.msg import String

    return String(data=text)


def rclpy_messages(
    frame: Frame, hardware_id: str, status_name: str = STATUS_NAME
) -> list[tuple[str, Any]]:
    """(topic, rclpy message) of everything in ``frame``, in publication order."""
    out = [
        (ENCODER.topic, ENCODER.to_rclpy(frame.encoder)),
        (FORCE.topic, FORCE.to_rclpy(frame.force)),
    ]
    if frame.joint_state is not None:
        out.append((ENCODER_JOINT_STATE_TOPIC, rclpy_joint_state(frame.joint_state)))
    out += [(FORCE_WRENCH_TOPIC, rclpy_wrench(w)) for w in frame.wrenches]
    if frame.status is not None:
        out.append((DIAGNOSTICS_TOPIC, rclpy_status(frame.status, hardware_id, status_name)))
    return out


# -- rosbags --------------------------------------------------------------


def _rb_header(types: Any, stamp_s: float, frame_id: str) -> Any:
    sec, nanosec = _sec_nanosec(stamp_s)
    return types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )


def rosbags_messages(frame: Frame, hardware_id: str, typestore: Any) -> list[tuple[str, Any]]:
    """(topic, rosbags message) of everything in ``frame``, as :func:`rclpy_messages`."""
    import numpy as np

    types = typestore.types
    out = [
        (ENCODER.topic, ENCODER.to_rosbags(frame.encoder, typestore)),
        (FORCE.topic, FORCE.to_rosbags(frame.force, typestore)),
    ]
    if frame.joint_state is not None:
        s = frame.joint_state
        out.append((
            ENCODER_JOINT_STATE_TOPIC,
            types["sensor_msgs/msg/JointState"](
                header=_rb_header(types, s.stamp_s, ""),
                name=[SLIDER_JOINT],
                position=np.array([s.position_m]),
                velocity=np.array([s.velocity_mps]),
                effort=np.array([], dtype=np.float64),
            ),
        ))  # fmt: skip
    vec = types["geometry_msgs/msg/Vector3"]
    for w in frame.wrenches:
        out.append((
            FORCE_WRENCH_TOPIC,
            types["geometry_msgs/msg/WrenchStamped"](
                header=_rb_header(types, w.stamp_s, WRENCH_FRAME),
                wrench=types["geometry_msgs/msg/Wrench"](
                    force=vec(x=0.0, y=0.0, z=w.force_n), torque=vec(x=0.0, y=0.0, z=0.0)
                ),
            ),
        ))  # fmt: skip
    if frame.status is not None:
        st = frame.status
        kv = types["diagnostic_msgs/msg/KeyValue"]
        status = types["diagnostic_msgs/msg/DiagnosticStatus"](
            level=st.level,
            name=STATUS_NAME,
            message=st.message,
            hardware_id=hardware_id,
            values=[kv(key=k, value=v) for k, v in st.values],
        )
        out.append((
            DIAGNOSTICS_TOPIC,
            types["diagnostic_msgs/msg/DiagnosticArray"](
                header=_rb_header(types, st.stamp_s, ""), status=[status]
            ),
        ))  # fmt: skip
    return out


def rosbags_condition(text: str, typestore: Any) -> Any:
    return typestore.types["std_msgs/msg/String"](data=text)
