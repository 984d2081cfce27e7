"""Deploy what was learned: a trial's trajectory, as sent to the arm's JointTrajectoryController,
written as the message's YAML (``ros2 topic pub`` takes it) and as CSV.

A trajectory-interface run records, in every trial bag, the very ``JointTrajectory`` it
sent on ``hardware.trajectory_topic``. Exported with ``header.stamp`` zero (the JTC starts
it when it arrives) and every point ``lead_in`` later (3 s: before the first point a JTC
moves the arm from where it is to that point, so the replay starts with a smooth move to
the run-up's start), it replays that trial with no ilc_ros running::

    ros2 topic pub --once /arm_controller/joint_trajectory \\
        trajectory_msgs/msg/JointTrajectory "$(cat trial_0004.yaml)"

The CSV holds the points exactly as sent (times from the trajectory's stamp, no lead-in),
one row per point: ``time_from_start_s`` and, per joint, position [rad],
velocity [rad/s], acceleration [rad/s²] (and effort [N·m] when the points carry it).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ilc_ros.core.protocol.jtc_plan import Points
from ilc_ros.recording.bag import OpenBag
from ilc_ros.recording.catalog import list_trial_bags, trial_index_of
from ilc_ros.recording.layout import BagError
from ilc_ros.recording.summary import atomic_write_bytes

__all__ = ["best_trial", "sent_trajectory", "csv_text", "export_trial"]


def best_trial(run_dir: Path) -> int | None:
    """The trial with the smallest worst-joint RMSE that was not aborted (summary.json)."""
    try:
        trials = json.loads((Path(run_dir) / "summary.json").read_text())["trials"]
    except (OSError, ValueError, KeyError):
        return None
    ok = [t for t in trials if t.get("status") != "aborted"
          and all(np.isfinite(t.get("rmse", [np.nan])))]
    return int(min(ok, key=lambda t: max(t["rmse"]))["index"]) if ok else None


def sent_trajectory(bag: Path) -> tuple[Points, list[str], str]:
    """The trial's trajectory from its bag: points (columns in the bag's joint order), the
    joint names and the topic it went out on.

    Raises
    ------
    BagError
        No trajectory topic in the bag's configuration, or no trial trajectory on it.
    """
    from ilc_ros.transport.joint_trajectory import points_from_msg

    probe = OpenBag(Path(bag), ())
    topic = str(probe.config.get("hardware", {}).get("trajectory_topic", ""))
    if not topic or probe.counts.get(topic, 0) == 0:
        raise BagError(f"{bag}: no trajectory recorded (hardware.trajectory_topic "
                       f"{topic or 'not set'}); was this a trajectory-interface run?")
    b = OpenBag(Path(bag), (topic,))
    trials = [m for _, m in b.msgs(topic) if len(m.points) > 1]  # a hold has one point
    if not trials:
        raise BagError(f"{bag}: {topic} holds no trial trajectory")
    msg = trials[0]
    joints = [str(j) for j in msg.joint_names]
    return points_from_msg(msg, joints), joints, topic


def csv_text(p: Points, joints: list[str]) -> str:
    """The CSV form of ``p`` (see the module notes); floats written exactly (repr)."""
    cols = [("pos", p.q), ("vel", p.qd), ("acc", p.qdd), ("eff", p.effort)]
    head = ["time_from_start_s"] + [f"{c}_{j}" for c, a in cols if a is not None
                                    for j in joints]
    lines = [",".join(head)]
    for i, t in enumerate(p.t_ns.tolist()):
        row = [repr(t * 1e-9)] + [repr(float(x)) for _, a in cols if a is not None
                                  for x in a[i]]
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def export_trial(run_dir: Path, trial: int | None = None, out_dir: Path | None = None,
                 lead_in: float = 3.0) -> tuple[Path, Path, str]:
    """Write trial ``trial``'s trajectory (default: the best one) as YAML and CSV.

    ``lead_in`` [s] delays every point of the YAML (see the module notes).

    Returns
    -------
    yaml_path, csv_path : Path
    topic : str

    Raises
    ------
    BagError
        No such trial bag, or it holds no trajectory.
    """
    from ilc_ros.transport.joint_trajectory import points_msg, to_yaml

    bags = {trial_index_of(b): b for b in list_trial_bags(Path(run_dir))}
    k = trial if trial is not None else best_trial(run_dir)
    if k is None:
        k = max((i for i in bags if i is not None), default=None)
    if k is None or k not in bags:
        raise BagError(f"{run_dir}: no bag for trial {k} (bags: {sorted(map(str, bags))})")
    p, joints, topic = sent_trajectory(bags[k])
    shift = round(lead_in * 1e9)  # stamp 0: start now, after the JTC's move to point 0
    replay = Points(0, p.t_ns + shift, p.q, p.qd, p.qdd, p.effort, "trial")
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "export"
    out.mkdir(parents=True, exist_ok=True)
    y, c = out / f"trial_{k:04d}.yaml", out / f"trial_{k:04d}.csv"
    atomic_write_bytes(y, to_yaml(points_msg(replay, joints)).encode())
    atomic_write_bytes(c, csv_text(p, joints).encode())
    return y, c, topic
