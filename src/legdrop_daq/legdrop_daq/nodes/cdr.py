"""The batch streams' CDR codec as the nodes use it, with rclpy's serialiser."""

from __future__ import annotations

from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from legdrop_daq.contract import BatchStream, CdrBatches


def rclpy_batches(stream: BatchStream) -> CdrBatches:
    """``stream``'s batches to and from their CDR bytes: decoded straight from
    the bytes where their layout allows, through rclpy's Float64MultiArray
    otherwise (:class:`~legdrop_daq.contract.CdrBatches`)."""
    return CdrBatches(
        stream,
        lambda raw: deserialize_message(raw, Float64MultiArray),
        lambda table: serialize_message(stream.to_rclpy(table)),
    )
