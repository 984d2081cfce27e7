#!/usr/bin/env python3
"""Write ``foxglove/ilc_ros.json``, the Foxglove layout of the live view and of playback.

Usage: ``.venv/bin/python scripts/make_layout.py [--check]`` (``--check``: exit 1 if the
shipped file differs from what this writes; a test runs it).

The layout is in the format the Foxglove app exports and imports (``configById`` and
a mosaic ``layout``). Panels: the arm in 3D (URDF from ``/robot_description``, frames
from ``/tf``); RMSE per trial and joint against the trial index, as log10 (the Plot
panel has no logarithmic scale); per joint q and q_d; the tracking error per joint; per
joint the three efforts and the command; the trial events.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "foxglove" / "ilc_ros.json"
JOINTS = ["joint1", "joint2", "joint3", "joint4"]
COLORS = ["#4e98e2", "#f5774d", "#f7df71", "#5cd6a9"]


def series(value: str, label: str, color: str, **extra: Any) -> dict[str, Any]:
    return {"value": value, "label": label, "color": color, "enabled": True,
            "timestampMethod": "receiveTime", **extra}


def plot(paths: list[dict[str, Any]], title: str, **extra: Any) -> dict[str, Any]:
    return {"paths": paths, "foxglovePanelTitle": title, "showLegend": True,
            "legendDisplay": "floating", "showXAxisLabels": True, "showYAxisLabels": True,
            "isSynced": True, "xAxisVal": "timestamp", **extra}


def build() -> dict[str, Any]:
    cfg: dict[str, Any] = {}
    cfg["3D!arm"] = {
        "followMode": "follow-none", "followTf": "world",
        "cameraState": {"perspective": True, "distance": 0.9, "phi": 60.0,
                        "thetaOffset": 45.0, "target": [0.15, 0, 0.15],
                        "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                        "fovy": 45, "near": 0.01, "far": 100},
        "scene": {"transforms": {"showLabel": False, "visible": False}},
        "layers": {
            "grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "visible": True,
                     "frameLocked": True, "label": "Grid", "size": 1, "divisions": 10,
                     "lineWidth": 1, "color": "#248eff", "position": [0, 0, 0],
                     "rotation": [0, 0, 0]},
            "urdf": {"layerId": "foxglove.Urdf", "instanceId": "urdf", "label": "arm",
                     "visible": True, "frameLocked": True, "sourceType": "topic",
                     "topic": "/robot_description", "url": "", "filePath": "",
                     "parameter": "", "framePrefix": "", "displayMode": "auto",
                     "fallbackColor": "#d9731a", "showAxis": False, "axisScale": 1,
                     "showOutlines": True, "opacity": 1, "order": 1}},
        "topics": {}, "transforms": {}, "publish": {"type": "point"},
        "foxglovePanelTitle": "arm (/robot_description, /tf)"}
    cfg["Plot!rmse"] = plot(
        [series(f"/ilc/trial_rmse.log10_rmse[{i}]", f"{j} log10 RMSE [rad]", COLORS[i],
                showLine=True) for i, j in enumerate(JOINTS)],
        "RMSE per trial (log10 rad)", xAxisVal="custom",
        xAxisPath={"value": "/ilc/trial_rmse.trial", "enabled": True}, isSynced=False,
        xAxisLabel="trial", yAxisLabel="log10 RMSE [rad]")
    for i, j in enumerate(JOINTS):
        cfg[f"Plot!q{i}"] = plot(
            [series(f"/joint_states.position[{i}]", f"{j} q [rad]", COLORS[0]),
             series(f"/ilc/desired.position[{i}]", f"{j} q_d [rad]", COLORS[1],
                    lineStyle="dashed")], f"{j}: q and q_d [rad]")
        cfg[f"Plot!tau{i}"] = plot(
            [series(f"/ilc/effort/inverse_dynamics.effort[{i}]", "inverse dynamics", COLORS[0]),
             series(f"/ilc/effort/feedback.effort[{i}]", "PD feedback", COLORS[1]),
             series(f"/ilc/effort/learning.effort[{i}]", "ILC", COLORS[2]),
             series(f"/effort_controller/commands.data[{i}]", "command", COLORS[3],
                    lineStyle="dashed")], f"{j}: efforts [N·m]")
    cfg["Plot!error"] = plot(
        [series(f"/ilc/tracking_error.position[{i}]", f"{j} q_d - q [rad]", COLORS[i])
         for i, j in enumerate(JOINTS)], "tracking error per joint [rad]")
    cfg["RawMessages!events"] = {"topicPath": "/ilc/trial_events.data", "diffEnabled": False,
                                 "expansion": "all", "foxglovePanelTitle": "trial events"}
    cfg["RawMessages!figures"] = {"topicPath": "/ilc/trial_rmse", "diffEnabled": False,
                                  "expansion": "all", "foxglovePanelTitle": "last trial"}

    def column(ids: list[str]) -> Any:
        node: Any = ids[-1]
        for k, pid in enumerate(reversed(ids[:-1])):
            node = {"first": pid, "second": node, "direction": "column",
                    "splitPercentage": 100 / (len(ids) - (len(ids) - 2 - k))}
        return node

    cfg["Tab!views"] = {"activeTabIdx": 0, "tabs": [
        {"title": "q and q_d", "layout": column([f"Plot!q{i}" for i in range(4)])},
        {"title": "error", "layout": "Plot!error"},
        {"title": "efforts", "layout": column([f"Plot!tau{i}" for i in range(4)])},
        {"title": "events", "layout": {"first": "RawMessages!events",
                                       "second": "RawMessages!figures",
                                       "direction": "row", "splitPercentage": 50}}]}
    layout = {"first": {"first": "3D!arm", "second": "Plot!rmse", "direction": "column",
                        "splitPercentage": 55},
              "second": "Tab!views", "direction": "row", "splitPercentage": 38}
    return {"configById": cfg, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1}, "layout": layout}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="only compare with the shipped file")
    text = json.dumps(build(), indent=2, ensure_ascii=False) + "\n"
    if ap.parse_args().check:
        same = OUT.exists() and OUT.read_text() == text
        if not same:
            print(f"{OUT} is not current: run scripts/make_layout.py", file=sys.stderr)
        return 0 if same else 1
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
