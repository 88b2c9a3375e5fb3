"""Figures in the paper's style: bifurcation diagrams (Figs. 3, 6-8), crossing maps (Fig. 12a),
continuation branches (Fig. 10a) and the V_avg = 0 curve in (A, f) (Fig. 11a). Headless (Agg)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

# Background per motion, as in the paper: red backward, green forward, yellow forward stopped
# by the fold, blue backward stopped by the fold.
MOTION_COLOURS = {"backward": "#f9cccc", "forward": "#cdeccd", "forward_stopped": "#fbf1b0",
                  "backward_stopped": "#cbdff9", "stopped": "#e6e6e6", "undecided": "#ffffff"}
MOTION_LABELS = {"backward": "backward", "forward": "forward", "forward_stopped": "forward, stopped by the fold",
                 "backward_stopped": "backward, stopped by the fold", "stopped": "stuck",
                 "undecided": "undecided"}
# Points per attractor: red, blue, green for the first, second, third coexisting attractor.
ATTRACTOR_COLOURS = ("#d62728", "#1f4fd6", "#1a9e1a", "#8c564b", "#9467bd")


def bifurcation_png(data: dict, path, title: str = "") -> None:
    """data: sweeps.load_results() of a bifurcation sweep."""
    A = data["amplitude"] * 1e3
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    rest = data["sweep"] == "rest"
    if np.any(rest):
        a_rest = np.sort(A[rest])
        step = float(np.median(np.diff(a_rest))) if len(a_rest) > 1 else 1.0
        for a, m in zip(A[rest], data["motion"][rest]):
            ax.axvspan(a - step / 2, a + step / 2, color=MOTION_COLOURS.get(str(m), "#ffffff"), lw=0, zorder=0)
    att = data["attractor"]
    for k in sorted(set(int(v) for v in att), reverse=True):
        xs, ys = [], []
        for i in np.nonzero(att == k)[0]:
            v = data["poincare"][i]
            xs.append(np.full(len(v), A[i]))
            ys.append(v)
        if xs:
            ax.scatter(np.concatenate(xs), np.concatenate(ys), s=0.6, lw=0,
                       color=ATTRACTOR_COLOURS[max(k, 0) % len(ATTRACTOR_COLOURS)], zorder=2 + (k == 0))
    motions = [m for m in MOTION_COLOURS if m in set(str(x) for x in data["motion"][rest])]
    handles = [Patch(color=MOTION_COLOURS[m], label=MOTION_LABELS[m]) for m in motions]
    handles += [plt.Line2D([], [], ls="", marker="o", ms=3, color=ATTRACTOR_COLOURS[k],
                           label=("from rest" if k == 0 else f"coexisting attractor {k}"))
                for k in sorted(set(int(v) for v in att)) if k >= 0]
    ax.legend(handles=handles, fontsize=7, loc="upper left", framealpha=0.85)
    ax.set_xlabel("A [mN]")
    ax.set_ylabel("v_r at phase 2πn [m/s]")
    if len(A):
        ax.set_xlim(A.min() - 0.5, A.max() + 0.5)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def crossing_map_png(grid: dict, path, title: str = "", curve: np.ndarray | None = None) -> None:
    """grid: crossing_map.grid(); curve: optional (N, 2) of (A [N], f [Hz]) with V_avg = 0."""
    A = grid["amplitude"] * 1e3
    f = grid["frequency"]
    c = grid["crossed"].astype(float)
    c[c < 0] = np.nan
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)

    def edges(v):
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])

    cmap = matplotlib.colors.ListedColormap(["#f4a6a6", "#a8dba8"])
    ax.pcolormesh(edges(A), edges(f), c, cmap=cmap, vmin=0, vmax=1, shading="flat")
    handles = [Patch(color="#a8dba8", label="crossed (from rest)"), Patch(color="#f4a6a6", label="not crossed")]
    if curve is not None and len(curve):
        ax.plot(curve[:, 0] * 1e3, curve[:, 1], "k-", lw=1.5)
        handles.append(plt.Line2D([], [], color="k", label="V_avg = 0 (continuation)"))
    ax.legend(handles=handles, fontsize=7, loc="upper left")
    ax.set_xlabel("A [mN]")
    ax.set_ylabel("f [Hz]")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def branch_png(branches, special, path, title: str = "") -> None:
    """V_avg against A along continuation branches, solid stable, dashed unstable (Fig. 10a)."""
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    for pts in branches:
        if not pts:
            continue
        A = np.array([p.amplitude for p in pts]) * 1e3
        V = np.array([p.v_avg for p in pts]) * 1e3
        st = np.array([p.stable for p in pts])
        for i in range(len(pts) - 1):
            ax.plot(A[i:i + 2], V[i:i + 2], "b-" if (st[i] and st[i + 1]) else "b--", lw=1.3)
    marks = {"fold": ("ko", "F"), "period_doubling": ("ms", "PD"), "v_avg_zero": ("r^", "P0")}
    for s in special:
        m, lab = marks[s.type]
        ax.plot(s.amplitude * 1e3, s.v_avg * 1e3, m, ms=6)
        ax.annotate(f"{lab} {s.amplitude * 1e3:.3f}", (s.amplitude * 1e3, s.v_avg * 1e3), fontsize=7,
                    xytext=(4, 4), textcoords="offset points")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("A [mN]")
    ax.set_ylabel("V_avg [mm/s]")
    ax.set_title(title + "  (solid: stable, dashed: unstable)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def two_parameter_png(points, path, title: str = "", crossing: dict | None = None) -> None:
    if crossing is not None:
        crossing_map_png(crossing, path, title, np.array([[p.amplitude, p.frequency] for p in points]))
        return
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
    ax.plot([p.amplitude * 1e3 for p in points], [p.frequency for p in points], "k-")
    ax.set_xlabel("A [mN]")
    ax.set_ylabel("f [Hz]")
    ax.set_title(title + "  V_avg = 0", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def probability_png(table: list[dict], path, title: str = "") -> None:
    """Crossing probability with its Wilson 95 % interval (probability.aggregate rows). One
    excitation axis varying: p against it with the interval as error bars; two: heatmaps of p
    and of the interval's lower bound, each cell labelled 'low-high'."""
    A = np.array([r["amplitude_N"] for r in table]) * 1e3
    F = np.array([r["frequency_Hz"] for r in table])
    P = np.array([r["phase_rad"] for r in table])
    p = np.array([r["p"] for r in table], dtype=float)
    lo = np.array([r["p_low"] for r in table])
    hi = np.array([r["p_high"] for r in table])
    axes = [(name, v) for name, v in (("A [mN]", A), ("f [Hz]", F), ("kick / start phase [rad]", P))
            if len(np.unique(v[~np.isnan(v)])) > 1]
    if len(axes) <= 1:
        name, x = axes[0] if axes else ("A [mN]", A)
        fig, ax = plt.subplots(figsize=(8, 4), dpi=110)
        ax.errorbar(x, p, yerr=[np.clip(np.nan_to_num(p - lo), 0, None), np.clip(np.nan_to_num(hi - p), 0, None)], fmt="o", ms=4, capsize=3,
                    color="#1f4fd6", ecolor="#7f9fe6", label="p (Wilson 95 % interval)")
        ax.set_xlabel(name)
        ax.set_ylabel("crossing probability")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    else:
        (xn, x), (yn, y) = axes[0], axes[1]
        xs, ys = np.unique(x), np.unique(y)
        grids = []
        for v in (p, lo):
            g = np.full((len(ys), len(xs)), np.nan)
            for xi, yi, vi in zip(x, y, v):
                g[np.searchsorted(ys, yi), np.searchsorted(xs, xi)] = vi
            grids.append(g)
        fig, axs = plt.subplots(1, 2, figsize=(12, 4.8), dpi=110)
        for ax, g, lab in zip(axs, grids, ("crossing probability p", "lower bound of the 95 % interval")):
            im = ax.imshow(g, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis",
                           extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7, rotation=90 if len(xs) > 12 else 0)
            ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys], fontsize=7)
            ax.set_xlabel(xn)
            ax.set_ylabel(yn)
            ax.set_title(lab, fontsize=9)
            fig.colorbar(im, ax=ax)
        if len(xs) * len(ys) <= 80:
            for xi, yi, pi, l_, h_ in zip(x, y, p, lo, hi):
                axs[0].text(np.searchsorted(xs, xi), np.searchsorted(ys, yi), f"{l_:.2f}-{h_:.2f}", ha="center",
                            va="center", fontsize=6, color="k" if pi > 0.6 else "w")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
