"""PD feedback node: ``tau_pd = Kp e + Kd ė`` (paper eqs. 5-7) for every joint-state sample.

Subscribes ``/joint_states`` and ``/ilc/reference``; publishes ``/ilc/effort/feedback``
stamped with the sample it answers. This is the critical path: plant -> PD -> mixer.
"""

from __future__ import annotations

from sensor_msgs.msg import JointState

from ilc_ros.core.errors import IlcError
from ilc_ros.core.sim.experiment import build_envelope, build_model, build_pd
from ilc_ros.core.trial import TrialClock
from ilc_ros.nodes._common import STATE_QOS, run
from ilc_ros.nodes._follower import TrialFollower
from ilc_ros.transport import topics
from ilc_ros.transport.protocol import Abort, Event, Prepare, Start, to_msg


class PdControllerNode(TrialFollower):
    """The PD feedback of ``controller.*`` (``core.control.controllers.PDController``)."""

    def __init__(self, **kwargs: object) -> None:
        # readers: the mixer and the ILC node (which learns from the feedback)
        super().__init__("pd_controller", topics.EFFORT_FB, readers=2, **kwargs)
        self.pd = build_pd(self.cfg)
        model = build_model(self.cfg)
        self.guard = self.state_guard(model)
        self.envelope = build_envelope(self.cfg, model)
        self.tripped = -1  # start stamp of the phase the envelope aborted [ns]
        self.homing = False
        # Hardware: the phase whose 'start' was heard [ns]. Its samples are not answered or
        # checked before: a trial announced again (its followers were late) never starts,
        # and its envelope must not trip on the arm the mixer holds meanwhile.
        self.started = -1
        # raw=True: admit_state parses the CDR in a third of rclpy's time.
        sub = self.create_subscription(JointState, topics.JOINT_STATES, self.on_state,
                                       STATE_QOS, raw=True)
        self.link(topics.JOINT_STATES, sub.get_publisher_count)

    def on_trial_event(self, ev: Event) -> None:
        if isinstance(ev, Start):
            self.started = ev.start_ns
        else:
            super().on_trial_event(ev)

    def accept(self, ev: Prepare, tr: TrialClock) -> bool:
        self.homing = ev.homing
        self.pd.reset(tr.ref.qd[0])
        return True

    def on_state(self, data: bytes) -> None:
        tr = self.trial
        if tr is None:
            return
        # Guard first: a malformed sample is counted whatever its stamp says (a stamp from
        # before the trial used to make it merely ignored, so under load PD counted only
        # 80 % of the fuzzer's messages).
        state = self.admit_state(self.guard, data, velocity=self.pd.velocity == "measured")
        if state is None:
            return
        ns, q, v = state
        loc = tr.locate(ns)
        if loc is None or self.tripped == tr.start_ns or \
                (self.mode == "hardware" and self.started != tr.start_ns):
            return  # outside the trial, aborted or not started (the mixer holds the arm)
        try:
            i, frac = loc
            q_des = tr.row(tr.ref.q, i, frac)
            if (why := self.envelope.check(q_des, q, limits=not self.homing)) is not None:
                self._trip(tr, f"sample {i}: {why}")
                return
            tau = self.pd.command(q_des, tr.row(tr.ref.qd, i, frac), q,
                                  q if v is None else v, tr.time(ns))
        except IlcError as exc:
            self.reject(topics.JOINT_STATES, exc)
            return
        self.pub.publish(self.out.effort(ns, tau))

    def _trip(self, tr: TrialClock, why: str) -> None:
        # The same check at the same sample as the offline loop (Experiment.run_trial).
        self.tripped = tr.start_ns
        what = "homing of trial" if self.homing else "trial"
        self.get_logger().error(f"{what} {tr.trial} aborted: {why}")
        self.events.publish(to_msg(Abort(tr.trial, reason=why, source=self.get_name(),
                                         homing=self.homing)))


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros pd_controller_node``."""
    run(PdControllerNode)
