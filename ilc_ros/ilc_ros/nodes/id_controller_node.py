"""Inverse-dynamics feedforward node (paper eq. 4).

On each trial's reference it computes ``tau_id = rnea(q_d, q̇_d, q̈_d)`` on the whole grid
with the nominal model (feedforward depends on trial time only); per
``/joint_states`` sample it publishes the row for that stamp on
``/ilc/effort/inverse_dynamics``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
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
from ilc_ros.core.checks import FloatArray
from ilc_ros.core.controllers import inverse_dynamics_table
from ilc_ros.core.errors import IlcError
from ilc_ros.core.experiment import build_model
from ilc_ros.nodes._common import EVENT_QOS, LATCHED_QOS, STATE_QOS, IlcNode, run
from ilc_ros.nodes._trial import FeedforwardPacer, TrialClock


class IdControllerNode(IlcNode):
    """Feedforward ``tau_id`` from ``robot.urdf`` (the nominal model)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("id_controller", [], **kwargs)
        self.cfg["config_dir"] = str(Path.cwd())
        self.model = build_model(self.cfg)
        self.trial: TrialClock | None = None
        self.table: FloatArray | None = None
        self.pending: dict[str, Any] | None = None
        self.ref_msg: JointTrajectory | None = None
        self.out = JointStateWriter(self.joints)
        self.ahead = self.mode != "hardware"  # hardware stamps are not on a known grid
        self.pacer = FeedforwardPacer(self.ahead)
        self.first_sent = -1
        self.pub = self.create_publisher(JointState, topics.EFFORT_ID, STATE_QOS)
        self.events = self.create_publisher(String, topics.EVENTS, EVENT_QOS)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference,
                                 LATCHED_QOS)
        self.create_subscription(String, topics.EVENTS, self.on_event, EVENT_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, STATE_QOS)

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
        elif ev["event"] == "start":
            self._publish_first(ev)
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
            # The same table for the same reference: reuse it across trials.
            old = self.trial.ref if self.trial is not None else None
            if self.table is None or old is None or not all(
                    np.array_equal(a, b) for a, b in
                    ((old.q, ref.q), (old.qd, ref.qd), (old.qdd, ref.qdd))):
                self.table = inverse_dynamics_table(self.model, ref)
        except IlcError as exc:
            self.get_logger().error(f"bad reference for trial {ev['trial']}: {exc}")
            return
        self.trial = TrialClock(int(ev["trial"]), start, period, ref)
        self.pending = None
        self.events.publish(event_msg("ready", self.trial.trial, node=self.get_name()))

    def on_state(self, msg: JointState) -> None:
        tr, table = self.trial, self.table
        if tr is None or table is None:
            return
        for t in self.pacer.targets(tr, stamp_ns(msg.header.stamp)):
            i, frac = tr.locate(t) or (0, 0.0)  # inside the trial: targets() checked
            self.pub.publish(self.out.effort(t, tr.row(table, i, frac)))

    def _publish_first(self, ev: dict[str, Any]) -> None:
        tr, table = self.trial, self.table
        if self.ahead and tr is not None and table is not None and ev["trial"] == tr.trial \
                and self.first_sent != tr.trial:
            self.first_sent = tr.trial  # a repeated start must not repeat sample 0
            self.pacer.started()
            self.pub.publish(self.out.effort(tr.start_ns, table[0]))


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros id_controller_node``."""
    run(IdControllerNode)
