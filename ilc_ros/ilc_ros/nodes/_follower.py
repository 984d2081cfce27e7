"""The ROS side of the controllers' trial handshake (``prepare`` -> ``ready``).

The rule is :class:`~ilc_ros.core.trial.Handshake`'s; here the reference is parsed, the
node set up for the candidate trial (:meth:`TrialFollower.accept`) and ``ready`` sent.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcError
from ilc_ros.core.trial import FeedforwardPacer, Handshake, TrialClock, unmatched
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode
from ilc_ros.transport import topics
from ilc_ros.transport.cdr import JointStateWriter, cdr_stamp_ns
from ilc_ros.transport.messages import reference_from_msg
from ilc_ros.transport.protocol import Event, Prepare, Ready, Start, parse_event, to_msg

__all__ = ["TrialFollower", "FeedforwardFollower"]


class TrialFollower(IlcNode):
    """An :class:`IlcNode` that follows the manager's trials (ID, PD and ILC nodes).

    It publishes its contribution (``self.pub``, written with ``self.out``) on
    ``effort_topic`` and trial events on ``self.events``, and hears the reference and
    the events; a subclass implements :meth:`on_trial_event` (``prepare`` is handled
    here) and subscribes ``/joint_states`` itself, registering it with :meth:`link`.
    ``readers``: the nodes that must hear the contribution (the mixer, for PD the ILC too).
    """

    def __init__(self, name: str, effort_topic: str,
                 readers: int = 1, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.handshake = Handshake()
        self.out = JointStateWriter(self.joints)
        self.pub = self.create_publisher(JointState, effort_topic, STATE_QOS)
        self.links: list[tuple[str, Callable[[], int], int]] = []
        self.link(effort_topic, self.pub.get_subscription_count, readers)
        self.steady_timer(0.05, self._retry)  # a link may come up with no message
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference,
                                 LATCHED_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)

    @property
    def trial(self) -> TrialClock | None:
        """The trial this node is ready for (or running)."""
        return self.handshake.trial

    def link(self, topic: str, matched: Callable[[], int], needed: int = 1) -> None:
        """A per-sample link that must be connected before ``ready``: ``matched()`` of
        ``needed`` endpoints (see :func:`~ilc_ros.core.trial.unmatched`)."""
        self.links.append((topic, matched, needed))

    def _retry(self) -> None:
        if self.handshake.pending is not None:
            self.try_ready()

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if isinstance(ev, Prepare):
            if self.handshake.prepare(ev):
                self.events.publish(to_msg(Ready(ev.trial, node=self.get_name())))
            else:
                self.try_ready()
        else:
            self.on_trial_event(ev)

    def on_trial_event(self, ev: Event) -> None:
        """Any event but ``prepare``; ``shutdown`` ends the node."""
        if ev.KIND == "shutdown":
            self.finish(0)

    def accept(self, ev: Prepare, tr: TrialClock) -> bool:
        """Set the node up for trial ``tr``; False to wait for more input.

        Raises
        ------
        IlcError
            The trial's input is unusable: logged, and no ``ready`` is sent.
        """
        return True

    def on_reference(self, msg: JointTrajectory) -> None:
        try:
            self.handshake.offer_reference(*reference_from_msg(msg, self.joints))
        except IlcError as exc:
            self.handshake.reference = None  # no trial starts on a reference it cannot read
            self.get_logger().error(f"bad {topics.REFERENCE}: {exc}")
            return
        self.try_ready()

    def try_ready(self) -> None:
        pending = self.handshake.pending
        missing = unmatched([(t, f(), n) for t, f, n in self.links]) if pending else []
        if missing:
            self.get_logger().info(f"trial {getattr(pending, 'trial', -1)}: waiting for "
                                   f"{', '.join(missing)}", throttle_duration_sec=1.0)
        try:
            found = self.handshake.candidate(linked=not missing)
            if found is None:
                return
            ev, tr = found
            if not isinstance(ev, Prepare) or not self.accept(ev, tr):
                return
        except IlcError as exc:
            self.get_logger().error(f"bad input for trial {getattr(pending, 'trial', -1)}: "
                                    f"{exc}")
            return
        self.handshake.confirm(tr)
        self.events.publish(to_msg(Ready(tr.trial, node=self.get_name())))


class FeedforwardFollower(TrialFollower):
    """A :class:`TrialFollower` whose contribution is a table on the trial's grid.

    The ID and ILC nodes: feedforward depends on trial time only, so a sample is answered
    with the table's row for the stamps :class:`~ilc_ros.core.trial.FeedforwardPacer`
    names (the next one on the simulated grid), and sample 0 at ``start``.
    """

    def __init__(self, name: str, effort_topic: str,
                 **kwargs: Any) -> None:
        super().__init__(name, effort_topic, **kwargs)
        # Hardware stamps are not on a known grid: answer each sample itself there.
        self.pacer = FeedforwardPacer(self.mode != "hardware")
        self.first_sent = -1

    def answer(self, data: bytes, table: FloatArray) -> None:
        """Publish ``table`` (N, n) [N·m] at the stamps a ``/joint_states`` asks for.

        ``data`` is the sample's CDR (a ``raw=True`` subscription): only its stamp is
        read, so the message is never deserialised (13 µs a sample saved, measured).
        """
        tr = self.trial
        if tr is None:
            return
        try:
            ns = cdr_stamp_ns(data)
        except IlcError:
            return  # no stamp, nothing to answer; PD and the mixer count such a sample
        for t in self.pacer.targets(tr, ns):
            loc = tr.locate(t)
            if loc is not None:
                self.pub.publish(self.out.effort(t, tr.row(table, *loc)))

    def answer_first(self, ev: Start, table: FloatArray | None) -> None:
        """At ``start`` on the simulated grid: sample 0, once per trial."""
        tr = self.trial
        if self.pacer.ahead and tr is not None and table is not None \
                and ev.trial == tr.trial and self.first_sent != tr.trial:
            self.first_sent = tr.trial  # a repeated start must not repeat sample 0
            self.pacer.started(tr.start_ns)
            self.pub.publish(self.out.effort(tr.start_ns, table[0]))
