"""Crossing probability under a prior (`./capsule sweep crossing-probability`).

For each excitation (A, f, phase) N runs are drawn from a prior (prior.py) and run either open
loop (the model alone at constant (A, f) from the drawn initial state and drive phase) or closed
loop (closed_loop.run: the controller cruises into the fold, stalls and kicks with this
excitation alone as its crossing entry, starting the kick at drive phase `phase`). A run
crossed when x_c passed the fold's far end (capsule_model.analysis.crossed, the one
definition). Per excitation: k of n crossed, the Wilson 95 % interval of the probability, the
crossing-time distribution (10/50/90 % of the crossing runs) and the worst backward excursion
(how far behind its start x_c went before crossing, or over the run). Draw i is the same
intestine for every excitation (common random numbers: differences across the map are not
sampling noise of different patients).

Files (as the runs finish, so an interrupted sweep keeps them and a rerun with the same
settings resumes): runs.csv (one row per run), meta.json (the settings), and at the end
crossing_probability.csv (one row per excitation) and crossing_probability.png.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capsule_graph import exits

from .prior import Prior
from .sweeps import SweepInputError

Z95 = 1.959963984540054      # two-sided 95 % normal quantile
RUN_COLUMNS = ("amplitude_N", "frequency_Hz", "phase_rad", "sample", "crossed", "crossing_time_s",
               "backward_m", "error")
MAP_COLUMNS = ("amplitude_N", "frequency_Hz", "phase_rad", "n", "crossed", "p", "p_low", "p_high",
               "t_cross_p10_s", "t_cross_median_s", "t_cross_p90_s", "backward_worst_m", "backward_median_m",
               "errors")


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials: (centre +- half) with
    centre = (p + z^2/2n) / (1 + z^2/n), half = z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n)."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= k <= n:
        raise ValueError(f"wilson: k = {k} outside [0, n = {n}]")
    p = k / n
    d = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # at k = 0 (k = n) the interval ends at 0 (1) exactly; rounding would leave 1e-17
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


@dataclass(frozen=True)
class RunSettings:
    fold: str
    prior: Prior
    seed: int
    duration: float             # [s] of model time per run
    closed_loop: bool = False
    controller_map: str = ""    # closed loop: the deterministic map giving cruise and back-off


@dataclass
class ProbTask:
    settings: RunSettings
    sample: int
    excitations: list[tuple[float, float, float]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.excitations)


# --- the intestine of one draw ---------------------------------------------------------------

def check_fold(fold: str, prior: Prior) -> None:
    """SweepInputError unless `fold` is a fold the prior can vary."""
    from capsule_model.params import FOLD_CASES
    from capsule_model.presets import load_fold

    if load_fold(fold) is None:        # ParameterError for an unknown name
        raise SweepInputError("crossing-probability needs a fold (--fold case2..case5 or paper-fig2)")
    if prior.needs_refit and FOLD_CASES.get(fold.strip().lower()) is None:
        raise SweepInputError(f"--prior {prior.name}: varies the tissue (substrate or fold modulus, fold h or w), "
                              f"which needs the fold's geometry; --fold {fold} has none (use case2..case5)")


def draw_fold(fold: str, d: dict[str, float]):
    """(CapsuleParams, FoldFit) of draw d: a refit (Eq. 1-15) when the tissue differs from the
    preset's, else the stored fit; moved by fold_dx."""
    from capsule_model.params import FOLD_CASES, CapsuleParams, Fold
    from capsule_model.presets import fit_geometry, load_fold

    base = CapsuleParams()
    cp = base.replace(mu=base.mu * d["mu_factor"], E=base.E * d["substrate_E_factor"])
    if all(d[k] == 1.0 for k in ("substrate_E_factor", "fold_E_factor", "fold_h_factor", "fold_w_factor")):
        fit = load_fold(fold)
    else:
        g = FOLD_CASES[fold.strip().lower()]
        assert g is not None
        fit = fit_geometry(Fold(x_b=g.x_b, h=g.h * d["fold_h_factor"], w=g.w * d["fold_w_factor"],
                                E=g.E * d["fold_E_factor"]), cp)
    return cp, (fit.shifted(d["fold_dx"]) if d["fold_dx"] else fit)


def open_loop_run(s: RunSettings, d: dict[str, float], A: float, f: float, phase: float | None):
    """(crossed, crossing time [s] or None, backward excursion [m]) of one open-loop run."""
    from capsule_model.analysis import crossing_time
    from capsule_model.dynamics import Model, advance, initial_state

    cp, fit = draw_fold(s.fold, d)
    model = Model.build(cp, fit)
    far = fit.far_end
    st = initial_state(model, d["x_c0"], d["v_c0"], d["x_r0"], d["v_r0"],
                       phase=d["phase0"] if phase is None else phase, dt_out=1e-3)
    x0, low = st.x_c, st.x_c
    t = 0.0
    while t < s.duration - 1e-12:          # 1 s chunks from t = 0, as `classify` advances
        t = min(s.duration, t + 1.0)
        st, seg = advance(model, st, t, A, f, dt_out=1e-3)
        hit, tc = crossing_time(seg, far)
        if hit:
            before = seg.x_c[seg.t <= tc]
            low = min(low, float(before.min()) if len(before) else low)
            return True, tc, max(0.0, x0 - low)
        low = min(low, float(seg.x_c.min()))
    return False, None, max(0.0, x0 - low)


def closed_loop_run(s: RunSettings, d: dict[str, float], A: float, f: float, phase: float, sample: int):
    """The same for the controller in closed loop with this kick as its only crossing entry."""
    from capsule_control.crossing_map import CrossingEntry, CrossingMap
    from capsule_model.params import FOLD_CASES, CapsuleParams

    from .closed_loop import run

    cmap = CrossingMap.load(s.controller_map)
    cmap.crossing = [CrossingEntry(A, f, 1.0, 0.0, start_phase=phase)]
    base = CapsuleParams()
    key = s.fold.strip().lower()
    g = FOLD_CASES.get(key)
    if g is not None and any(d[k] != 1.0 for k in ("substrate_E_factor", "fold_E_factor", "fold_h_factor",
                                                 "fold_w_factor")):
        spec = (f"x_b={g.x_b + d['fold_dx']!r},h={g.h * d['fold_h_factor']!r},w={g.w * d['fold_w_factor']!r},"
                f"E={g.E * d['fold_E_factor']!r}")
    elif d["fold_dx"]:
        ref = FOLD_CASES["case2"]
        assert ref is not None
        spec = f"{key}@{ref.x_b + d['fold_dx']!r}"
    else:
        spec = key
    sim = {"capsule.mu": base.mu * d["mu_factor"], "capsule.E": base.E * d["substrate_E_factor"],
           "x_c0": d["x_c0"], "v_c0": d["v_c0"], "x_r0": d["x_r0"], "v_r0": d["v_r0"]}
    r = run(cmap, s.duration, fold=spec, sim=sim, until_past=0.005, late=0.3, seed=sample,
            controller={"attempts_per_candidate": 100, "give_up_time": s.duration, "kick_phase_spread": 0.0})
    tc = r.crossing_times()
    x0 = float(d["x_c0"])
    if tc and tc[-1] is not None:
        before = r.x_c[r.t <= tc[-1]]
        return True, tc[-1], max(0.0, x0 - float(before.min())) if len(before) else 0.0
    return False, None, max(0.0, x0 - float(r.x_c.min())) if len(r.x_c) else 0.0


def run_prob_task(task: ProbTask) -> list[tuple]:
    """Run one draw at every excitation of the task (picklable entry point for the executor)."""
    from capsule_model.dynamics import IntegrationError
    from capsule_model.params import ParameterError

    s = task.settings
    d = s.prior.draw(s.seed, task.sample)
    out = []
    for A, f, psi in task.excitations:
        try:
            if s.closed_loop:
                c, tc, back = closed_loop_run(s, d, A, f, psi, task.sample)
            else:
                c, tc, back = open_loop_run(s, d, A, f, None if math.isnan(psi) else psi)
            out.append((A, f, psi, task.sample, int(c), tc, back, ""))
        except (IntegrationError, ParameterError, ValueError) as exc:
            out.append((A, f, psi, task.sample, -1, None, float("nan"), f"{type(exc).__name__}: {exc}"))
    return out


def plan(settings: RunSettings, excitations: list[tuple[float, float, float]], samples: int,
         done: set[tuple[float, float, float, int]] | None = None, batch: int = 32) -> list[ProbTask]:
    """Tasks of one draw each over up to `batch` excitations (one fold refit per task), skipping (A, f, phase, i) in `done`."""
    done = done or set()
    tasks = []
    for i in range(samples):
        todo = [e for e in excitations if _key(*e, i) not in done]
        for j in range(0, len(todo), batch):
            tasks.append(ProbTask(settings, i, todo[j:j + batch]))
    return tasks


def _key(A: float, f: float, psi: float, i: int) -> tuple[float, float, float, int]:
    return (round(float(A), 12), round(float(f), 9), -1.0 if math.isnan(psi) else round(float(psi), 9), int(i))


# --- files -----------------------------------------------------------------------------------

class RunWriter:
    """runs.csv appended (and flushed) per finished task; a rerun with the same meta resumes.
    Times and excursions are written in full (repr): a resumed map equals an uninterrupted one."""

    def __init__(self, out: Path, meta: dict[str, Any], fresh: bool = False):
        self.out = Path(out)
        self.path = self.out / "runs.csv"
        meta_path = self.out / "meta.json"
        self.rows: list[tuple] = []
        if self.path.exists() and meta_path.exists() and not fresh:
            old = json.loads(meta_path.read_text())
            same = {k: v for k, v in old.items() if k not in ("command",)} == \
                {k: v for k, v in meta.items() if k not in ("command",)}
            if not same:
                raise SweepInputError(f"--out {str(self.out)!r} holds a crossing-probability sweep with other "
                                      f"settings (meta.json); give another --out or --fresh to start over")
            self.rows = read_runs(self.path)
            self._fh = open(self.path, "a")
        else:
            self._fh = open(self.path, "w")
            self._fh.write(",".join(RUN_COLUMNS) + "\n")
            meta_path.write_text(json.dumps(meta, indent=1) + "\n")
        self.resumed = len(self.rows)

    @property
    def done(self) -> set:
        return {_key(r[0], r[1], r[2], r[3]) for r in self.rows}

    def add(self, rows: list[tuple]) -> None:
        for r in rows:
            self.rows.append(r)
            A, f, psi, i, c, tc, back, err = r
            self._fh.write(f"{A:.9g},{f:.9g},{'' if math.isnan(psi) else f'{psi:.9g}'},{i},{c},"
                           f"{'' if tc is None else repr(float(tc))},{float(back)!r},{err.replace(',', ';')}\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def read_runs(path: Path) -> list[tuple]:
    rows = []
    with open(path) as fh:
        for r in csv.DictReader(fh):
            rows.append((float(r["amplitude_N"]), float(r["frequency_Hz"]),
                         float(r["phase_rad"]) if r["phase_rad"] else float("nan"), int(r["sample"]),
                         int(r["crossed"]), float(r["crossing_time_s"]) if r["crossing_time_s"] else None,
                         float(r["backward_m"]), r["error"]))
    return rows


def aggregate(rows: list[tuple], excitations: list[tuple[float, float, float]]) -> list[dict[str, Any]]:
    """One row per excitation (MAP_COLUMNS) from the runs; errored runs are counted, not used."""
    by: dict[tuple, list[tuple]] = {}
    for r in rows:
        by.setdefault(_key(r[0], r[1], r[2], 0)[:3], []).append(r)
    out = []
    for A, f, psi in excitations:
        rs = by.get(_key(A, f, psi, 0)[:3], [])
        ok = [r for r in rs if r[4] >= 0]
        n, k = len(ok), sum(r[4] for r in ok)
        lo, hi = wilson(k, n)
        tc = np.array([r[5] for r in ok if r[4] == 1 and r[5] is not None])
        back = np.array([r[6] for r in ok])
        q = np.quantile(tc, [0.1, 0.5, 0.9]) if len(tc) else [math.nan] * 3
        out.append({"amplitude_N": A, "frequency_Hz": f, "phase_rad": psi, "n": n, "crossed": k,
                    "p": k / n if n else math.nan, "p_low": lo, "p_high": hi,
                    "t_cross_p10_s": float(q[0]), "t_cross_median_s": float(q[1]), "t_cross_p90_s": float(q[2]),
                    "backward_worst_m": float(back.max()) if len(back) else math.nan,
                    "backward_median_m": float(np.median(back)) if len(back) else math.nan,
                    "errors": len(rs) - n})
    return out


def write_map(path: Path, table: list[dict[str, Any]]) -> None:
    with open(path, "w") as fh:
        fh.write(",".join(MAP_COLUMNS) + "\n")
        for row in table:
            vals = []
            for c in MAP_COLUMNS:
                v = row[c]
                vals.append("" if isinstance(v, float) and math.isnan(v) else
                            (str(v) if isinstance(v, int) else f"{v:.9g}"))
            fh.write(",".join(vals) + "\n")


# --- `./capsule sweep crossing-probability` --------------------------------------------------

def add_parser(sub) -> None:
    p = sub.add_parser("crossing-probability",
                       help="crossing probability with its Wilson 95 %% interval over (A, f[, phase]) under a prior")
    p.add_argument("--fold", required=True, help="fold preset: case2..case5 (or paper-fig2: position only)")
    p.add_argument("--prior", default="default", help="prior YAML (a file, or a name in config/priors/; default: default)")
    p.add_argument("--amplitude", required=True, help="START:STOP:STEP in N (or with mN suffixes), or one value")
    p.add_argument("--frequency", required=True, help="START:STOP:STEP in Hz, or one value")
    p.add_argument("--phase", help="drive phase(s) [rad], START:STOP:STEP or one value: open loop the phase at the "
                                   "start (overrides the prior's phase0), closed loop the kick's start phase "
                                   "(default: the prior's phase0 / the controller's kick_phase)")
    p.add_argument("--samples", type=int, required=True, help="runs per excitation N")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--duration", type=float, default=None,
                   help="model time per run [s] (default 5; closed loop: the controller's give-up time too)")
    p.add_argument("--closed-loop", action="store_true",
                   help="the controller in closed loop (cruise, stall, this kick) instead of the model at constant (A, f)")
    p.add_argument("--controller-map", default="config/crossing_map.yaml",
                   help="closed loop: the deterministic map giving the cruise (default config/crossing_map.yaml)")
    p.add_argument("--fresh", action="store_true", help="discard runs already in --out instead of resuming")
    p.add_argument("--out", help="output directory (default out/crossing-probability-<fold>)")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local process pool")
    p.add_argument("--scheduler-timeout", type=float, default=10.0, help="seconds to reach the scheduler (default 10)")
    p.add_argument("--workers", type=int, default=None, help="local pool size (default: usable cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def sweep_cli(a, argv: list[str], client: Any = None) -> int:
    """Run the sweep parsed into `a`; 0 complete, 130 interrupted (runs kept, resumable)."""
    import time

    from capsule_control.params import repo_root
    from capsule_model.params import validate_excitation

    from .executor import open_executor, run_resumable
    from .prior import load_prior
    from .sweeps import parse_range

    amps = parse_range(a.amplitude, "amplitude", "N")
    freqs = parse_range(a.frequency, "frequency", "Hz")
    for A in (amps.min(), amps.max()):
        for f in (freqs.min(), freqs.max()):
            validate_excitation(A, f)
    phases = parse_range(a.phase, "phase", "rad") if a.phase else None
    if phases is not None and (phases.min() < 0 or phases.max() > 2 * math.pi):
        raise SweepInputError(f"--phase {a.phase!r}: phases must lie in [0, 2 pi] rad")
    if a.samples < 1 or a.samples > 1_000_000:
        raise SweepInputError(f"--samples {a.samples}: must be in [1, 1000000]")
    if a.workers is not None and a.workers < 1:
        raise SweepInputError(f"--workers {a.workers}: must be at least 1")
    duration = 5.0 if a.duration is None else float(a.duration)
    if not 0 < duration <= 1e4:
        raise SweepInputError(f"--duration {a.duration}: must be in (0, 10000] s")
    prior = load_prior(a.prior)
    check_fold(a.fold, prior)
    cmap_path = ""
    if a.closed_loop:
        from capsule_control.crossing_map import CrossingMap
        cmap_path = str(Path(a.controller_map) if Path(a.controller_map).is_absolute()
                        else repo_root() / a.controller_map)
        try:
            CrossingMap.load(cmap_path)
        except ValueError as exc:
            raise SweepInputError(f"--controller-map: {exc}") from None
        if phases is None:
            from capsule_control.params import PARAMETERS
            phases = np.array([float(PARAMETERS["kick_phase"].default)])
    psis = list(phases) if phases is not None else [math.nan]
    excitations = [(float(A), float(f), float(p)) for p in psis for f in freqs for A in amps]
    settings = RunSettings(a.fold.strip().lower(), prior, int(a.seed), duration, bool(a.closed_loop), cmap_path)
    meta = {"command": "capsule sweep " + " ".join(argv), "kind": "crossing-probability", "fold": settings.fold,
            "prior": prior.to_json(), "seed": settings.seed, "samples": int(a.samples), "duration_s": duration,
            "closed_loop": settings.closed_loop, "controller_map": a.controller_map if a.closed_loop else "",
            "amplitudes_N": [float(x) for x in amps], "frequencies_Hz": [float(x) for x in freqs],
            "phases_rad": None if phases is None else [float(x) for x in phases]}
    from .cli import _out_dir
    out = _out_dir(a.out, f"out/crossing-probability-{settings.fold}")
    writer = RunWriter(out, meta, fresh=a.fresh)
    tasks = plan(settings, excitations, int(a.samples), writer.done)
    total = len(excitations) * int(a.samples)
    t0 = time.perf_counter()
    with open_executor(a.scheduler, a.workers, client=client, timeout=a.scheduler_timeout) as ex:
        complete = run_resumable(ex, run_prob_task, tasks, writer, total=total, initial=min(writer.resumed, total),
                                 desc=f"crossing-probability {settings.fold}", progress=not a.no_progress)
    wall = time.perf_counter() - t0
    table = aggregate([r for r in writer.rows if _key(r[0], r[1], r[2], r[3]) in
                       {_key(*e, i) for e in excitations for i in range(int(a.samples))}], excitations)
    write_map(out / "crossing_probability.csv", table)
    from .plotting import probability_png
    title = (f"fold {settings.fold}, prior {prior.name}, N = {a.samples}, "
             f"{'closed loop' if settings.closed_loop else 'open loop'}, {duration:g} s" + ("" if complete else " (partial)"))
    probability_png(table, out / "crossing_probability.png", title)
    n_err = sum(r["errors"] for r in table)
    print(f"{'complete' if complete else 'PARTIAL'}: {len(writer.rows)} runs ({writer.resumed} resumed) in "
          f"{wall:.1f} s{f', {n_err} failed integrations' if n_err else ''}; wrote {out / 'crossing_probability.csv'}, "
          f"{out / 'runs.csv'}, {out / 'crossing_probability.png'}")
    return exits.OK if complete else exits.INTERRUPTED
