"""A sweep's rows folded into points: scores, the summary table, the best point.

Scores are computed from the RMSE columns on disk with this run's ``--objective``, so a
finished sweep can be ranked again by another objective without running anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ilc_ros.sweep.objective import Objective, aggregate
from ilc_ros.sweep.space import value_text
from ilc_ros.sweep.store import ResultsStore

__all__ = ["PointScore", "score_points", "summary_lines", "best_point"]


@dataclass
class PointScore:
    """One point, over its seeds.

    Attributes
    ----------
    point_id : str
    point : dict
        Swept keys' values.
    seeds : list of int
    objectives : list of float
        Per seed (NaN for a failed seed).
    worst_last : list of float [rad]
        Per seed, the worst joint's RMSE at the last trial run.
    curves : list of list of float [rad]
        Per seed, the worst joint's RMSE per trial.
    reasons : list of str
        Why seeds failed.
    value : float
        The point's objective (NaN if any seed failed).
    """

    point_id: str
    point: dict[str, Any]
    seeds: list[int] = field(default_factory=list)
    objectives: list[float] = field(default_factory=list)
    worst_last: list[float] = field(default_factory=list)
    curves: list[list[float]] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    value: float = math.nan

    @property
    def ok(self) -> bool:
        """Every seed ran to the end."""
        return not self.reasons and math.isfinite(self.value)

    def rank_key(self) -> tuple[float, float]:
        """Lower is better: the objective, then the final worst RMSE (ties in trial counts)."""
        wl = float(np.mean(self.worst_last)) if self.worst_last else math.inf
        return (self.value if self.ok else math.inf, wl)


def score_points(store: ResultsStore, objective: Objective, how: str) -> list[PointScore]:
    """Every point of ``store``'s rows, in the order they first appear."""
    points: dict[str, PointScore] = {}
    for row in store.rows:
        pid = row["point_id"]
        ps = points.get(pid)
        if ps is None:
            ps = points[pid] = PointScore(pid, store.point_of(row))
        rmse = store.rmse_of(row)
        ok = row["status"] == "ok"
        ps.seeds.append(int(row["seed"]))
        ps.objectives.append(objective(rmse, store.iterations) if ok else math.nan)
        worst = [max(r) for r in rmse]
        ps.curves.append(worst)
        ps.worst_last.append(worst[-1] if worst else math.nan)
        if not ok:
            ps.reasons.append(row["reason"] or row["status"])
    for ps in points.values():
        ps.value = aggregate(ps.objectives, how)
    return list(points.values())


def best_point(points: list[PointScore]) -> PointScore | None:
    """The lowest-scoring point whose every seed succeeded; None if there is none."""
    good = [p for p in points if p.ok]
    return min(good, key=PointScore.rank_key) if good else None


def _short(v: Any, width: int = 22) -> str:
    text = value_text(v)
    return text if len(text) <= width else text[: width - 1] + "…"


def summary_lines(points: list[PointScore], keys: list[str], objective: Objective,
                  top: int = 10) -> list[str]:
    """The table printed at the end: the ``top`` points by score, then the failures."""
    ranked = sorted(points, key=PointScore.rank_key)
    widths = [max(len(k), 8) for k in keys]
    head = "rank  " + "  ".join(k.rjust(w) for k, w in zip(keys, widths, strict=True))
    head += f"  {'objective':>12}  {'worst last [rad]':>16}  seeds  status"
    lines = [f"objective: {objective.label}", head]
    for i, p in enumerate(ranked[:top], 1):
        cells = "  ".join(_short(p.point[k]).rjust(w) for k, w in zip(keys, widths,
                                                                      strict=True))
        val = f"{p.value:12.6g}" if p.ok else f"{'-':>12}"
        wl = np.asarray(p.worst_last, dtype=float)  # a failed seed's trial was cut short
        wl_text = f"{np.mean(wl):16.6g}" if p.ok else f"{'-':>16}"
        why = p.reasons[0] if p.reasons else "no score"
        status = "ok" if p.ok else f"failed: {why if len(why) <= 100 else why[:99] + '…'}"
        lines.append(f"{i:>4}  {cells}  {val}  {wl_text}  {len(p.seeds):>5}  {status}")
    failed = [p for p in ranked if not p.ok]
    n_ok = len(points) - len(failed)
    lines.append(f"{len(points)} points: {n_ok} ok, {len(failed)} failed")
    return lines
