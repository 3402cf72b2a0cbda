"""A Foxglove layout for a scenario: open a recording (or a live connection), import the
layout, and the run shows as the paper draws it.  No ROS, no Foxglove needed to build it.

Panels:

- a 3D panel in the ``odom`` frame, seen from above, with ``/formation/scene`` (target,
  circle, obstacles, the lines C-O), ``/formation/markers`` (each robot's control point,
  heading and side sign) and every robot's ``/<r>/trail``;
- a plot of every robot's distance to the target, ``/<r>/target_distance.data`` (the
  paper's Fig. 5);
- a plot of every robot's clearance to the obstacle circles,
  ``/<r>/obstacle_clearance.data`` (Fig. 4), when the scenario has obstacles;
- Foxglove's diagnostics summary of ``/diagnostics`` (one line per robot).

Plots use the receive time (the log time of a recording: simulated time in lock-step).
``config/foxglove_layout.json`` is this layout for ``config/paper.yaml``
(``formation-ros layout config/paper.yaml -o config/foxglove_layout.json``).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .core.law import control_point
from .core.scenario import Scenario

__all__ = ["foxglove_layout", "layout_topics", "write_layout"]

SCENE, MARKERS, DIAGNOSTICS = "/formation/scene", "/formation/markers", "/diagnostics"


def _view(scenario: Scenario) -> tuple[list[float], float]:
    """Centre and size (m) of what the 3D panel shows: target circle, obstacles, starts."""
    law = scenario.law
    pts = [law.target - law.circle_radius, law.target + law.circle_radius]
    for o, r in zip(law.obstacle_centers, law.obstacle_radii):
        pts += [o - r, o + r]
    pts += list(control_point(scenario.initial_poses, law.control_point_offset))
    pts += list(scenario.initial_poses[:, :2])
    pts = np.array(pts, dtype=float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return [float(v) for v in (lo + hi) / 2], float(max(hi - lo) * 1.3 + 0.2)


def _plot(title: str, field_topic, names) -> dict:
    return {
        "title": title,
        "paths": [{"value": f"{field_topic(r)}.data", "enabled": True, "timestampMethod": "receiveTime",
                   "label": r} for r in names],
        "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
        "showPlotValuesInLegend": False, "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240,
    }


def foxglove_layout(scenario: Scenario) -> dict:
    """The layout (a dict, Foxglove's exported-layout JSON) for ``scenario``'s robots."""
    names = scenario.names
    centre, size = _view(scenario)
    topics = {SCENE: {"visible": True}, MARKERS: {"visible": True}}
    for r in names:
        topics[f"/{r}/trail"] = {"visible": True, "lineWidth": 0.01}
    config = {
        "3D!formation": {
            "cameraState": {"perspective": False, "distance": size, "phi": 0.01, "thetaOffset": 90.0,
                            "targetOffset": [centre[0], centre[1], 0.0], "target": [0.0, 0.0, 0.0],
                            "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.01, "far": 5000.0},
            "followMode": "follow-none",
            "followTf": "odom",
            "scene": {"enableStats": False},
            "transforms": {},
            "topics": topics,
            "layers": {"grid": {"visible": True, "frameLocked": True, "label": "Grid", "instanceId": "grid",
                                "layerId": "foxglove.Grid", "size": 10, "divisions": 20, "lineWidth": 1,
                                "color": "#24889150", "position": [0, 0, 0], "rotation": [0, 0, 0]}},
            "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
                        "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
                        "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939},
            "imageMode": {},
        },
        "Plot!target": _plot("Distance to the target [m] (paper Fig. 5)", lambda r: f"/{r}/target_distance", names),
        "DiagnosticSummary!agents": {"minLevel": 0, "pinnedIds": [], "hardwareIdFilter": "",
                                     "topicToRender": DIAGNOSTICS, "sortByLevel": True},
    }
    plots = {"first": "Plot!target", "second": "DiagnosticSummary!agents", "direction": "column",
             "splitPercentage": 65}
    if len(scenario.law.obstacle_radii):
        config["Plot!clearance"] = _plot("Clearance to the obstacle circle [m] (paper Fig. 4)",
                                         lambda r: f"/{r}/obstacle_clearance", names)
        plots = {"first": {"first": "Plot!clearance", "second": "Plot!target", "direction": "column",
                           "splitPercentage": 50},
                 "second": "DiagnosticSummary!agents", "direction": "column", "splitPercentage": 75}
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {"first": "3D!formation", "second": plots, "direction": "row", "splitPercentage": 55},
    }


def layout_topics(layout: dict) -> dict[str, list[str]]:
    """Every topic a layout uses, with the message fields it reads (``[]``: the whole
    message): 3D panel topics, plot paths, the diagnostics topic."""
    out: dict[str, list[str]] = {}
    for panel_id, cfg in layout["configById"].items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            for t in cfg.get("topics", {}):
                out.setdefault(t, [])
        elif kind == "Plot":
            for p in cfg["paths"]:
                topic, _, fields = p["value"].partition(".")
                out.setdefault(topic, []).append(fields)
        elif kind.startswith("Diagnostic"):
            out.setdefault(cfg["topicToRender"], [])
    return out


def write_layout(scenario: Scenario, path: str | Path) -> None:
    Path(path).write_text(json.dumps(foxglove_layout(scenario), indent=2) + "\n")
