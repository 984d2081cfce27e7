"""A sweep's pictures (matplotlib PNG): the objective against the swept keys, and the
learning curves of the best points.

* One swept key: the objective against it (each seed a dot, the point's score a line).
* Two keys on a full grid: a heatmap, each cell annotated with its score.
* Otherwise: one panel per key, the objective against that key (a search's scatter).

A vector value whose joints are all equal is plotted as that number; other vectors as
categories. Failed points are drawn as red crosses at the top of the axis.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ilc_ros.sweep.objective import Objective
from ilc_ros.sweep.report import PointScore
from ilc_ros.sweep.space import value_text

__all__ = ["plot_sweep"]


def _axis_value(v: Any) -> float | str:
    if isinstance(v, list) and v and all(x == v[0] for x in v):
        v = v[0]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return value_text(v)


def _coords(points: list[PointScore], key: str) -> tuple[np.ndarray, list[str] | None]:
    """x of each point along ``key``, and the category labels when it is not numeric."""
    raw = [_axis_value(p.point[key]) for p in points]
    if all(isinstance(x, float) for x in raw):
        return np.asarray(raw, dtype=float), None
    labels = sorted({str(x) for x in raw})
    return np.asarray([labels.index(str(x)) for x in raw], dtype=float), labels


def _scores(points: list[PointScore]) -> np.ndarray:
    return np.asarray([p.value if p.ok else math.nan for p in points], dtype=float)


def _panel(ax: Any, points: list[PointScore], key: str, objective: Objective) -> None:
    x, labels = _coords(points, key)
    y = _scores(points)
    ok = np.isfinite(y)
    for xi, p in zip(x, points, strict=True):
        seeds = [o for o in p.objectives if math.isfinite(o)]
        ax.plot([xi] * len(seeds), seeds, ".", color="0.6", ms=4)
    if labels is None and ok.any() and len(points) <= 60:
        order = np.argsort(x[ok], kind="stable")
        ax.plot(x[ok][order], y[ok][order], "o-", color="C0", ms=5)
    else:
        ax.plot(x[ok], y[ok], "o", color="C0", ms=5)
    if (~ok).any():
        top = np.nanmax(y) if ok.any() else 1.0
        ax.plot(x[~ok], np.full((~ok).sum(), top), "x", color="red", ms=8, label="failed")
        ax.legend(loc="best", fontsize=8)
    if labels is not None:
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
    ax.set_xlabel(key)
    ax.set_ylabel(objective.label, fontsize=8)
    if objective.kind in ("worst", "mean") and ok.any() and np.nanmin(y) > 0:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)


def _heatmap(path: Path, points: list[PointScore], keys: list[str],
             objective: Objective) -> bool:
    (xs, xl), (ys, yl) = _coords(points, keys[0]), _coords(points, keys[1])
    ux, uy = np.unique(xs), np.unique(ys)
    if len(ux) * len(uy) != len(points) or len(ux) < 2 or len(uy) < 2:
        return False  # not a full grid
    import matplotlib.pyplot as plt

    z = np.full((len(uy), len(ux)), np.nan)
    for x, y, s in zip(xs, ys, _scores(points), strict=True):
        z[np.searchsorted(uy, y), np.searchsorted(ux, x)] = s
    fig, ax = plt.subplots(figsize=(1.2 * len(ux) + 3, 0.8 * len(uy) + 2.5))
    im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis_r")
    fig.colorbar(im, ax=ax, label=objective.label)
    lo, hi = np.nanmin(z), np.nanmax(z)
    for (i, j), s in np.ndenumerate(z):
        # viridis_r is light at low scores: dark text there, light text on the dark end.
        dark = np.isfinite(s) and (hi == lo or (s - lo) / (hi - lo) < 0.5)
        ax.text(j, i, "failed" if np.isnan(s) else f"{s:.3g}", ha="center", va="center",
                fontsize=7, color="red" if np.isnan(s) else ("black" if dark else "white"))
    ax.set_xticks(range(len(ux)), xl if xl else [f"{v:g}" for v in ux], fontsize=7)
    ax.set_yticks(range(len(uy)), yl if yl else [f"{v:g}" for v in uy], fontsize=7)
    ax.set_xlabel(keys[0])
    ax.set_ylabel(keys[1])
    ax.set_title("objective over the grid (lower is better)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_sweep(out: Path, points: list[PointScore], keys: list[str],
               objective: Objective, best: int = 5) -> list[Path]:
    """Write ``objective.png`` and ``learning.png`` to ``out``; returns the paths."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    obj_png = out / "objective.png"
    if keys and not (len(keys) == 2 and _heatmap(obj_png, points, keys, objective)):
        cols = min(3, len(keys))
        rows = math.ceil(len(keys) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False)
        for ax, key in zip(axes.flat, keys, strict=False):
            _panel(ax, points, key, objective)
        for ax in list(axes.flat)[len(keys):]:
            ax.set_visible(False)
        fig.suptitle("objective against the swept keys (lower is better)", fontsize=10)
        fig.tight_layout()
        fig.savefig(obj_png, dpi=110)
        plt.close(fig)
    if keys:
        written.append(obj_png)
    ranked = sorted(points, key=PointScore.rank_key)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for p in ranked[best:]:
        for c in p.curves:
            ax.plot(range(len(c)), c, color="0.8", lw=0.8)
    for i, p in enumerate(ranked[:best]):
        label = ", ".join(f"{k}={value_text(p.point[k])}" for k in keys) or p.point_id
        for s, c in enumerate(p.curves):
            ax.plot(range(len(c)), c, color=f"C{i}", lw=1.5, label=label if s == 0 else None)
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("worst-joint RMSE [rad]")
    ax.set_title(f"learning curves: the best {min(best, len(ranked))} points in colour",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if ranked:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    learn_png = out / "learning.png"
    fig.savefig(learn_png, dpi=110)
    plt.close(fig)
    written.append(learn_png)
    return written
