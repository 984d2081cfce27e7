"""The trial handshake the three controller nodes share: ``prepare`` -> ``ready``.

A controller keeps the latest (latched) reference and the pending ``prepare``. Once both
describe the same trial it builds the trial's :class:`~ilc_ros.nodes._trial.TrialClock`,
lets the node set itself up for it (:meth:`TrialFollower.accept`) and answers ``ready``.
A repeated ``prepare`` for the trial it is ready for is answered again: the answer was
lost, not the state.
"""

from __future__ import annotations

from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import topics
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcError
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode
from ilc_ros.nodes._trial import FeedforwardPacer, TrialClock
from ilc_ros.transport.cdr import JointStateWriter, cdr_stamp_ns
from ilc_ros.transport.messages import reference_table, stamp_ns
from ilc_ros.transport.protocol import event_msg

__all__ = ["TrialFollower", "FeedforwardFollower"]


class TrialFollower(IlcNode):
    """An :class:`IlcNode` that follows the manager's trials (ID, PD and ILC nodes).

    It publishes its contribution (``self.pub``, written with ``self.out``) on
    ``effort_topic`` and trial events on ``self.events``, and hears the reference and
    the events; a subclass implements :meth:`on_event`, passing ``prepare`` to
    :meth:`follow_prepare`, and subscribes ``/joint_states`` itself.
    """

    def __init__(self, name: str, sections: list[str], effort_topic: str,
                 **kwargs: Any) -> None:
        super().__init__(name, sections, **kwargs)
        self.trial: TrialClock | None = None
        self.pending: dict[str, Any] | None = None
        self.ref_msg: JointTrajectory | None = None
        self.out = JointStateWriter(self.joints)
        self.pub = self.create_publisher(JointState, effort_topic, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference,
                                 LATCHED_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)

    def on_event(self, msg: String) -> None:
        """A trial event; subclasses pass ``prepare`` to :meth:`follow_prepare`."""
        raise NotImplementedError

    def accept(self, ev: dict[str, Any], tr: TrialClock) -> bool:
        """Set the node up for trial ``tr``; False to wait for more input.

        Raises
        ------
        IlcError
            The trial's input is unusable: logged, and no ``ready`` is sent.
        """
        return True

    def on_reference(self, msg: JointTrajectory) -> None:
        self.ref_msg = msg
        self.try_ready()

    def follow_prepare(self, ev: dict[str, Any]) -> None:
        tr = self.trial
        if tr is not None and self.pending is None and tr.matches(ev):
            self.events.publish(event_msg("ready", ev["trial"], node=self.get_name()))
            return
        self.pending = ev
        self.try_ready()

    def try_ready(self) -> None:
        ev, msg = self.pending, self.ref_msg
        if ev is None or msg is None or stamp_ns(msg.header.stamp) != ev["start_ns"]:
            return
        try:
            period = int(ev["period_ns"])
            start, ref = reference_table(msg, self.joints, int(ev["n_samples"]), period)
            tr = TrialClock(int(ev["trial"]), start, period, ref)
            if not self.accept(ev, tr):
                return
        except IlcError as exc:
            self.get_logger().error(f"bad input for trial {ev['trial']}: {exc}")
            return
        self.trial, self.pending = tr, None
        self.events.publish(event_msg("ready", tr.trial, node=self.get_name()))


class FeedforwardFollower(TrialFollower):
    """A :class:`TrialFollower` whose contribution is a table on the trial's grid.

    The ID and ILC nodes: feedforward depends on trial time only, so a sample is answered
    with the table's row for the stamps :class:`~ilc_ros.nodes._trial.FeedforwardPacer`
    names (the next one on the simulated grid), and sample 0 at ``start``.
    """

    def __init__(self, name: str, sections: list[str], effort_topic: str,
                 **kwargs: Any) -> None:
        super().__init__(name, sections, effort_topic, **kwargs)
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

    def answer_first(self, ev: dict[str, Any], table: FloatArray | None) -> None:
        """At ``start`` on the simulated grid: sample 0, once per trial."""
        tr = self.trial
        if self.pacer.ahead and tr is not None and table is not None \
                and ev["trial"] == tr.trial and self.first_sent != tr.trial:
            self.first_sent = tr.trial  # a repeated start must not repeat sample 0
            self.pacer.started(tr.start_ns)
            self.pub.publish(self.out.effort(tr.start_ns, table[0]))
