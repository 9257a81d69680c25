"""The topic contract of DESIGN.md section 4, in one place.

Every part of legdrop that publishes or reads a legdrop topic imports its
names, QoS, batch layout, flag bits and condition format from here: the
acquisition nodes (legdrop_daq), the simulator (legdrop_sim) and the analysis
(legdrop_analysis), live over DDS and offline over rosbag2 files.

One module per job: :mod:`.names` (topic and joint names), :mod:`.qos`,
:mod:`.flags`, :mod:`.tables` (batches and the work loop), :mod:`.cdr`
(batches from their serialised bytes), :mod:`.stamps` (a stamp as a
header's sec and nanosec), :mod:`.topics` (each topic's type
and QoS), :mod:`.condition` and :mod:`.errors`; this
package re-exports them all. Nothing here imports rclpy or rosbags at import
time, so the numerical cores and their tests use it without a ROS runtime.
"""

from legdrop_daq.contract.cdr import CdrBatches
from legdrop_daq.contract.condition import DROP_MODES, Condition, parse_condition
from legdrop_daq.contract.errors import BatchError, ConditionError, ContractError
from legdrop_daq.contract.flags import EncoderFlag, ForceFlag
from legdrop_daq.contract.names import (
    CONDITION_TOPIC,
    CONTACT_TOPIC,
    DIAGNOSTICS_TOPIC,
    DROP_TOPIC,
    ENCODER_JOINT_STATE_TOPIC,
    ENCODER_SAMPLES_TOPIC,
    FORCE_SAMPLES_TOPIC,
    FORCE_WRENCH_TOPIC,
    LEG_JOINT,
    SLIDER_JOINT,
    WORK_LOOP_TOPIC,
    diagnostics_status_name,
)
from legdrop_daq.contract.qos import (
    BATCH_QOS,
    CONDITION_QOS,
    CONTACT_QOS,
    DASHBOARD_QOS,
    DIAGNOSTICS_QOS,
    RESULT_QOS,
    QosSpec,
    rclpy_qos,
    rosbags_qos,
)
from legdrop_daq.contract.stamps import stamp_parts
from legdrop_daq.contract.tables import (
    BATCH_PERIOD_S,
    ENCODER,
    FLAGS,
    FORCE,
    INDEX,
    SAMPLE_LABEL,
    STAMP,
    VALUE,
    WORK_LOOP,
    BatchStream,
    TableLayout,
)
from legdrop_daq.contract.topics import TOPICS, TopicSpec, topic_spec

__all__ = [
    "BATCH_PERIOD_S",
    "BATCH_QOS",
    "CONDITION_QOS",
    "CONDITION_TOPIC",
    "CONTACT_QOS",
    "CONTACT_TOPIC",
    "DASHBOARD_QOS",
    "DIAGNOSTICS_QOS",
    "DIAGNOSTICS_TOPIC",
    "DROP_MODES",
    "DROP_TOPIC",
    "ENCODER",
    "ENCODER_JOINT_STATE_TOPIC",
    "ENCODER_SAMPLES_TOPIC",
    "FLAGS",
    "FORCE",
    "FORCE_SAMPLES_TOPIC",
    "FORCE_WRENCH_TOPIC",
    "INDEX",
    "LEG_JOINT",
    "RESULT_QOS",
    "SAMPLE_LABEL",
    "SLIDER_JOINT",
    "STAMP",
    "TOPICS",
    "VALUE",
    "WORK_LOOP",
    "WORK_LOOP_TOPIC",
    "BatchError",
    "BatchStream",
    "CdrBatches",
    "Condition",
    "ConditionError",
    "ContractError",
    "EncoderFlag",
    "ForceFlag",
    "QosSpec",
    "TableLayout",
    "TopicSpec",
    "diagnostics_status_name",
    "parse_condition",
    "rclpy_qos",
    "rosbags_qos",
    "stamp_parts",
    "topic_spec",
]
