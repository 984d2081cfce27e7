"""In-process delivery of the per-sample topics between the nodes of one process.

The composed layout's counterpart of rclcpp's intra-process communication in a component
container. A sample published on a topic the process itself serves (the plant's
``/joint_states``, the controllers' efforts, the mixer's commands) still goes out on DDS,
for the recorder, the live view and any outside reader, but the subscribers in the same
process get its CDR bytes from a queue that the spin loop drains with plain calls: no
middleware hop, no executor callback, no thread to wake. Measured on 2 cores at 1 kHz:
the critical path (plant -> PD -> mixer -> plant) through DDS and the EventsExecutor
answered in 0.40 ms (p50) and 1.2 ms (p99), and one sample in 30 came too late
(docs/benchmarks.md).

Such a subscriber has no DDS reader: a reader, even one never taken from, made every
publish dearer (1.3 µs with none, 4-14 µs with one to five in process, measured). Its
publisher count is the topic's in the graph, and a served publisher's subscriber count
adds the subscribers here, so the handshake's links read as before; ``ros2 topic info``
lists only the outside readers. A process that serves a topic is its only source: a
message from another process on that topic (a second plant, a fuzzer) is not read by the
nodes here, nor recorded by a recorder among them.

A *bridged* topic is the other way round: its source is outside (a real arm's
``/joint_states``), and one DDS reader (:func:`bridge`) hands each message to the nodes
here through the same queue. Four readers of the arm's stream in one process cost four
takes and four executor callbacks a sample; most of the composed hardware graph's CPU was
the executor's own (py-spy, docs/benchmarks.md).
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.task import Future

__all__ = ["LocalBus", "BUS", "install", "bridge", "ServedPublisher", "LocalSubscription",
           "Waker"]

Handler = Callable[[bytes], None]


class LocalBus:
    """A FIFO of ``(handler, CDR bytes)`` for the topics this process serves.

    Parameters
    ----------
    served : iterable of str
        The topics whose only publishers are nodes of this process.
    """

    def __init__(self, served: Iterable[str], bridged: Iterable[str] = ()) -> None:
        self.served = frozenset(served)
        self.bridged = frozenset(bridged)  #: topics fed from DDS by one reader (bridge)
        self.handlers: dict[str, list[Handler]] = {t: [] for t in self.served | self.bridged}
        self.queue: deque[tuple[Handler, bytes]] = deque()
        #: called on each post: the spin loop ends the executor's wait with it, so that a
        #: sample published inside an executor callback is delivered at once
        self.notify: Callable[[], None] | None = None

    def carries(self, topic: str) -> bool:
        """Whether ``topic`` is delivered in process."""
        return topic in self.served or topic in self.bridged

    def subscribe(self, topic: str, handler: Handler) -> None:
        """Call ``handler(cdr)`` for each message posted on ``topic`` (a served one)."""
        self.handlers[topic].append(handler)

    def post(self, topic: str, data: bytes) -> None:
        """Queue ``data`` (a message's CDR) for every subscriber of ``topic`` here."""
        for handler in self.handlers[topic]:
            self.queue.append((handler, data))
        if self.notify is not None:
            self.notify()

    def subscribers(self, topic: str) -> int:
        """How many handlers here take ``topic``."""
        return len(self.handlers.get(topic, ()))

    def drain(self, limit: int = 1 << 30) -> int:
        """Deliver up to ``limit`` queued messages, in order (with what they publish).

        Returns
        -------
        int
            How many are still queued.
        """
        q = self.queue
        while q and limit > 0:
            handler, data = q.popleft()
            handler(data)
            limit -= 1
        return len(q)


class ServedPublisher:
    """A publisher of a topic this process serves: DDS first, then the nodes here."""

    def __init__(self, pub: Any, bus: LocalBus, topic: str) -> None:
        self._pub, self._bus, self._topic = pub, bus, topic

    def publish(self, msg: Any) -> None:
        self._pub.publish(msg)
        self._bus.post(self._topic, msg if isinstance(msg, bytes) else serialize_message(msg))

    def get_subscription_count(self) -> int:
        """Readers in the graph plus subscribers in this process."""
        return int(self._pub.get_subscription_count()) + self._bus.subscribers(self._topic)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pub, name)


class LocalSubscription:
    """What ``create_subscription`` returns for a topic fed in process."""

    def __init__(self, node: Node, topic: str) -> None:
        self._node, self.topic_name = node, topic

    def get_publisher_count(self) -> int:
        """The topic's publishers in the graph (this process's among them)."""
        return int(self._node.count_publishers(self.topic_name))


class Waker:
    """The future the executor waits on now; :meth:`wake` ends the wait early."""

    def __init__(self) -> None:
        self.future: Future | None = None

    def wait(self) -> Future:
        # A fresh future each time: this executor keeps a done-callback on it per call.
        self.future = Future()
        return self.future

    def wake(self) -> None:
        f = self.future
        if f is not None and not f.done():
            f.set_result(None)


#: The process's bus: None (every topic on DDS) unless the composed container installed one.
BUS: LocalBus | None = None


def install(served: Iterable[str], bridged: Iterable[str] = ()) -> LocalBus:
    """Make the nodes created from now on deliver ``served`` (and ``bridged``, see
    :func:`bridge`) in process."""
    global BUS
    BUS = LocalBus(served, bridged)
    return BUS


def bridge(node: Node, msg_types: dict[str, Any], qos: Any) -> list[Any]:
    """One raw DDS reader per bridged topic of :data:`BUS`, on ``node``, posting each
    message to the nodes here (none without subscribers); the subscriptions."""
    bus = BUS
    if bus is None:
        return []
    subs = []
    for topic in sorted(bus.bridged):
        if bus.subscribers(topic):
            subs.append(Node.create_subscription(  # (rclpy's own: not fed from the bus)
                node, msg_types[topic], topic, functools.partial(bus.post, topic), qos,
                raw=True))
    return subs
