"""The report's figure of a trajectory run: the learned reference correction.

Such a run (``hardware.interface: trajectory``, position or position and effort command
interfaces) learns ``dq`` [rad] with ``q_ref = q_d + dq``, not a torque (with effort the
points carry tau_ID besides); its memory is plotted in mrad.
"""

from __future__ import annotations

from matplotlib.figure import Figure

from ilc_ros.recording import TrialRecord

__all__ = ["fig_reference_correction"]


def fig_reference_correction(last: TrialRecord, k_last: int) -> Figure:
    """dq played in trial ``k_last`` and learned after it, per joint [mrad]."""
    n = last.n_joints
    fig = Figure(figsize=(10.0, 2.2 * n + 0.8), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        for ff, style, label in ((last.feedforward_next, "-", f"after trial {k_last} (next)"),
                                 (last.feedforward_used, "r-", f"played in trial {k_last}")):
            if ff is not None:
                ax.plot(last.t, 1e3 * ff[:, j], style, lw=1.2, label=label)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{last.joints[j]} dq [mrad]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=2, fontsize=9,
                   frameon=False)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(f"Learned reference correction dq (q_ref = q_d + dq) of trial {k_last}")
    return fig
