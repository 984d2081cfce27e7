"""In-process delivery (``ilc_ros.nodes._local``): order, no recursion, counts, bytes."""

from __future__ import annotations

from ilc_ros.nodes._local import LocalBus, ServedPublisher
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray


def test_messages_are_delivered_in_the_order_posted_and_not_recursively() -> None:
    bus = LocalBus(["/a", "/b"])
    seen: list[tuple[str, bytes]] = []
    depth = [0]

    def on_a(data: bytes) -> None:
        depth[0] += 1
        assert depth[0] == 1  # a post inside a handler is queued, not run inside it
        seen.append(("a", data))
        bus.post("/b", data + b"!")
        depth[0] -= 1

    bus.subscribe("/a", on_a)
    bus.subscribe("/b", lambda d: seen.append(("b1", d)))
    bus.subscribe("/b", lambda d: seen.append(("b2", d)))
    bus.post("/a", b"x")
    bus.post("/b", b"y")
    assert bus.drain() == 0
    # /a's answer comes after what was queued before it
    assert seen == [("a", b"x"), ("b1", b"y"), ("b2", b"y"), ("b1", b"x!"), ("b2", b"x!")]


def test_drain_stops_at_its_limit_and_says_what_is_left() -> None:
    bus = LocalBus(["/a"])
    got: list[bytes] = []
    bus.subscribe("/a", got.append)
    for k in range(5):
        bus.post("/a", bytes([k]))
    assert bus.drain(limit=2) == 3 and got == [b"\x00", b"\x01"]
    assert bus.drain() == 0 and len(got) == 5


def test_a_post_notifies_and_only_served_topics_are_carried() -> None:
    bus = LocalBus(["/a"])
    calls = []
    bus.notify = lambda: calls.append(1)
    bus.post("/a", b"")  # nobody subscribed: nothing queued, but the wait still ends
    assert calls == [1] and not bus.queue
    assert bus.carries("/a") and not bus.carries("/b")
    assert bus.subscribers("/a") == 0 and bus.subscribers("/b") == 0


class _FakePublisher:
    def __init__(self) -> None:
        self.sent: list[object] = []

    def publish(self, msg: object) -> None:
        self.sent.append(msg)

    def get_subscription_count(self) -> int:
        return 2

    topic_name = "/a"


def test_a_served_publisher_publishes_on_dds_and_posts_the_cdr() -> None:
    bus = LocalBus(["/a"])
    got: list[bytes] = []
    bus.subscribe("/a", got.append)
    pub = ServedPublisher(_FakePublisher(), bus, "/a")
    msg = Float64MultiArray(data=[1.0, 2.5])
    pub.publish(msg)  # a message object is serialised for the subscribers here
    pub.publish(b"\x00\x01\x00\x00")  # bytes go as they are
    bus.drain()
    assert deserialize_message(got[0], Float64MultiArray).data.tolist() == [1.0, 2.5]
    assert got[0] == serialize_message(msg) and got[1] == b"\x00\x01\x00\x00"
    assert pub.get_subscription_count() == 3  # DDS readers plus the one here
    assert pub.topic_name == "/a"  # everything else is the rclpy publisher's
