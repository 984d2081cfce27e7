"""The run report (``ilc_report RUN_DIR``): RMSE per trial from the bags alone, and figures.

Every trial's per-joint RMSE is recomputed from ``RUN_DIR/bags/trial_XXXX`` (no
``summary.json``; it is only compared against when present). Written to ``RUN_DIR/report``:

- ``rmse.csv``: trial, RMSE per joint [rad], bag status, position source;
- ``fig3_tracking.png``: the paper's Fig. 3: per joint, desired trajectory, first and last
  trial against time, each with a zoomed inset;
- ``fig4_rmse.png``: the paper's Fig. 4: RMSE per joint against iteration (log scale), with
  the paper's Table 2 values when the run is its scenario (eq. 33 on four joints);
- ``feedforward.png``: the feedforward learned by the last trial against the inverse-dynamics
  torque, per joint.

Exit codes of :func:`main`: 0 success, 1 no readable bag, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import io
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import EXIT_CONFIG, error_line, exit_code
from ilc_ros.core.metrics import PAPER_TABLE2
from ilc_ros.recording import (
    BagError,
    TrialRecord,
    bag_status,
    list_trial_bags,
    read_trial_bag,
    rmse_from_bag,
    trial_index_of,
)
from ilc_ros.recording.reader import RMSE_TOPICS, summary_rmse
from ilc_ros.recording.summary import atomic_write_bytes, is_paper_scenario, rmse_table_lines
from ilc_ros.transport import topics as tp

__all__ = ["make_report", "main", "TrialRow", "JOINT_COLOURS"]

#: Fig. 4's colours for joints 1-4 (the paper: pink, blue, red, black)
JOINT_COLOURS = ("#e75480", "#1f4fd8", "#d62728", "#000000")
_FIG3_TOPICS = (*RMSE_TOPICS, tp.FEEDFORWARD, tp.FEEDFORWARD_NEXT, tp.EFFORT_ID, tp.EFFORT_ILC)
_DPI = 150


@dataclass
class TrialRow:
    """One line of the report's table.

    Attributes
    ----------
    trial : int
    path : Path
    status : str
        The bag's status, or why it was skipped.
    rmse : (n,) ndarray [rad] or None
        None when the bag could not be read.
    """

    trial: int
    path: Path
    status: str
    rmse: FloatArray | None


def _colour(j: int) -> str:
    return JOINT_COLOURS[j] if j < len(JOINT_COLOURS) else f"C{j}"


def _widths(joints: list[str]) -> list[int]:
    """Column widths of the per-trial table: 11, or a joint's name and two spaces."""
    return [max(11, len(j) + 2) for j in joints]


def _fmt_row(values: Sequence[float] | FloatArray, widths: list[int]) -> str:
    return "".join(f"{v:>{w}.6f}" for v, w in zip(values, widths, strict=True))


def _zoom_window(t: FloatArray, q_des: FloatArray, q_first: FloatArray, first: int = 0
                 ) -> tuple[int, int]:
    """Sample range around the first trial's largest error from sample ``first`` (after the
    run-up, which is not scored): about 4 % of the trial."""
    n_s = t.shape[0]
    err = np.abs(q_first - q_des)
    err = np.where(np.isnan(err), -1.0, err)
    err[:first] = -1.0
    c = int(np.argmax(err))
    half = max(10, n_s // 50)
    lo = max(0, c - half)
    hi = min(n_s, lo + 2 * half)
    return max(0, hi - 2 * half), hi


_INSET_W, _INSET_H = 0.3, 0.46


def _inset_box(ax: Axes, t: FloatArray, ys: list[FloatArray], lo: int,
               hi: int) -> tuple[float, float, float, float]:
    """The corner of ``ax`` (axes coordinates) where an inset hides the least of the curves
    and not the zoomed window itself."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    step = max(1, t.shape[0] // 400)
    pts = [((t[::step] - x0) / (x1 - x0), (y[::step] - y0) / (y1 - y0)) for y in ys]
    win_x = ((t[lo] - x0) / (x1 - x0), (t[hi - 1] - x0) / (x1 - x0))
    best: tuple[float, tuple[float, float, float, float]] | None = None
    for bx in (0.08, 0.66):  # leave room for the inset's tick labels on the left
        for by in (0.14, 0.48):  # and for the x tick labels below
            box = (bx, by, _INSET_W, _INSET_H)
            hidden = sum(int(np.count_nonzero((px > bx) & (px < bx + _INSET_W) & (py > by)
                                              & (py < by + _INSET_H))) for px, py in pts)
            if win_x[1] > bx and win_x[0] < bx + _INSET_W:
                hidden += 10_000  # would cover what it magnifies
            if best is None or hidden < best[0]:
                best = (hidden, box)
    assert best is not None
    return best[1]


def _fig3(first: TrialRecord, last: TrialRecord, k_first: int, k_last: int,
          path: Path) -> None:
    n = first.n_joints
    height = 2.4 * n + 1.0
    fig = Figure(figsize=(10.0, height))
    fig.subplots_adjust(left=0.085, right=0.985, bottom=0.55 / height,
                        top=1.0 - 0.85 / height, hspace=0.12)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    lab_first = f"trial {k_first} (before learning)" if k_first == 0 else f"trial {k_first}"
    lab_last = f"trial {k_last} (after {k_last} iterations)"
    s = first.scored_from  # the run-up (trial.run_up), shaded, before the trajectory's t = 0
    t = first.t - first.t[s]
    for j, ax in enumerate(axes):
        if s:
            ax.axvspan(float(t[0]), 0.0, color="0.92", zorder=0,
                       label="run-up (not scored)" if j == 0 else None)
        curves = ((first.q_des[:, j], "k-", 1.8, "desired $q_d$"),
                  (first.q[:, j], "b--", 1.1, lab_first),
                  (last.q[:, j], "r-.", 1.1, lab_last))
        for y, style, lw, label in curves:
            ax.plot(t, y, style, lw=lw, label=label)
        ax.set_ylabel(f"{first.joints[j]} [rad]")
        ax.grid(alpha=0.3)
        lo, hi = _zoom_window(t, first.q_des[:, j], first.q[:, j], s)
        ins = ax.inset_axes(_inset_box(ax, t, [c[0] for c in curves], lo, hi))
        seg = slice(lo, hi)
        for y, style, lw, _ in curves:
            ins.plot(t[seg], y[seg], style, lw=lw)
        vals = np.concatenate([c[0][seg] for c in curves])
        vals = vals[np.isfinite(vals)]
        if vals.size:
            pad = 0.15 * max(float(np.ptp(vals)), 1e-6)
            ins.set_ylim(float(vals.min()) - pad, float(vals.max()) + pad)
        ins.set_xlim(t[lo], t[hi - 1])
        ins.tick_params(labelsize=7)
        ins.yaxis.set_major_locator(MaxNLocator(4))
        ins.xaxis.set_major_locator(MaxNLocator(5))
        ins.set_facecolor("white")
        ins.grid(alpha=0.3)
        ax.indicate_inset_zoom(ins, edgecolor="0.35")
    axes[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=4 if s else 3, fontsize=9,
                   frameon=False)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle("Tracking per joint: desired trajectory, first and last trial "
                 "(cf. the paper's Fig. 3)", y=1.0 - 0.12 / height, va="top")
    _save(fig, path)


def _fig4(rows: list[TrialRow], joints: list[str], path: Path, paper: bool) -> None:
    ok = [r for r in rows if r.rmse is not None]
    k = np.array([r.trial for r in ok])
    e = np.array([r.rmse for r in ok], dtype=np.float64)
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax: Axes = fig.subplots()
    for j, name in enumerate(joints):
        ax.plot(k, e[:, j], "-o", color=_colour(j), ms=4, lw=1.5, label=name)
    for j in range(min(len(joints), 4) if paper else 0):  # the paper's figures: its scenario
        ax.plot([0, 10], [PAPER_TABLE2["before"][j], PAPER_TABLE2["after_10"][j]],
                linestyle="none", marker="D", ms=7, mfc="none", mew=1.3, color=_colour(j),
                label="paper, Table 2 (k = 0, 10)" if j == 0 else None)
    ax.set_yscale("log")
    ax.set_xlabel("iteration (trial index k)")
    ax.set_ylabel("RMSE of joint position [rad]")
    ax.set_title("RMSE per joint against iteration (cf. the paper's Fig. 4)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, which="major", alpha=0.4)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(ncol=2, fontsize=9)
    _save(fig, path)


def _fig_feedforward(last: TrialRecord, k_last: int, path: Path) -> None:
    # A trajectory run learns dq [rad] through either interface (with effort, the points
    # carry tau_ID besides): its memory is the reference correction, not a torque.
    if last.config.get("hardware", {}).get("interface") == "trajectory":
        from ilc_ros.report.trajectory_figure import fig_reference_correction

        _save(fig_reference_correction(last, k_last), path)
        return
    n = last.n_joints
    ff = last.feedforward_used if last.feedforward_used is not None else last.tau_ilc
    fig = Figure(figsize=(10.0, 2.2 * n + 0.8), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        ax.plot(last.t, last.tau_id[:, j], "k-", lw=1.2, label="inverse dynamics $\\tau_{id}$")
        if last.feedforward_next is not None:  # underneath: visible where it differs
            ax.plot(last.t, last.feedforward_next[:, j], "-", color="tab:orange", lw=2.6,
                    alpha=0.55, label=f"learned after trial {k_last} (next memory)")
        ax.plot(last.t, ff[:, j], "r-", lw=1.1,
                label=f"learned feedforward $\\tau_{{ilc}}$ played in trial {k_last}")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{last.joints[j]} [N·m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=3, fontsize=9,
                   frameon=False)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(f"Feedforward torque of the last trial ({k_last}) against the "
                 "inverse-dynamics torque")
    _save(fig, path)


def _save(fig: Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    atomic_write_bytes(path, buf.getvalue())


def _csv(rows: list[TrialRow], joints: list[str], sources: dict[int, str]) -> bytes:
    lines = ["trial," + ",".join(f"rmse_{j}_rad" for j in joints) + ",bag_status,q_source"]
    for r in rows:
        vals = [repr(float(x)) for x in r.rmse] if r.rmse is not None else [""] * len(joints)
        lines.append(f"{r.trial}," + ",".join(vals) + f",{r.status},{sources.get(r.trial, '')}")
    return ("\n".join(lines) + "\n").encode()


def _row(k: int, bag: Path) -> TrialRow:
    """The table's line of ``bag``, the run's ``k``-th: its RMSE, or why it was skipped."""
    idx = trial_index_of(bag)
    trial = idx if idx is not None else k
    status = bag_status(bag)
    if status not in ("complete", "incomplete"):
        hint = "; run ilc_ros.recording.recover_bag" if status == "interrupted" else ""
        return TrialRow(trial, bag, f"skipped ({status}{hint})", None)
    try:
        return TrialRow(trial, bag, status, rmse_from_bag(bag))
    except BagError as exc:
        return TrialRow(trial, bag, f"skipped ({exc})", None)


def _say_tables(say: Callable[[str], None], run_dir: Path, rows: list[TrialRow],
                first: TrialRecord) -> bool:
    """Print the per-trial table, the RMSE tables and the check against ``summary.json``;
    returns whether the run is the paper's scenario (its Table 2 shown)."""
    ok, joints = [r for r in rows if r.rmse is not None], first.joints
    say(f"ilc_report: {run_dir}: {len(rows)} trial bags, {len(ok)} readable; "
        f"RMSE recomputed from the bags (q from {first.q_source})")
    widths = _widths(joints)
    say(f"{'trial':>5}{''.join(f'{j:>{w}}' for j, w in zip(joints, widths, strict=True))}"
        "   [rad]  bag")
    for r in rows:
        vals = _fmt_row(r.rmse, widths) if r.rmse is not None else \
            "".join(f"{'-':>{w}}" for w in widths)
        say(f"{r.trial:>5}{vals}          {r.status}")
    say("")
    paper = is_paper_scenario(first.config)
    for line in rmse_table_lines(joints, [{"index": r.trial, "rmse": list(r.rmse)} for r in ok
                                          if r.rmse is not None], paper):
        say(line)
    stored = summary_rmse(run_dir)
    common = [(stored[r.trial], r.rmse) for r in ok if r.trial in stored
              and r.rmse is not None and stored[r.trial].shape == r.rmse.shape]
    if common:
        diff = max(float(np.nanmax(np.abs(a - b))) for a, b in common)
        say(f"check against summary.json: max |bag - summary| = {diff:.3g} rad "
            f"over {len(common)} trials")
    return paper


def make_report(run_dir: Path, out_dir: Path | None = None, *,
                echo: Callable[[str], None] | None = print) -> list[Path]:
    """Recompute every trial's RMSE from the run's bags, print the tables, write the figures.

    Parameters
    ----------
    run_dir : Path
        A run directory holding ``bags/trial_XXXX``.
    out_dir : Path or None
        Where the files go (default ``run_dir/report``).
    echo : callable or None
        Receives each printed line (default ``print``; None is silent).

    Returns
    -------
    list of Path
        ``rmse.csv`` and the PNGs written.

    Raises
    ------
    BagError
        No readable trial bag in ``run_dir``.
    """
    def say(line: str = "") -> None:
        if echo is not None:
            echo(line)

    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "report"
    bags = list_trial_bags(run_dir)
    if not bags:
        raise BagError(f"no trial bags in {run_dir / 'bags'}")
    rows = [_row(k, bag) for k, bag in enumerate(bags)]
    ok = [r for r in rows if r.rmse is not None]
    if not ok:
        raise BagError(f"no readable trial bag in {run_dir / 'bags'}: "
                       + "; ".join(f"{r.path.name}: {r.status}" for r in rows))
    first = read_trial_bag(ok[0].path, topics=_FIG3_TOPICS)
    last = read_trial_bag(ok[-1].path, topics=_FIG3_TOPICS) if len(ok) > 1 else first
    joints = first.joints
    sources = {ok[0].trial: first.q_source, ok[-1].trial: last.q_source}

    paper = _say_tables(say, run_dir, rows, first)

    out.mkdir(parents=True, exist_ok=True)
    written = [out / "rmse.csv", out / "fig3_tracking.png", out / "fig4_rmse.png",
               out / "feedforward.png"]
    atomic_write_bytes(written[0], _csv(rows, joints, sources))
    _fig3(first, last, ok[0].trial, ok[-1].trial, written[1])
    _fig4(rows, joints, written[2], paper)
    _fig_feedforward(last, ok[-1].trial, written[3])
    say(f"report: {', '.join(str(p) for p in written)}")
    return written


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``ilc_report RUN_DIR [--out DIR]``; returns the exit code."""
    ap = argparse.ArgumentParser(
        prog="ilc_report",
        description="Recompute every trial's per-joint RMSE from a run's bags, compare with "
                    "the paper's Table 2, and plot Fig. 3, Fig. 4 and the learned feedforward.")
    ap.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                    help="run directory holding bags/trial_XXXX")
    ap.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="output directory (default RUN_DIR/report)")
    args = ap.parse_args(argv)
    if not args.run_dir.is_dir():
        print(f"error: {args.run_dir} is not a directory", file=sys.stderr)
        return EXIT_CONFIG
    try:
        make_report(args.run_dir, args.out)
    except BagError as exc:
        print(error_line(exc), file=sys.stderr)
        return exit_code(exc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
