"""`./capsule analyze`: what a recorded run did, from its bag: V_avg, per-phase progress, the
crossing events (capsule_model.analysis.CROSSING_EVENTS, the names the demo and the controller
use too), Table 3 mode occupancy, figures.

Topics are found by type: the state is the CapsuleStateBatch topic (full integrator
resolution) or else the CapsuleState topic; phases come from a ControllerStatus topic, the
commanded excitation from an ExcitationCommand topic, when present. The folds (where contact
begins, g_b, and where it ends, the far end that `crossed_at` is measured against) are the
recorded simulator's: its parameters in the bag's capsule_parameters record, through the
simulator's own configuration (capsule_sim.sim_config); `--fold`/`--fold-train` for a bag
without them. Here, not in capsule_bag (which reads and writes bags free of the model),
because the events need the model's fold geometry.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capsule_bag.loader import Run, load
from capsule_bag.msgdefs import mode_label
from capsule_bag.reader import BagError
from capsule_model.analysis import FoldCrossing, crossing_events, format_crossing
from capsule_graph import exits
from capsule_params.cli import Parser

STATE_TYPES = ("capsule_msgs/msg/CapsuleStateBatch", "capsule_msgs/msg/CapsuleState")
STATUS_TYPE = "capsule_msgs/msg/ControllerStatus"
COMMAND_TYPE = "capsule_msgs/msg/ExcitationCommand"


def find_topic(run: Run, types) -> str | None:
    for typ in (types if isinstance(types, tuple) else (types,)):
        for name, t in run.items():
            if t.type == typ and t.count:
                return name
    return None


@dataclass
class Summary:
    state_topic: str
    t0: float
    t1: float
    samples: int
    v_avg: float
    phases: dict[str, dict] = field(default_factory=dict)   # label -> {time, dx, v_avg}
    crossings: list[FoldCrossing] = field(default_factory=list)   # one per fold, or per episode
    modes: dict[str, float] = field(default_factory=dict)   # label -> fraction of samples
    folds_from: str = ""                                    # where the fold geometry came from

    @property
    def episodes(self):
        """Every fold contact episode, in time order."""
        return sorted((e for c in self.crossings for e in c.contact), key=lambda e: e.begin)

    def to_json(self) -> dict:
        return {"state_topic": self.state_topic, "t0": self.t0, "t1": self.t1, "samples": self.samples,
                "v_avg": self.v_avg, "phases": self.phases, "modes": self.modes, "folds_from": self.folds_from,
                "crossings": [c.to_json() for c in self.crossings]}


def state_columns(run: Run, topic: str) -> dict[str, np.ndarray]:
    s = run[topic]
    t = s["t"] if "t" in s else s["stamp"]
    order = np.argsort(t, kind="stable")
    return {k: np.asarray(v)[order] for k, v in s.items()
            if isinstance(v, np.ndarray) and v.dtype != object and len(v) == len(t)} | \
        {"t": np.asarray(t)[order]}


def recorded_folds(run: Run) -> list[tuple[float, float]] | None:
    """(g_b, far end) of each fold of the recorded simulator, in x order, from its parameters in
    the bag (the demo records them); None if the bag holds none."""
    import yaml

    from capsule_bag.rosbag2_format import PARAMS_RECORD
    text = run.metadata.get(PARAMS_RECORD, {}).get("/capsule_sim")
    if not text or text.startswith("#"):
        return None
    values = (yaml.safe_load(text) or {}).get("/capsule_sim", {}).get("ros__parameters", {})
    return fold_extents(values)


def fold_extents(values: dict) -> list[tuple[float, float]]:
    """(g_b, far end) of the folds the simulator builds from these parameters, in x order."""
    from capsule_sim.sim_config import PARAMETERS, build_config
    cfg = build_config({k: v for k, v in values.items() if k in PARAMETERS})   # not rclpy's own
    return sorted((f.g_b, f.far_end) for f in cfg.folds)


def summarize(run: Run, merge_gap: float = 0.05,
              folds: list[tuple[float, float]] | None = None) -> Summary:
    """The summary of a loaded run; `folds` ((g_b, far end) in x order) default to the recorded
    simulator's (recorded_folds); without any, the crossing events are the contact episodes
    alone (one entry per episode, no far end, so no crossed_at)."""
    topic = find_topic(run, STATE_TYPES)
    if topic is None:
        raise BagError(f"{run.path}: no CapsuleState or CapsuleStateBatch messages to analyze")
    s = state_columns(run, topic)
    t, x = s["t"], s["x_c"]
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    out = Summary(topic, float(t[0]), float(t[-1]), len(t),
                  float((x[-1] - x[0]) / span) if span > 0 else float("nan"))
    st = find_topic(run, STATUS_TYPE)
    if st is not None:
        c = run[st]
        ts, labels = c["stamp"], c["phase_label"]
        order = np.argsort(ts, kind="stable")
        ts, labels = ts[order], labels[order]
        bounds = np.append(ts, t[-1])
        for k, label in enumerate(labels):
            a, b = max(bounds[k], t[0]), min(bounds[k + 1], t[-1])
            if b <= a:
                continue
            p = out.phases.setdefault(str(label), {"time": 0.0, "dx": 0.0})
            p["time"] += float(b - a)
            p["dx"] += float(np.interp(b, t, x) - np.interp(a, t, x))
        for p in out.phases.values():
            p["v_avg"] = p["dx"] / p["time"] if p["time"] > 0 else float("nan")
    if folds is not None:
        out.folds_from = "given"
    else:
        folds = recorded_folds(run)
        out.folds_from = "recorded (capsule_parameters /capsule_sim)" if folds is not None else ""
    status = None
    if st is not None:
        status = (ts, labels)
    contact = s.get("fold_contact")
    if folds is None:   # no geometry: each contact episode stands alone
        from capsule_model.analysis import contact_episodes
        eps = contact_episodes(t, contact, x, merge_gap) if contact is not None else []
        out.folds_from = "none (give --fold or --fold-train): contact episodes only"
        out.crossings = [FoldCrossing(k, None, None, contact=[e]) for k, e in enumerate(eps, start=1)]
    else:
        out.crossings = crossing_events(t, x, folds, contact, status, merge_gap)
    if "mode" in s:
        modes, counts = np.unique(s["mode"], return_counts=True)
        out.modes = {mode_label(m): float(n) / len(t) for m, n in zip(modes, counts)}
    return out


def format_summary(sm: Summary) -> str:
    lines = [f"state: {sm.state_topic}, {sm.samples} samples, model time "
             f"{sm.t0:.4f} .. {sm.t1:.4f} s",
             f"V_avg over the run: {sm.v_avg * 1e3:.4f} mm/s"]
    if sm.phases:
        lines.append("V_avg per controller phase:")
        lines += [f"  {k:<10} {p['time']:8.3f} s  dx {p['dx'] * 1e3:9.4f} mm  "
                  f"V_avg {p['v_avg'] * 1e3:9.4f} mm/s" for k, p in sm.phases.items()]
    if sm.crossings:
        lines.append(f"crossing events (folds: {sm.folds_from}):")
        lines += [f"  {format_crossing(c)}" for c in sm.crossings]
    else:
        lines.append(f"crossing events: none (folds: {sm.folds_from or 'none'})")
    if sm.modes:
        lines.append("mode occupancy (Table 3):")
        lines += [f"  {k:<12} {v * 100:6.2f} %" for k, v in
                  sorted(sm.modes.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines)


def _save(fig, path: Path) -> Path:
    """One figure written (laid out, 110 dpi) and closed; its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figures(run: Run, sm: Summary, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import welch

    out.mkdir(parents=True, exist_ok=True)
    s = state_columns(run, sm.state_topic)
    t = s["t"]
    paths = []

    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
    ax[0].plot(t, s["x_c"] * 1e3, lw=0.8)
    ax[0].set_ylabel("x_c [mm]")
    for e in sm.episodes:
        ax[0].axvspan(e.begin, e.end if e.end is not None else t[-1], color="orange",
                      alpha=0.25, lw=0)
    cmd = find_topic(run, COMMAND_TYPE)
    ax[1].plot(t, s.get("amplitude", np.full_like(t, np.nan)) * 1e3, lw=0.8, label="applied")
    ax[2].plot(t, s.get("frequency", np.full_like(t, np.nan)), lw=0.8, label="applied")
    if cmd is not None:
        c = run[cmd]
        ax[1].step(c["stamp"], c["amplitude"] * 1e3, where="post", lw=0.8, label="commanded")
        ax[2].step(c["stamp"], c["frequency"], where="post", lw=0.8, label="commanded")
        ax[1].legend(loc="best", fontsize=8)
    ax[1].set_ylabel("A [mN]")
    ax[2].set_ylabel("f [Hz]")
    ax[2].set_xlabel("model time [s]")
    fig.suptitle("capsule position and excitation")
    paths.append(_save(fig, out / "xc_excitation.png"))

    fig, ax = plt.subplots(figsize=(6, 5))
    step = max(1, len(t) // 200_000)
    ax.plot(s["x_r"][::step] * 1e3, s["v_r"][::step] * 1e3, lw=0.3)
    ax.set_xlabel("x_r [mm]")
    ax.set_ylabel("v_r [mm/s]")
    ax.set_title("phase portrait (x_r, v_r)")
    paths.append(_save(fig, out / "phase_portrait.png"))

    fig, ax = plt.subplots(figsize=(7, 4.5))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    if len(t) >= 16 and dt > 0:
        f, pxx = welch(s["v_c"] - np.mean(s["v_c"]), fs=1.0 / dt,
                       nperseg=min(len(t), 1 << 14))
        if np.any(pxx[1:] > 0):
            ax.semilogy(f[1:], pxx[1:])
        else:
            ax.text(0.5, 0.5, "v_c is constant: no spectrum", ha="center",
                    transform=ax.transAxes)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of v_c [(m/s)^2/Hz]")
    ax.set_title("capsule velocity spectrum (Welch)")
    paths.append(_save(fig, out / "psd_vc.png"))
    return paths


def main(argv: list[str]) -> int:
    """argv[0] is the subcommand name."""
    p = Parser(prog="./capsule analyze", description=__doc__.split("\n")[0])
    p.add_argument("bag")
    p.add_argument("--out", help="directory for the PNGs (default: <bag>_analysis)")
    p.add_argument("--merge-gap", type=float, default=0.05, metavar="S",
                   help="fold contacts closer than S seconds are one episode")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fold", help="the run's fold (a simulator `fold` spec) when the bag does not record it")
    g.add_argument("--fold-train", metavar="FILE", help="the run's fold file (`folds: [...]`) when the bag does not record it")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object (no figures)")
    a = p.parse_args(argv[1:])
    import warnings

    from capsule_bag.reader import BagWarning
    from capsule_params import ParameterError
    folds = None
    if a.fold or a.fold_train:
        try:
            folds = fold_extents({"fold": a.fold_train or a.fold})
        except (ParameterError, ValueError, OSError) as e:
            print(f"analyze: {e}", file=sys.stderr)
            return exits.BAD_INPUT
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        try:
            run = load(a.bag)
            sm = summarize(run, a.merge_gap, folds)
        except BagError as e:
            print(f"analyze: {e}", file=sys.stderr)
            return exits.BAD_INPUT
        except (ParameterError, ValueError) as e:   # recorded simulator parameters it refuses
            print(f"analyze: {a.bag}: recorded simulator parameters: {e}", file=sys.stderr)
            return exits.BAD_INPUT
    if a.json:
        print(json.dumps(sm.to_json()))
        return exits.FAILED if run.problems else exits.OK
    print(format_summary(sm))
    bag = Path(a.bag)
    out = Path(a.out) if a.out else bag.with_name(bag.stem + "_analysis")
    for f in figures(run, sm, out):
        print(f"figure: {f}")
    if run.problems:
        print(f"analyze: {a.bag} is damaged, analysed what is readable: "
              + "; ".join(run.problems), file=sys.stderr)
        return exits.FAILED
    return exits.OK
