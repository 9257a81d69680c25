"""Subscriptions taken in bulk on a timer, not one executor wake per message.

A subscriber woken for every 10 ms batch pays for the wake-up each time (the
executor's round, the interpreter running on cold caches): on the bench's
machines that costs more than the batch's own work. An :class:`Intake` holds
its subscriptions on a second node that no executor spins
(``<node>_intake`` in the graph, in the node's namespace), so DDS keeps what
arrives in each subscription's queue (the topic's QoS depth), and every
``period_s`` a timer of the node takes everything that has come and hands it
to the callbacks in the order DDS received it (across topics too), in the
node's own executor thread.

A message waits at most one period (plus the executor's lateness on a busy
machine) before its callback sees it; the queue depth decides how long the
node may fall behind before DDS drops the oldest.

``with_info`` callbacks get ``(message, info)``: ``info["received_timestamp"]``
is when DDS received the message (ns since the epoch, system clock), the
arrival time a recorder stores, not the time it was taken.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node


class Intake:
    """Subscriptions of ``node`` whose messages are taken every ``period_s``."""

    def __init__(self, node: Node, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.node = node
        self.period_s = period_s
        #: messages taken so far, per resolved topic
        self.taken: dict[str, int] = {}
        #: takes that found at least one message
        self.rounds = 0
        self._inbox = Node(
            f"{node.get_name()}_intake",
            namespace=node.get_namespace(),
            context=node.context,
            enable_rosout=False,
            start_parameter_services=False,
        )
        self._subscriptions: list[tuple[Any, str, Callable[..., None], bool]] = []
        # Wall time, not the node's clock: under use_sim_time a replay's
        # clock may stand still while messages arrive.
        self._timer = node.create_timer(
            period_s, self.take_all, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def subscribe(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[..., None],
        qos: Any,
        *,
        raw: bool = False,
        with_info: bool = False,
    ) -> str:
        """Subscribe to ``topic`` (resolved by the node, with its remappings);
        the resolved name."""
        resolved = self.node.resolve_topic_name(topic)
        sub = self._inbox.create_subscription(msg_type, resolved, _never_called, qos, raw=raw)
        self._subscriptions.append((sub, resolved, callback, with_info))
        self.taken[resolved] = 0
        return resolved

    def take_all(self) -> int:
        """Take every message that has arrived and run the callbacks, in the
        order DDS received the messages across all topics; how many."""
        taken: list[tuple[int, int, Callable[..., None], Any, Any, bool]] = []
        for sub, topic, callback, with_info in self._subscriptions:
            handle = sub.handle
            while True:
                with handle:
                    message = handle.take_message(sub.msg_type, sub.raw)
                if message is None:
                    break
                self.taken[topic] += 1
                msg, info = message
                taken.append(
                    (info["received_timestamp"], len(taken), callback, msg, info, with_info)
                )
        taken.sort(key=lambda item: (item[0], item[1]))
        for _, _, callback, msg, info, with_info in taken:
            if with_info:
                callback(msg, info)
            else:
                callback(msg)
        if taken:
            self.rounds += 1
        return len(taken)

    def destroy(self) -> None:
        self._timer.cancel()
        self.node.destroy_timer(self._timer)
        self._inbox.destroy_node()


def _never_called(msg: Any) -> None:  # pragma: no cover - the inbox is never spun
    raise RuntimeError("an Intake's subscription was spun by an executor")
