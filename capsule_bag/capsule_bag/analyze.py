"""`./capsule analyze`: what a recorded run did, from the recorded data only (no model import).

Topics are found by type: the state is the CapsuleStateBatch topic (full integrator
resolution) or else the CapsuleState topic; phases come from a ControllerStatus topic, the
commanded excitation from an ExcitationCommand topic, when present.
"""
from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .loader import Run, load
from .msgdefs import msg_text
from .reader import BagError

STATE_TYPES = ("capsule_msgs/msg/CapsuleStateBatch", "capsule_msgs/msg/CapsuleState")
STATUS_TYPE = "capsule_msgs/msg/ControllerStatus"
COMMAND_TYPE = "capsule_msgs/msg/ExcitationCommand"


@lru_cache(maxsize=1)
def _mode_labels() -> dict[int, str]:
    # the bag imports no model, so its Table 3 labels come from the message's own constants
    # (MODE_CK1_VCP_CB=9 -> "Ck1-Vcp-Cb"); tests/test_one_definition.py holds the model's to them
    text = msg_text("capsule_msgs/msg/CapsuleState")
    return {int(v): "-".join(w.capitalize() for w in name.split("_"))
            for name, v in re.findall(r"^\s*uint8\s+MODE_(\w+)\s*=\s*(\d+)", text, re.M)}


def mode_label(m: int) -> str:
    """Table 3 label of a mode index (6*sigma + 2*delta + theta), as CapsuleState.msg names it."""
    return _mode_labels().get(int(m), f"?{int(m)}")


def find_topic(run: Run, types) -> str | None:
    for typ in (types if isinstance(types, tuple) else (types,)):
        for name, t in run.items():
            if t.type == typ and t.count:
                return name
    return None


@dataclass
class Episode:
    begin: float
    end: float | None          # None: still in contact when the recording ends
    x_begin: float
    x_end: float | None

    @property
    def left_forward(self) -> bool:
        """Contact (the recorded H_fold flag) ended with the capsule ahead of where it began.
        Contact begins at the fold's near end and ends at one of its two ends, so this is the
        recording's reading of `capsule_model.analysis.crossed` (x_c past the far end), which
        needs the fold's geometry that a bag does not carry (and the bag imports no model)."""
        return self.end is not None and self.x_end is not None and self.x_end > self.x_begin


@dataclass
class Summary:
    state_topic: str
    t0: float
    t1: float
    samples: int
    v_avg: float
    phases: dict[str, dict] = field(default_factory=dict)   # label -> {time, dx, v_avg}
    episodes: list[Episode] = field(default_factory=list)
    modes: dict[str, float] = field(default_factory=dict)   # label -> fraction of samples


def state_columns(run: Run, topic: str) -> dict[str, np.ndarray]:
    s = run[topic]
    t = s["t"] if "t" in s else s["stamp"]
    order = np.argsort(t, kind="stable")
    return {k: np.asarray(v)[order] for k, v in s.items()
            if isinstance(v, np.ndarray) and v.dtype != object and len(v) == len(t)} | \
        {"t": np.asarray(t)[order]}


def contact_episodes(t, contact, x_c, merge_gap: float = 0.05) -> list[Episode]:
    """Fold contact intervals (gaps shorter than merge_gap joined): impacts make contact
    flicker while a fold is being crossed."""
    c = np.asarray(contact, dtype=bool)
    if not c.any():
        return []
    edges = np.diff(c.astype(np.int8), prepend=0, append=0)
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]   # ends exclusive
    spans: list[list[int]] = []
    for a, b in zip(starts, ends):
        if spans and t[a] - t[spans[-1][1] - 1] < merge_gap:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    out = []
    for a, b in spans:
        open_end = b >= len(t)
        out.append(Episode(float(t[a]), None if open_end else float(t[b]), float(x_c[a]),
                           None if open_end else float(x_c[b])))
    return out


def summarize(run: Run, merge_gap: float = 0.05) -> Summary:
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
    if "fold_contact" in s:
        out.episodes = contact_episodes(t, s["fold_contact"], x, merge_gap)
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
    if sm.episodes:
        lines.append("fold contact:")
        for e in sm.episodes:
            if e.end is None:
                lines.append(f"  from {e.begin:.4f} s: still in contact at the end")
            else:
                verdict = (f"crossed forward in {e.end - e.begin:.4f} s" if e.left_forward
                           else "left backward")
                lines.append(f"  {e.begin:.4f} .. {e.end:.4f} s: {verdict}")
    else:
        lines.append("fold contact: none")
    if sm.modes:
        lines.append("mode occupancy (Table 3):")
        lines += [f"  {k:<12} {v * 100:6.2f} %" for k, v in
                  sorted(sm.modes.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines)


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
    fig.tight_layout()
    paths.append(out / "xc_excitation.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 5))
    step = max(1, len(t) // 200_000)
    ax.plot(s["x_r"][::step] * 1e3, s["v_r"][::step] * 1e3, lw=0.3)
    ax.set_xlabel("x_r [mm]")
    ax.set_ylabel("v_r [mm/s]")
    ax.set_title("phase portrait (x_r, v_r)")
    fig.tight_layout()
    paths.append(out / "phase_portrait.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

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
    fig.tight_layout()
    paths.append(out / "psd_vc.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def analyze_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="capsule analyze", description=__doc__.split("\n")[0])
    p.add_argument("bag")
    p.add_argument("--out", help="directory for the PNGs (default: <bag>_analysis)")
    p.add_argument("--merge-gap", type=float, default=0.05, metavar="S",
                   help="fold contacts closer than S seconds are one episode")
    a = p.parse_args(argv)
    import warnings

    from .reader import BagWarning
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        try:
            run = load(a.bag)
            sm = summarize(run, a.merge_gap)
        except BagError as e:
            print(f"analyze: {e}", file=sys.stderr)
            return 2
    print(format_summary(sm))
    bag = Path(a.bag)
    out = Path(a.out) if a.out else bag.with_name(bag.stem + "_analysis")
    for f in figures(run, sm, out):
        print(f"figure: {f}")
    if run.problems:
        print(f"analyze: {a.bag} is damaged, analysed what is readable: "
              + "; ".join(run.problems), file=sys.stderr)
        return 1
    return 0
