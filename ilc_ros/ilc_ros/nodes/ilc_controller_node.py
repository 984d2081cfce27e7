"""Learned-feedforward node (paper eq. 8, the robust or the model law).

Plays the memory the manager sent on ``/ilc/feedforward`` sample by sample on
``/ilc/effort/learning``, records the feedback on ``/ilc/effort/feedback``, and when
the manager ends the trial applies the learning law and publishes the result on
``/ilc/feedforward_next``. The manager owns the memory (stores it, rolls it back).
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros.core.checks import FloatArray, array_crc
from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.errors import IlcError
from ilc_ros.core.filters import fill_gaps
from ilc_ros.core.laws.learning import LearningLaw
from ilc_ros.core.sim.experiment import build_law
from ilc_ros.core.trial import TrialClock, nearest_index
from ilc_ros.nodes._common import LATCHED_QOS, STATE_QOS, run
from ilc_ros.nodes._follower import FeedforwardFollower
from ilc_ros.transport import topics
from ilc_ros.transport.messages import feedforward_from_msg, feedforward_msg
from ilc_ros.transport.protocol import Abort, End, Event, Learned, Prepare, Start, to_msg

#: After the end event, wait this long [s] for the last sample's feedback (what follows
#: it in stamp order is then in); on hardware the last grid sample may never be answered.
STRAGGLER_WAIT = 2.0


class IlcControllerNode(FeedforwardFollower):
    """Feedforward ``tau_ilc`` and the update of ``learning.*``."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("ilc_controller", topics.EFFORT_ILC, **kwargs)
        self.law: LearningLaw = build_law(self.cfg)
        self.jmap = JointMap(self.joints)
        self.memory: FloatArray | None = None
        self.fb: FloatArray | None = None
        self.ending: tuple[int, float] | None = None
        self.ff_msg: Float64MultiArray | None = None
        self.next_pub = self.create_publisher(Float64MultiArray, topics.FEEDFORWARD_NEXT,
                                              LATCHED_QOS)
        self.create_subscription(Float64MultiArray, topics.FEEDFORWARD, self.on_feedforward,
                                 LATCHED_QOS)
        # raw=True: the stamp (and the feedback's efforts) read straight from the CDR.
        for topic, cb in ((topics.JOINT_STATES, self.on_state),
                          (topics.EFFORT_FB, self.on_feedback)):
            sub = self.create_subscription(JointState, topic, cb, STATE_QOS, raw=True)
            self.link(topic, sub.get_publisher_count)
        self.create_timer(0.05, self._check_end, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_feedforward(self, msg: Float64MultiArray) -> None:
        self.ff_msg = msg
        self.try_ready()

    def on_trial_event(self, ev: Event) -> None:
        if isinstance(ev, Start):
            self.answer_first(ev, self.memory)
        elif isinstance(ev, End) and self.trial is not None and ev.trial == self.trial.trial:
            if ev.status not in ("aborted", "homing"):
                self.ending = (self.trial.trial, time.monotonic())
                self._check_end()
        else:
            super().on_trial_event(ev)

    def accept(self, ev: Prepare, tr: TrialClock) -> bool:
        if self.ff_msg is None:
            return False
        memory = feedforward_from_msg(self.ff_msg)
        if array_crc(memory) != ev.feedforward_crc:
            return False  # an older memory; the one announced is still on its way
        if memory.shape != tr.ref.q.shape:
            raise IlcError(f"feedforward {memory.shape} does not fit the grid {tr.ref.q.shape}")
        self.memory = memory
        self.fb = np.full_like(memory, np.nan)
        self.ending = None
        return True

    def on_state(self, data: bytes) -> None:
        if self.memory is not None:
            self.answer(data, self.memory)

    def on_feedback(self, data: bytes) -> None:
        tr, fb = self.trial, self.fb
        if tr is None or fb is None:
            return
        try:
            msg = self.cdr.parse(data)
            loc = tr.locate(msg.ns)
            if loc is None:
                return
            # an off-grid rate's sample goes to the nearest grid sample
            fb[nearest_index(loc, fb.shape[0])] = self.jmap.take(msg.name, msg.effort, "effort")
        except IlcError as exc:
            self.reject(topics.EFFORT_FB, exc)
        if self.ending is not None and not np.isnan(fb[-1, 0]):
            self._check_end()

    def _check_end(self) -> None:
        if self.ending is None or self.fb is None or self.memory is None:
            return
        trial, since = self.ending
        # The last sample's feedback is in: PD answers in stamp order on a reliable topic,
        # so nothing older is still on its way; a real-time trial's gaps are samples the
        # plant skipped, which no wait would bring.
        complete = not np.isnan(self.fb[-1]).any()
        waited = time.monotonic() - since
        if not complete and waited < STRAGGLER_WAIT:
            return
        self.ending = None
        try:
            fb, missing = fill_gaps(self.fb)
            nxt = self.law.update(self.memory, fb)
        except IlcError as exc:
            self.get_logger().error(f"trial {trial}: no update: {exc}")
            self.events.publish(to_msg(Abort(trial, reason=f"ilc update: {exc}")))
            return
        if missing:
            self.get_logger().warn(f"trial {trial}: {missing} feedback samples interpolated")
        self.next_pub.publish(feedforward_msg(nxt))
        self.events.publish(to_msg(Learned(trial, crc=array_crc(nxt), missing=missing)))


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros ilc_controller_node``."""
    run(IlcControllerNode)
