"""PD feedback node: ``tau_pd = Kp e + Kd ė`` (paper eqs. 5-7) for every joint-state sample.

Subscribes ``/joint_states`` and ``/ilc/reference``; publishes ``/ilc/effort/feedback``
stamped with the sample it answers. This is the critical path: plant -> PD -> mixer.
"""

from __future__ import annotations

from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import topics
from ilc_ros.conversions import (
    JointStateWriter,
    event_msg,
    parse_event,
    reference_table,
    stamp_ns,
)
from ilc_ros.core.errors import IlcError
from ilc_ros.core.experiment import build_envelope, build_model, build_pd
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.nodes._trial import TrialClock


class PdControllerNode(IlcNode):
    """The PD feedback of ``controller.*``; see :class:`ilc_ros.core.controllers.PDController`."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("pd_controller", ["controller", "safety"], **kwargs)
        self.pd = build_pd(self.cfg)
        model = build_model(self.cfg)
        self.guard = self.state_guard(model)
        self.envelope = build_envelope(self.cfg, model)
        self.tripped = -1  # start stamp of the phase the envelope aborted [ns]
        self.homing = False
        self.trial: TrialClock | None = None
        self.pending: dict[str, Any] | None = None
        self.out = JointStateWriter(self.joints)
        self.pub = self.create_publisher(JointState, topics.EFFORT_FB, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference,
                                 LATCHED_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, STATE_QOS)
        self.ref_msg: JointTrajectory | None = None

    def on_reference(self, msg: JointTrajectory) -> None:
        self.ref_msg = msg
        self._try_ready()

    def on_event(self, msg: String) -> None:
        ev = parse_event(msg)
        if ev["event"] == "prepare":
            if self._is_current(ev):  # a repeat: the answer was lost, not the state
                self.events.publish(event_msg("ready", ev["trial"], node=self.get_name()))
                return
            self.pending = ev
            self._try_ready()
        elif ev["event"] == "shutdown":
            self.finish(0)

    def _is_current(self, ev: dict[str, Any]) -> bool:
        return self.trial is not None and self.pending is None and self.trial.matches(ev)

    def _try_ready(self) -> None:
        ev, msg = self.pending, self.ref_msg
        if ev is None or msg is None or stamp_ns(msg.header.stamp) != ev["start_ns"]:
            return
        try:
            period = int(ev["period_ns"])
            start, ref = reference_table(msg, self.joints, int(ev["n_samples"]), period)
        except IlcError as exc:
            self.get_logger().error(f"bad reference for trial {ev['trial']}: {exc}")
            return
        self.trial = TrialClock(int(ev["trial"]), start, period, ref)
        self.homing = bool(ev.get("homing", False))
        self.pd.reset(ref.qd[0])
        self.pending = None
        self.events.publish(event_msg("ready", self.trial.trial, node=self.get_name()))

    def on_state(self, msg: JointState) -> None:
        tr = self.trial
        if tr is None:
            return
        loc = tr.locate(stamp_ns(msg.header.stamp))
        if loc is None:
            return
        if self.tripped == tr.start_ns:
            return  # aborted: the mixer holds the arm
        try:
            ns, q, v = self.guard.take(msg, velocity=self.pd.velocity == "measured")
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
        self.events.publish(event_msg("abort", tr.trial, reason=why, source=self.get_name(),
                                      homing=self.homing))


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros pd_controller_node``."""
    run(PdControllerNode)
