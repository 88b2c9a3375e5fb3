"""Offline picture of the view's scene (side view x-z) from the same scene dicts the server
sends, with matplotlib: `python -m capsule_view.render BAG T OUT.png [--fold SPEC]`.
Used for the README screenshot, where the Foxglove app itself cannot run."""
from __future__ import annotations

from capsule_graph import exits, topics as T

import sys

import numpy as np


def render(dyn: dict, static: dict, out: str, x_range: tuple[float, float]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle
    mm = 1e3
    fig, ax = plt.subplots(figsize=(9, 3.6), dpi=120)
    for e in static["entities"]:
        for ln in e.get("lines", []):
            c = ln["color"]
            ax.plot([p["x"] * mm for p in ln["points"]], [p["z"] * mm for p in ln["points"]],
                    color=(c["r"], c["g"], c["b"]), lw=2)
        for t in e.get("texts", []):
            p = t["pose"]["position"]
            ax.text(p["x"] * mm, p["z"] * mm + 0.5, t["text"], ha="center", fontsize=7)
    ents = {e["id"]: e for e in dyn["entities"]}
    for s in ents["capsule"]["spheres"]:
        p, c = s["pose"]["position"], s["color"]
        ax.add_patch(Circle((p["x"] * mm, p["z"] * mm), s["size"]["x"] * mm / 2, color=(c["r"], c["g"], c["b"], 0.35)))
    for cy, ent in ((ents["capsule"]["cylinders"][0], "capsule"), (ents["magnet"]["cylinders"][0], "magnet")):
        p, sz, c = cy["pose"]["position"], cy["size"], cy["color"]
        ax.add_patch(Rectangle(((p["x"] - sz["z"] / 2) * mm, (p["z"] - sz["x"] / 2) * mm), sz["z"] * mm, sz["x"] * mm,
                               color=(c["r"], c["g"], c["b"], c["a"] if ent == "magnet" else 0.35)))
    for cu in ents["gaps"]["cubes"]:
        p, sz, c = cu["pose"]["position"], cu["size"], cu["color"]
        ax.add_patch(Rectangle(((p["x"] - sz["x"] / 2) * mm, (p["z"] - sz["z"] / 2) * mm), sz["x"] * mm, sz["z"] * mm,
                               color=(c["r"], c["g"], c["b"])))
    for ln in ents["gaps"]["lines"]:
        ax.plot([q["x"] * mm for q in ln["points"]], [q["z"] * mm for q in ln["points"]], color="0.4", lw=1)
    for a in ents["forces"]["arrows"]:
        p, c = a["pose"]["position"], a["color"]
        sign = -1 if a["pose"]["orientation"]["z"] == 1.0 else 1
        L = (a["shaft_length"] + a["head_length"]) * mm * sign
        ax.annotate("", xy=(p["x"] * mm + L, p["z"] * mm), xytext=(p["x"] * mm, p["z"] * mm),
                    arrowprops=dict(arrowstyle="->", color=(c["r"], c["g"], c["b"]), lw=2))
    t = ents["status"]["texts"][0]
    ax.text(t["pose"]["position"]["x"] * mm, t["pose"]["position"]["z"] * mm, t["text"], fontsize=7, ha="center", va="bottom")
    ax.set_xlim(x_range[0] * mm, x_range[1] * mm)
    ax.set_ylim(-2, 32)
    ax.set_aspect("equal")
    ax.set_xlabel("x along the intestine [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_title("capsule view: scene of /view/scene + /view/intestine (side view)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)


def main(argv: list[str]) -> int:
    import capsule_bag
    from . import folds as fm
    from . import scene as sc
    bag, t, out = argv[0], float(argv[1]), argv[2]
    fold = argv[argv.index("--fold") + 1] if "--fold" in argv else "case3"
    b = capsule_bag.load(bag, topics=[T.STATE_BATCH.name, T.CONTROLLER_STATUS.name])
    st = b[T.STATE_BATCH.name]
    i = int(np.searchsorted(st["t"], t))
    sample = {k: st[k][i].item() for k in ("t", "x_c", "v_c", "x_r", "f_e", "f_b", "mode", "fold_contact")}
    ctl = b.get(T.CONTROLLER_STATUS.name)
    phase, cmd = "", None
    if ctl is not None and ctl.count:
        j = max(0, int(np.searchsorted(ctl.messages["stamp"], t)) - 1)
        phase = str(ctl.messages["phase_label"][j])
        cmd = (float(ctl.messages["commanded_amplitude"][j]), float(ctl.messages["commanded_frequency"][j]))
    folds = fm.shapes([fold])
    x0 = sample["x_c"]
    render(sc.capsule_scene(sample, controller_phase=phase, commanded=cmd),
           sc.intestine_scene(folds, x0 - 0.04, x0 + 0.03), out, (x0 - 0.035, x0 + 0.02))
    return exits.OK


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
