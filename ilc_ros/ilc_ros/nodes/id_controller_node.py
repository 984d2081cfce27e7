"""Inverse-dynamics feedforward node (paper eq. 4).

On each trial's reference it computes ``tau_id = rnea(q_d, q̇_d, q̈_d)`` on the whole grid
with the nominal model (feedforward depends on trial time only); per
``/joint_states`` sample it publishes the row for that stamp on
``/ilc/effort/inverse_dynamics``.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.sim.experiment import build_model, id_table
from ilc_ros.core.trajectory import ReferenceTable
from ilc_ros.core.trial import TrialClock
from ilc_ros.nodes._common import STATE_QOS, run
from ilc_ros.nodes._follower import FeedforwardFollower
from ilc_ros.transport import topics
from ilc_ros.transport.protocol import Event, Prepare, Start


class IdControllerNode(FeedforwardFollower):
    """Feedforward ``tau_id`` from ``robot.urdf`` (the nominal model)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("id_controller", topics.EFFORT_ID, **kwargs)
        self.model = build_model(self.cfg)
        self.table: FloatArray | None = None
        self.tables: list[tuple[ReferenceTable, FloatArray]] = []
        sub = self.create_subscription(JointState, topics.JOINT_STATES, self.on_state,
                                       STATE_QOS, raw=True)
        self.link(topics.JOINT_STATES, sub.get_publisher_count)

    def on_trial_event(self, ev: Event) -> None:
        if isinstance(ev, Start):
            self.answer_first(ev, self.table)
        else:
            super().on_trial_event(ev)

    def accept(self, ev: Prepare, tr: TrialClock) -> bool:
        # The same table for the same reference: the last two are kept, so a trial's
        # outlives the homing move between trials (4000 RNEA calls, tens of ms, at every
        # trial's start otherwise, while its start stamp draws near).
        for ref, table in self.tables:
            if all(np.array_equal(a, b) for a, b in
                   ((ref.q, tr.ref.q), (ref.qd, tr.ref.qd), (ref.qdd, tr.ref.qdd))):
                self.table = table
                return True
        self.table = id_table(self.cfg, self.model, tr.ref)
        self.tables = [*self.tables[-1:], (tr.ref, self.table)]
        return True

    def on_state(self, data: bytes) -> None:
        if self.table is not None:
            self.answer(data, self.table)


def main(args: list[str] | None = None) -> None:
    """``ros2 run ilc_ros id_controller_node``."""
    run(IdControllerNode)
