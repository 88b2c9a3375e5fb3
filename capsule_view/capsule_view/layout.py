"""The Foxglove layout of the view (config/foxglove/capsule.json), in the app's layout-file
format (`configById` + `layout` mosaic), which both Foxglove and Lichtblick import with
"Import layout from file".

    python -m capsule_view.layout > config/foxglove/capsule.json     # regenerate

Panels: the 3D scene (display frame `intestine`, camera following the `capsule` frame), plots
of x_c, v_c, x_r, F_e with F_x (= F_b), the mode index, the commanded A and f, and the
controller's phase and the Table 3 mode as state transitions.
"""
from __future__ import annotations

import json
import sys


def _plot(title: str, series: list[tuple[str, str]]) -> dict:
    return {"title": title, "paths": [{"value": v, "label": lab, "enabled": True,
                                        "timestampMethod": "receiveTime"} for v, lab in series],
            "showLegend": True, "legendDisplay": "floating", "xAxisVal": "timestamp",
            "followingViewWidth": 3.0}


def layout() -> dict:
    three_d = {
        "followTf": "capsule", "followMode": "follow-position",
        "cameraState": {"distance": 0.12, "perspective": True, "phi": 75.0, "thetaOffset": 0.0,
                        "targetOffset": [0.0, 0.0, 0.0], "target": [0.0, 0.0, 0.0],
                        "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0,
                        "near": 0.0005, "far": 50.0},
        "scene": {"enableStats": False, "labelScaleFactor": 1.0},
        "transforms": {},
        "topics": {"/view/scene": {"visible": True}, "/view/intestine": {"visible": True},
                   "/view/tf": {"visible": True}},
        "layers": {"grid": {"visible": True, "layerId": "foxglove.Grid", "frameId": "intestine",
                            "size": 0.4, "divisions": 40, "lineWidth": 1, "color": "#24824e80",
                            "position": [0.15, 0, 0], "rotation": [0, 0, 0], "order": 1}},
        "publish": {"type": "point"},
    }
    cfg = {
        "3D!capsule": three_d,
        "Plot!x_c": _plot("x_c [m]", [("/view/state.x_c", "x_c")]),
        "Plot!v_c": _plot("v_c [m/s]", [("/view/state.v_c", "v_c")]),
        "Plot!x_r": _plot("x_r [m]", [("/view/state.x_r", "x_r")]),
        "Plot!forces": _plot("F_e, F_x [N]", [("/view/state.f_e", "F_e"), ("/view/state.f_b", "F_x (F_b)")]),
        "Plot!mode": _plot("mode (Table 3 index)", [("/view/state.mode", "mode")]),
        "Plot!command": _plot("commanded A [N], f [Hz]",
                              [("/view/controller.commanded_amplitude", "A"),
                               ("/view/controller.commanded_frequency", "f")]),
        "StateTransitions!phase": {"title": "controller phase, mode",
                                   "paths": [{"value": "/view/controller.phase_label",
                                              "label": "phase", "timestampMethod": "receiveTime"},
                                             {"value": "/view/state.mode_label", "label": "mode",
                                              "timestampMethod": "receiveTime"}],
                                   "isSynced": True},
    }
    plots = {
        "first": {"first": "Plot!x_c", "second": "Plot!v_c", "direction": "column", "splitPercentage": 50},
        "second": {
            "first": {"first": "Plot!x_r", "second": "Plot!forces", "direction": "column", "splitPercentage": 50},
            "second": {"first": "Plot!mode", "second": "Plot!command", "direction": "column", "splitPercentage": 50},
            "direction": "row", "splitPercentage": 50},
        "direction": "row", "splitPercentage": 33,
    }
    return {
        "configById": cfg,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "first": {"first": "3D!capsule", "second": "StateTransitions!phase",
                      "direction": "column", "splitPercentage": 80},
            "second": plots,
            "direction": "column", "splitPercentage": 55,
        },
    }


def topic_paths(lay: dict) -> list[str]:
    """Every message path (`/topic.field`) the layout's panels read."""
    out = []
    for cfg in lay["configById"].values():
        out += [p["value"] for p in cfg.get("paths", [])]
    return out


if __name__ == "__main__":
    json.dump(layout(), sys.stdout, indent=2)
    sys.stdout.write("\n")
