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

import heapq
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
            # the command line's arguments are the node's (a -r __node:= would
            # give both the same name); names come to it resolved
            use_global_arguments=False,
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
        order DDS received the messages across topics, each topic's in the
        order DDS delivered them; how many."""
        per_topic: list[list[tuple[int, Callable[..., None], Any, Any, bool]]] = []
        total = 0
        for sub, topic, callback, with_info in self._subscriptions:
            handle = sub.handle
            taken: list[tuple[int, Callable[..., None], Any, Any, bool]] = []
            while True:
                with handle:
                    message = handle.take_message(sub.msg_type, sub.raw)
                if message is None:
                    break
                msg, info = message
                taken.append((info["received_timestamp"], callback, msg, info, with_info))
            if taken:
                self.taken[topic] += len(taken)
                total += len(taken)
                per_topic.append(taken)
        for _, callback, msg, info, with_info in in_arrival_order(per_topic):
            if with_info:
                callback(msg, info)
            else:
                callback(msg)
        if total:
            self.rounds += 1
        return total

    def take_rest(self) -> int:
        """The last take, when the node ends: what came since the previous
        one; nothing when the context is gone already (Ctrl-C shut it down)."""
        try:
            return self.take_all()
        except Exception:  # rclpy's errors for a context or handle shut down
            return 0

    def destroy(self) -> None:
        self._timer.cancel()
        self.node.destroy_timer(self._timer)
        self._inbox.destroy_node()


def _never_called(msg: Any) -> None:  # pragma: no cover - the inbox is never spun
    raise RuntimeError("an Intake's subscription was spun by an executor")


def in_arrival_order(per_topic: list[list[tuple[Any, ...]]]) -> list[tuple[Any, ...]]:
    """The items of several topics, each list in its topic's delivery order
    and each item led by its receive stamp, merged by stamp. A topic's own
    order is kept whatever its stamps say (a retransmitted batch, a system
    clock stepped back): a merge, never a sort."""
    if len(per_topic) == 1:
        return per_topic[0]
    return list(heapq.merge(*per_topic, key=lambda item: item[0]))
