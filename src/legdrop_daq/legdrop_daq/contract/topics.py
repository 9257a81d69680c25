"""Every legdrop topic with its message type and QoS (recorder, player, bags)."""

from __future__ import annotations

from dataclasses import dataclass

from legdrop_daq.contract.errors import ContractError
from legdrop_daq.contract.names import (
    CONDITION_TOPIC,
    DIAGNOSTICS_TOPIC,
    DROP_TOPIC,
    ENCODER_JOINT_STATE_TOPIC,
    ENCODER_SAMPLES_TOPIC,
    FORCE_SAMPLES_TOPIC,
    FORCE_WRENCH_TOPIC,
    WORK_LOOP_TOPIC,
)
from legdrop_daq.contract.qos import (
    BATCH_QOS,
    CONDITION_QOS,
    DASHBOARD_QOS,
    DIAGNOSTICS_QOS,
    RESULT_QOS,
    QosSpec,
)


@dataclass(frozen=True)
class TopicSpec:
    name: str  # relative, as in the contract
    msgtype: str  # ROS 2 type name, e.g. "std_msgs/msg/Float64MultiArray"
    qos: QosSpec


TOPICS = (
    TopicSpec(ENCODER_SAMPLES_TOPIC, "std_msgs/msg/Float64MultiArray", BATCH_QOS),
    TopicSpec(FORCE_SAMPLES_TOPIC, "std_msgs/msg/Float64MultiArray", BATCH_QOS),
    TopicSpec(ENCODER_JOINT_STATE_TOPIC, "sensor_msgs/msg/JointState", DASHBOARD_QOS),
    TopicSpec(FORCE_WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", DASHBOARD_QOS),
    TopicSpec(CONDITION_TOPIC, "std_msgs/msg/String", CONDITION_QOS),
    TopicSpec(DROP_TOPIC, "diagnostic_msgs/msg/DiagnosticStatus", RESULT_QOS),
    TopicSpec(WORK_LOOP_TOPIC, "std_msgs/msg/Float64MultiArray", RESULT_QOS),
    TopicSpec(DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS),
)


def topic_spec(name: str) -> TopicSpec:
    """The spec of a legdrop topic, by its contract name or any name ending in it
    (a namespaced name such as ``/bench2/legdrop/drop``)."""
    bare = name.lstrip("/")
    for spec in TOPICS:
        contract_name = spec.name.lstrip("/")
        if bare == contract_name or bare.endswith("/" + contract_name):
            return spec
    raise ContractError(f"{name!r} is not a legdrop topic")
