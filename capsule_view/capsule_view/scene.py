"""The 3D scene of one state sample, as pure functions: sample + geometry -> SceneUpdate.

Scenes are built as plain dicts in the field layout of Foxglove's `foxglove.SceneUpdate`
schema (the JSON form: `entities`, each with `timestamp` {sec, nsec}, `frame_id`, `id`,
primitives `cubes`, `spheres`, `cylinders`, `lines`, `arrows`, `texts` with `pose`
{position, orientation}, `size`, `color` ...), so that they can be inspected and tested without
a server; `to_sdk()` turns one into the SDK's `foxglove.messages.SceneUpdate` (protobuf on the
wire), and refuses a field the schema does not have.

Frame `intestine`, SI units (metres): x along the intestine (+x toward the folds, the model's
x_c), z up from the undeformed wall (z = 0), y across. The capsule (paper Fig. 1) is a shell
of radius R and body length L with hemispherical ends: the head's centre is at x = x_c (the
model's capsule position), the tail's at x_c - L, the axis at z = R. The inner magnet is drawn
at the body's middle plus the relative displacement x_r (x_r = 0 is the rest position); the
front stop (spring k1) sits g1 ahead of the magnet's rest position, the back stop (k2) g2
behind it, and each turns red while the magnet is on it (Table 3's Ck1 / Ck2). Arrows:
the excitation force F_e on the magnet, the fold resistance F_b (F_x) on the capsule's head,
both scaled by `force_scale` [m/N], drawn above the capsule.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from capsule_bag.msgdefs import mode_label  # noqa: F401  (Table 3 labels, from CapsuleState.msg: one table)
from capsule_graph.ros_time import NS_PER_S, split
from capsule_model.params import CapsuleParams

from .folds import FoldShape

FRAME = "intestine"
CAPSULE_FRAME = "capsule"

MAGNET_LENGTH = 6.0e-3        # drawn size of the inner magnet [m] (not a model parameter)
MAGNET_DIAMETER = 5.0e-3
FORCE_SCALE = 0.05            # arrow length per newton [m/N]: 0.2 N -> 10 mm

# An axis along z (Foxglove's cylinders and the default text) turned onto x.
Q_ID = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
Q_Z_TO_X = {"x": 0.0, "y": math.sqrt(0.5), "z": 0.0, "w": math.sqrt(0.5)}
Q_FLIP_X = {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0}      # arrows point along +x; this: -x

GREY = {"r": 0.55, "g": 0.55, "b": 0.6, "a": 1.0}
SHELL = {"r": 0.75, "g": 0.82, "b": 0.95, "a": 0.35}
SHELL_CONTACT = {"r": 1.0, "g": 0.6, "b": 0.2, "a": 0.45}
MAGNET = {"r": 0.2, "g": 0.3, "b": 0.8, "a": 1.0}
RED = {"r": 0.9, "g": 0.1, "b": 0.1, "a": 1.0}
WALL = {"r": 0.85, "g": 0.45, "b": 0.45, "a": 1.0}
WALL_FILL = {"r": 0.95, "g": 0.7, "b": 0.7, "a": 0.5}
FOLD_FILL = {"r": 0.8, "g": 0.3, "b": 0.35, "a": 0.8}
FIT_BAND = {"r": 0.8, "g": 0.3, "b": 0.35, "a": 0.3}
FE_COLOR = {"r": 0.1, "g": 0.6, "b": 0.1, "a": 1.0}
FB_COLOR = {"r": 0.85, "g": 0.2, "b": 0.6, "a": 1.0}
TEXT = {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}


def stamp(t: float) -> dict[str, int]:
    """Model time [s] -> {sec, nsec} (nearest nanosecond; Foxglove's field names)."""
    sec, nsec = split(float(t))
    return {"sec": sec, "nsec": nsec}


def stamp_ns(st: Mapping[str, int]) -> int:
    return int(st["sec"]) * NS_PER_S + int(st["nsec"])


def _v(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose(x: float, y: float = 0.0, z: float = 0.0, q: Mapping[str, float] = Q_ID) -> dict:
    return {"position": _v(x, y, z), "orientation": dict(q)}


def _entity(eid: str, t: float, **prims: Any) -> dict:
    e = {"timestamp": stamp(t), "frame_id": FRAME, "id": eid,
         "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": []}
    e.update(prims)
    return e


def _arrow(x0: float, z: float, force: float, scale: float, color: dict) -> list[dict]:
    length = abs(force) * scale
    if length < 1e-5:
        return []
    head = min(2.0e-3, 0.4 * length)
    return [{"pose": _pose(x0, 0.0, z, Q_ID if force >= 0 else Q_FLIP_X),
             "shaft_length": length - head, "shaft_diameter": 0.6e-3,
             "head_length": head, "head_diameter": 1.5e-3, "color": dict(color)}]


def _zigzag(x0: float, x1: float, z: float, amp: float, turns: int = 6) -> list[dict]:
    xs = np.linspace(x0, x1, 2 * turns + 1)
    pts = [_v(xs[0], 0.0, z)]
    for i, x in enumerate(xs[1:-1]):
        pts.append(_v(x, 0.0, z + (amp if i % 2 == 0 else -amp)))
    pts.append(_v(xs[-1], 0.0, z))
    return pts


def capsule_scene(sample: Mapping[str, float], cp: CapsuleParams | None = None, *,
                  controller_phase: str = "", commanded: tuple[float, float] | None = None,
                  force_scale: float = FORCE_SCALE) -> dict:
    """The moving part of the scene for one state sample.

    `sample` needs t, x_c, x_r, f_e, f_b, mode (and uses fold_contact, v_c, amplitude,
    frequency when present): a row of /capsule/state_batch or a CapsuleState. Entities:
    `capsule` (shell: body cylinder, head sphere at x_c first, tail sphere), `magnet`,
    `gaps` (front/back stops, spring k), `forces` (F_e, F_b arrows), `status` (text)."""
    cp = cp or CapsuleParams()
    t = float(sample["t"])
    x_c = float(sample["x_c"])
    x_r = float(sample["x_r"])
    mode = int(sample["mode"])
    sigma = mode // 6 if 0 <= mode < 18 else 0
    contact = bool(sample.get("fold_contact", False))
    R, L = cp.R, cp.L
    zc = R
    mid = x_c - 0.5 * L
    shell = SHELL_CONTACT if contact else SHELL

    capsule = _entity(
        "capsule", t,
        spheres=[{"pose": _pose(x_c, 0.0, zc), "size": _v(2 * R, 2 * R, 2 * R), "color": dict(shell)},
                 {"pose": _pose(x_c - L, 0.0, zc), "size": _v(2 * R, 2 * R, 2 * R), "color": dict(shell)}],
        cylinders=[{"pose": _pose(mid, 0.0, zc, Q_Z_TO_X), "size": _v(2 * R, 2 * R, L),
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": dict(shell)}])
    capsule["metadata"] = [{"key": "x_c", "value": repr(x_c)}, {"key": "t", "value": repr(t)}]

    x_m = mid + x_r
    magnet = _entity(
        "magnet", t,
        cylinders=[{"pose": _pose(x_m, 0.0, zc, Q_Z_TO_X),
                    "size": _v(MAGNET_DIAMETER, MAGNET_DIAMETER, MAGNET_LENGTH),
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": dict(MAGNET)}])
    magnet["metadata"] = [{"key": "x_r", "value": repr(x_r)}]

    front = mid + 0.5 * MAGNET_LENGTH + cp.g1          # magnet's front face reaches it at x_r = g1
    back = mid - 0.5 * MAGNET_LENGTH - cp.g2           # ... its back face at x_r = -g2
    plate = _v(0.4e-3, 1.4 * MAGNET_DIAMETER, 1.4 * MAGNET_DIAMETER)
    gaps = _entity(
        "gaps", t,
        cubes=[{"pose": _pose(front + 0.2e-3, 0.0, zc), "size": plate,
                "color": dict(RED if sigma == 1 else GREY)},
               {"pose": _pose(back - 0.2e-3, 0.0, zc), "size": plate,
                "color": dict(RED if sigma == 2 else GREY)}],
        lines=[{"type": 0, "pose": _pose(0.0), "thickness": 0.25e-3, "scale_invariant": False,
                "points": _zigzag(x_c - L - 0.5 * R, x_m - 0.5 * MAGNET_LENGTH, zc, 0.8e-3),
                "color": dict(GREY), "colors": [], "indices": []}])

    z_arrows = 2 * R + 2.0e-3
    forces = _entity(
        "forces", t,
        arrows=_arrow(x_m, z_arrows, float(sample["f_e"]), force_scale, FE_COLOR)
        + _arrow(x_c + R, zc, float(sample["f_b"]), force_scale, FB_COLOR))

    lines = [f"t = {t:.3f} s   x_c = {x_c * 1e3:.2f} mm",
             f"mode {mode_label(mode)}{'  fold contact' if contact else ''}"]
    if controller_phase:
        lines.append(f"controller: {controller_phase}")
    if commanded is not None:
        lines.append(f"commanded A = {commanded[0]:.3f} N, f = {commanded[1]:.1f} Hz")
    lines.append(f"F_e = {float(sample['f_e']):+.3f} N   F_b = {float(sample['f_b']):+.3f} N")
    status = _entity(
        "status", t,
        texts=[{"pose": _pose(x_c - 0.5 * L, 0.0, 2 * R + 9.0e-3), "billboard": True,
                "font_size": 14.0, "scale_invariant": True, "color": dict(TEXT),
                "text": "\n".join(lines)}])
    return {"deletions": [], "entities": [capsule, magnet, gaps, forces, status]}


def wall_range(folds: Sequence[FoldShape], x_lo: float, x_hi: float, margin: float = 0.02) -> tuple[float, float]:
    lo = min([x_lo] + [f.lo for f in folds]) - margin
    hi = max([x_hi] + [f.hi for f in folds]) + margin
    return lo, hi


def wall_profile(folds: Sequence[FoldShape], x_lo: float, x_hi: float,
                 step: float = 1.0e-3) -> tuple[np.ndarray, np.ndarray]:
    """Points (x, z) of the intestine wall: flat at z = 0, each geometric fold's Eq. (1)
    profile sampled finely (0.05 w), the flat stretches coarsely."""
    xs = [np.arange(x_lo, x_hi, step), np.array([x_hi])]
    for f in folds:
        if f.exact:
            xs.append(np.linspace(f.x_b - f.w, f.x_b + f.w, 41))
    x = np.unique(np.concatenate(xs))
    z = np.zeros_like(x)
    for f in folds:
        z = np.maximum(z, f.profile(x))
    return x, z


def intestine_scene(folds: Sequence[FoldShape], x_lo: float, x_hi: float, t: float = 0.0,
                    half_width: float = 8.0e-3) -> dict:
    """The static part: the wall from x_lo to x_hi with each fold's profile (a line along the
    centre and a translucent strip across y), fit-only folds as bands, fold labels."""
    x, z = wall_profile(folds, x_lo, x_hi)
    line = {"type": 0, "pose": _pose(0.0), "thickness": 0.4e-3, "scale_invariant": False,
            "points": [_v(a, 0.0, b) for a, b in zip(x, z)], "color": dict(WALL),
            "colors": [], "indices": []}
    # triangles of the strip |y| <= half_width under the profile
    pts: list[dict] = []
    for i in range(len(x) - 1):
        a = (x[i], z[i])
        b = (x[i + 1], z[i + 1])
        quad = [_v(a[0], -half_width, a[1]), _v(b[0], -half_width, b[1]), _v(b[0], half_width, b[1]),
                _v(a[0], -half_width, a[1]), _v(b[0], half_width, b[1]), _v(a[0], half_width, a[1])]
        pts += quad
    wall = _entity("wall", t, lines=[line],
                   triangles=[{"pose": _pose(0.0), "points": pts, "color": dict(WALL_FILL),
                               "colors": [], "indices": []}])
    fold_ents = []
    for i, f in enumerate(folds):
        if f.exact:
            fx = np.linspace(f.x_b - f.w, f.x_b + f.w, 41)
            prims = {"lines": [{"type": 0, "pose": _pose(0.0), "thickness": 0.6e-3,
                                "scale_invariant": False,
                                "points": [_v(a, 0.0, b) for a, b in zip(fx, f.profile(fx))],
                                "color": dict(FOLD_FILL), "colors": [], "indices": []}]}
            text = f"{f.label}: h = {f.h * 1e3:.2f} mm, w = {f.w * 1e3:.2f} mm"
            top = f.h
        else:
            prims = {"cubes": [{"pose": _pose(0.5 * (f.lo + f.hi), 0.0, 0.8e-3),
                                "size": _v(f.hi - f.lo, 2 * half_width, 1.6e-3),
                                "color": dict(FIT_BAND)}]}
            text = f"{f.label} (F_b fit only, no profile)"
            top = 1.6e-3
        prims["texts"] = [{"pose": _pose(f.x_b, 0.0, top + 1.0e-3), "billboard": True,
                           "font_size": 12.0, "scale_invariant": True, "color": dict(TEXT),
                           "text": text}]
        ent = _entity(f"fold/{i}", t, **prims)
        ent["metadata"] = [{"key": "x_b", "value": repr(f.x_b)}, {"key": "label", "value": f.label}]
        fold_ents.append(ent)
    return {"deletions": [], "entities": [wall, *fold_ents]}


def capsule_transform(sample: Mapping[str, float], cp: CapsuleParams | None = None) -> dict:
    """FrameTransform intestine -> capsule (head centre at the axis), for a camera that follows."""
    cp = cp or CapsuleParams()
    return {"timestamp": stamp(sample["t"]), "parent_frame_id": FRAME,
            "child_frame_id": CAPSULE_FRAME,
            "translation": _v(float(sample["x_c"]), 0.0, cp.R), "rotation": dict(Q_ID)}


def plot_row(sample: Mapping[str, float]) -> dict:
    """The plot message of one sample (JSON channel /view/state)."""
    mode = int(sample["mode"])
    return {"timestamp": stamp(sample["t"]), "t": float(sample["t"]),
            "x_c": float(sample["x_c"]), "v_c": float(sample["v_c"]), "x_r": float(sample["x_r"]),
            "f_e": float(sample["f_e"]), "f_b": float(sample["f_b"]),
            "f_i": float(sample.get("f_i", 0.0)), "amplitude": float(sample.get("amplitude", 0.0)),
            "frequency": float(sample.get("frequency", 0.0)), "mode": mode,
            "mode_label": mode_label(mode), "fold_contact": bool(sample.get("fold_contact", False))}


PLOT_SCHEMA = {
    "type": "object", "title": "capsule_view/State",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "t": {"type": "number", "description": "model time [s]"},
        "x_c": {"type": "number", "description": "capsule position [m]"},
        "v_c": {"type": "number", "description": "capsule velocity [m/s]"},
        "x_r": {"type": "number", "description": "x_m - x_c [m]"},
        "f_e": {"type": "number", "description": "excitation force [N]"},
        "f_b": {"type": "number", "description": "fold resistance F_b / F_x [N]"},
        "f_i": {"type": "number", "description": "interaction force [N]"},
        "amplitude": {"type": "number", "description": "applied A [N]"},
        "frequency": {"type": "number", "description": "applied f [Hz]"},
        "mode": {"type": "integer", "description": "Table 3 mode index"},
        "mode_label": {"type": "string"},
        "fold_contact": {"type": "boolean"},
    },
}

CONTROLLER_SCHEMA = {
    "type": "object", "title": "capsule_view/Controller",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "phase": {"type": "integer", "description": "ControllerStatus.PHASE_*"},
        "phase_label": {"type": "string"},
        "commanded_amplitude": {"type": "number", "description": "[N]"},
        "commanded_frequency": {"type": "number", "description": "[Hz]"},
        "folds_crossed": {"type": "integer"},
        "v_avg": {"type": "number", "description": "[m/s]"},
        "x_c": {"type": "number", "description": "[m]"},
    },
}


def controller_row(t: float, st: Mapping[str, Any]) -> dict:
    return {"timestamp": stamp(t), "phase": int(st["phase"]), "phase_label": str(st["phase_label"]),
            "commanded_amplitude": float(st["commanded_amplitude"]),
            "commanded_frequency": float(st["commanded_frequency"]),
            "folds_crossed": int(st["folds_crossed"]), "v_avg": float(st["v_avg"]),
            "x_c": float(st["x_c"])}


# --- dict -> SDK objects ----------------------------------------------------------------

def _sdk():
    from foxglove import messages as m
    return m


def _conv(key: str, val: Any):
    m = _sdk()
    if key in ("timestamp", "lifetime"):
        cls = m.Timestamp if key == "timestamp" else m.Duration
        return cls(int(val["sec"]), int(val["nsec"]))
    if key == "pose":
        return m.Pose(position=m.Vector3(**val["position"]), orientation=m.Quaternion(**val["orientation"]))
    if key in ("size", "position", "translation"):
        return m.Vector3(**val)
    if key in ("orientation", "rotation"):
        return m.Quaternion(**val)
    if key == "color":
        return m.Color(**val)
    if key == "colors":
        return [m.Color(**c) for c in val]
    if key == "points":
        return [m.Point3(**p) for p in val]
    if key == "metadata":
        return [m.KeyValuePair(key=kv["key"], value=kv["value"]) for kv in val]
    if key == "type":
        return [m.LinePrimitiveLineType.LineStrip, m.LinePrimitiveLineType.LineLoop,
                m.LinePrimitiveLineType.LineList][int(val)]
    return val


_PRIMS = {"arrows": "ArrowPrimitive", "cubes": "CubePrimitive", "spheres": "SpherePrimitive",
          "cylinders": "CylinderPrimitive", "lines": "LinePrimitive", "texts": "TextPrimitive",
          "triangles": "TriangleListPrimitive"}


def _obj(clsname: str, d: Mapping[str, Any]):
    cls = getattr(_sdk(), clsname)
    return cls(**{k: _conv(k, v) for k, v in d.items()})


def to_sdk(scene: Mapping[str, Any]):
    """A scene dict -> foxglove.messages.SceneUpdate (TypeError on a field the schema lacks)."""
    m = _sdk()
    ents = []
    for e in scene["entities"]:
        kw = {}
        for k, v in e.items():
            kw[k] = [_obj(_PRIMS[k], p) for p in v] if k in _PRIMS else _conv(k, v)
        ents.append(m.SceneEntity(**kw))
    return m.SceneUpdate(deletions=[], entities=ents)


def transform_to_sdk(tf: Mapping[str, Any]):
    m = _sdk()
    return m.FrameTransform(**{k: _conv(k, v) for k, v in tf.items()})
