"""The virtual trial (`./capsule trial`): control strategies run through one seeded population of
intestine segments, each a train of folds drawn from a segment prior, in closed loop without ROS.

A run is closed_loop.run (the simulator's loop body: model, simulated coil driver with its
limits and watchdog; commands a chunk late at random, as over ROS) with the strategy as its
controller, on one segment (segment_prior.Segment: friction, substrate, start state, drive
phase, folds). It ends when the last fold is crossed, when a fold is not crossed within
`fold_budget` of model time after the previous one (or the start), when the controller gives
up (ABORTED) or when the coil faults. Crossed = x_c past the fold's far end
(capsule_model.analysis.crossed, on the 1 kHz samples of the run). Per run: folds crossed,
the failing fold and why, model times, transit speed (distance from the start to the last
fold's far end over the time it took), time per fold, boost time (applied A above the
continuous limit), effort (integral of A^2 dt over the applied pieces, exact for their linear
ramps), worst backward excursion (deepest drop of x_c below its running maximum).

The population is the same for every strategy: segment i of population seed S has seed
S * SEED_STRIDE + i and is drawn from it alone, on any executor. runs.csv grows as runs finish
(a rerun of the same command resumes); at the end strategies.csv, strategies.md (the table side
by side, the failures with seed, fold and reason) and trial.png.

Strategies: the suite's controller with its deterministic map (`controller`), with the
probability map (`controller-probability`), its fixed cruise without fold logic
(`fixed-cruise`), and the best open-loop constant excitation within the coil's continuous limit
(`open-loop`: one (A, f) chosen the paper's way, from a crossing map of Table 2's folds, see
choose_open_loop). A lab adds one as `FILE.py:Class` or an entry point in the group
`capsule_analysis.trial_strategies`: a class built as Class(ControllerConfig, CrossingMap)
with the controller's interface (on_driver_status(DriverInfo), on_state(t, x_c, v_c) ->
Command | None, phase, message, events, boost_time_used).
"""
from __future__ import annotations

import csv
import functools
import json
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from capsule_graph import exits
from capsule_params.cli import Parser

from .segment_prior import SEED_STRIDE, Segment, SegmentPrior, load_segment_prior, segment_seed
from .sweeps import SweepInputError

BUILTIN = ("controller", "controller-probability", "fixed-cruise", "open-loop")
ENTRY_POINT_GROUP = "capsule_analysis.trial_strategies"
DEFAULT_MAP = "config/crossing_map.yaml"
# the closed-loop probability map of the controller's kicks (docs/analyses.md: case 3 under the
# default prior, N = 8 per kick); the only one the suite ships
DEFAULT_PROBABILITY_MAP = "docs/figures/crossing-probability-kick-case3.csv"
FOLD_BUDGET = 15.0       # [s] model time per fold from the previous crossing (or the start)
LATE = 0.3               # fraction of commands a chunk late (closed_loop.run's `late`, as mapgen)
BACKED_UP = 0.005        # [m] behind a fold's contact start: thrown back (the controller's near_distance)
RUN_COLUMNS = ("strategy", "index", "seed", "success", "folds", "folds_crossed", "failed_fold", "reason",
               "model_time_s", "transit_time_s", "distance_m", "transit_speed_m_s", "time_per_fold_s",
               "boost_time_s", "effort_N2s", "backward_worst_m", "kicks", "crossing_times_s")
TABLE_COLUMNS = ("strategy", "n", "success", "p", "p_low", "p_high", "folds_crossed_mean", "folds_crossed_min",
                 "transit_speed_median_mm_s", "time_per_fold_median_s", "boost_time_mean_s",
                 "effort_mean_N2s", "effort_per_fold_N2s", "backward_worst_mm", "backward_median_mm",
                 "kicks_per_fold", "errors")


@dataclass(frozen=True)
class TrialSettings:
    prior: SegmentPrior
    folds: int
    fold_budget: float = FOLD_BUDGET
    cmap_path: str = ""
    probability_map: str = ""
    open_loop: tuple[float, float] = (0.0, 0.0)      # (A [N], f [Hz]) of the open-loop strategy
    late: float = LATE


@dataclass
class TrialTask:
    settings: TrialSettings
    strategy: str
    items: list[tuple[int, int]] = field(default_factory=list)   # (index, segment seed)

    def __len__(self) -> int:
        return len(self.items)


# --- one segment ---------------------------------------------------------------------------

def fold_fit(f, cp, table=None):
    """Eq. 15 of a drawn fold for capsule/substrate `cp`: Table 2's stored preset when the fold is a
    Table-2 case on Table 1's substrate (the fit the rest of the suite uses), else the fold
    table's fit (fold_table.py) inside its box, else the exact fit (Eq. 1-15, seconds)."""
    from capsule_model.params import FOLD_CASES, CapsuleParams, Fold
    from capsule_model.presets import _contact_is_table1, fit_geometry, load_fold

    from . import fold_table

    ref = FOLD_CASES["case2"]
    assert ref is not None
    if _contact_is_table1(cp):
        for name, g in FOLD_CASES.items():
            if g is not None and (g.h, g.w, g.E) == (f.h, f.w, f.E):
                base = load_fold(name)
                assert base is not None
                return base.shifted(f.x_b - ref.x_b) if f.x_b != ref.x_b else base
    table = table or fold_table.default_table()
    only_e = all(getattr(cp, k) == getattr(CapsuleParams(), k) for k in ("R", "L", "H", "m_m", "m_c"))
    if only_e and table.covers(f.h, f.w, f.E, cp.E):
        return table.fit(f.h, f.w, f.E, cp.E, f.x_b)
    return fit_geometry(Fold(x_b=f.x_b, h=f.h, w=f.w, E=f.E), cp)


def segment_config(seg: Segment, table=None):
    """The simulator's configuration (capsule_sim.sim_config.SimConfig) of a drawn segment."""
    from capsule_model import Model
    from capsule_model.params import CapsuleParams
    from capsule_sim.sim_config import build_config

    base = CapsuleParams()
    cfg = build_config({"fold": "none", "capsule.mu": base.mu * seg.mu_factor,
                        "capsule.E": base.E * seg.substrate_E_factor, "x_c0": seg.x_c0, "v_c0": seg.v_c0,
                        "x_r0": seg.x_r0, "v_r0": seg.v_r0})
    cp = cfg.model.params
    fits = [fold_fit(f, cp, table) for f in seg.folds]
    model = Model.build(cp, fits, rtol=cfg["rtol"], max_step=cfg["max_step"])
    return replace(cfg, model=model, folds=fits)


def resolve_strategy(name: str):
    """A lab's strategy class: FILE.py:Class, module:Class or an entry point name (SweepInputError if none)."""
    import importlib
    import importlib.util
    from importlib.metadata import entry_points

    if ":" in name:
        mod, _, cls = name.rpartition(":")
        try:
            if mod.endswith(".py"):
                key = f"capsule_trial_strategy_{Path(mod).stem}"
                module = sys.modules.get(key)
                if module is None:
                    spec = importlib.util.spec_from_file_location(key, mod)
                    if spec is None or spec.loader is None or not Path(mod).is_file():
                        raise ImportError(f"no file {mod}")
                    module = importlib.util.module_from_spec(spec)
                    # registered before it runs: dataclasses (and pickling) look the module up
                    sys.modules[key] = module
                    try:
                        spec.loader.exec_module(module)
                    except BaseException:
                        del sys.modules[key]
                        raise
            else:
                module = importlib.import_module(mod)
            return getattr(module, cls)
        except (ImportError, AttributeError, SyntaxError) as exc:
            raise SweepInputError(f"--strategy {name!r}: not an importable FILE.py:Class or module:Class ({exc})") from None
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            return ep.load()
    raise SweepInputError(f"--strategy {name!r}: one of {', '.join(BUILTIN)}, an entry point of "
                          f"{ENTRY_POINT_GROUP}, or FILE.py:Class")


@functools.lru_cache(maxsize=4)
def _map(path: str):
    """The crossing map, parsed once per process (the controller only reads it)."""
    from capsule_control.crossing_map import CrossingMap

    return CrossingMap.load(path)


def make_strategy(name: str, s: TrialSettings):
    """(controller object or None, fixed Command or None) of a strategy."""
    from capsule_control.crossing_map import load_probability_map
    from capsule_control.logic import Command, ControllerConfig, FoldCrossingController

    cmap = _map(s.cmap_path)
    if name == "controller":
        return FoldCrossingController(ControllerConfig.from_mapping({}), cmap), None
    if name == "controller-probability":
        pm = cmap.with_probabilities(load_probability_map(s.probability_map), s.probability_map)
        return FoldCrossingController(ControllerConfig.from_mapping({}), pm), None
    if name == "fixed-cruise":
        return FoldCrossingController(ControllerConfig.from_mapping({"fixed_cruise": True}), cmap), None
    if name == "open-loop":
        return None, Command(*s.open_loop)
    cls = resolve_strategy(name)
    return cls(ControllerConfig.from_mapping({}), cmap), None


def _effort_boost(pieces, a_cont: float) -> tuple[float, float]:
    """(integral of A^2 dt [N^2 s], time with A above a_cont [s]) over linear pieces of A."""
    effort = boost = 0.0
    for p in pieces:
        T, a0, a1 = p.t1 - p.t0, p.amplitude0, p.amplitude1
        if T <= 0:
            continue
        effort += T * (a0 * a0 + a0 * a1 + a1 * a1) / 3.0
        lo, hi = min(a0, a1), max(a0, a1)
        if lo > a_cont:
            boost += T
        elif hi > a_cont:
            boost += T * (hi - a_cont) / (hi - lo)
    return effort, boost


def run_segment(s: TrialSettings, strategy: str, index: int, seed: int, recorder=None,
                table=None) -> dict[str, Any]:
    """One strategy through one segment: a runs.csv row (dict of RUN_COLUMNS). `recorder(runner,
    segment, strategy)`: an object whose add(chunk, controller) sees every chunk and close() the
    end (the bag of `--replay --bag`, capsule_bringup.trial.TrialBag)."""
    from capsule_coil.contract import DriverState
    from capsule_control.logic import Phase
    from capsule_model.analysis import crossed
    from capsule_model.dynamics import IntegrationError
    from capsule_sim.sim_runner import SimRunner

    from .closed_loop import run

    seg = s.prior.draw(seed, s.folds)
    row: dict[str, Any] = {"strategy": strategy, "index": index, "seed": seed, "folds": s.folds}
    runner = SimRunner(segment_config(seg, table))
    runner.driver.phase = float(seg.phase0) % (2 * math.pi)   # the coil's drive phase at t = 0
    ctrl, fixed = make_strategy(strategy, s)
    far = [f.far_end for f in runner.config.folds]
    starts = [f.g_b for f in runner.config.folds]
    a_cont = runner.driver.limits.continuous_amplitude
    stride = max(1, int(round(1e-3 / runner.dt)))
    pieces: list = []
    st = {"k": 0, "t_prev": 0.0, "why": "", "xmax": -math.inf}
    writer = recorder(runner, seg, strategy) if recorder is not None else None

    def on_chunk(ch, c) -> bool:
        pieces.extend(ch.pieces)
        if writer is not None:
            writer.add(ch, c)
        t, x = ch.seg.t[::stride], ch.seg.x_c[::stride]
        if len(x):
            st["xmax"] = max(st["xmax"], float(x.max()))
        while st["k"] < len(far):
            tc = crossed(t, x, far[st["k"]])
            if tc is None:
                break
            st["k"] += 1
            st["t_prev"] = tc
            st["xmax"] = float(x.max())
        if st["k"] >= len(far):
            return True
        if runner.driver.state == DriverState.FAULT:
            st["why"] = f"coil fault: {runner.driver.fault_reason}"
            return True
        if c is not None and int(getattr(c, "phase", -1)) == int(Phase.ABORTED):
            st["why"] = "gave up"
            return True
        if ch.t1 >= st["t_prev"] + s.fold_budget - 1e-9:
            st["why"] = "budget"
            return True
        return False

    duration = s.folds * s.fold_budget + 1.0
    err = ""
    try:
        r = run(_map(s.cmap_path), duration, runner=runner, fixed=fixed, late=s.late, seed=seed, ctrl=ctrl,
                on_chunk=on_chunk)
    except (IntegrationError, ValueError) as exc:
        err = f"{type(exc).__name__}: {exc}"
        r = None
    finally:
        if writer is not None:
            writer.close()
    if r is None:
        row.update({"success": -1, "folds_crossed": st["k"], "failed_fold": st["k"], "reason": f"error: {err}"})
        return _fill(row)
    times = r.crossing_times()
    k = sum(tc is not None for tc in times)
    effort, boost = _effort_boost(pieces, a_cont)
    x0 = float(seg.x_c0)
    back = float(np.max(np.maximum.accumulate(r.x_c) - r.x_c)) if len(r.x_c) else 0.0
    ok = k == len(far) and all(
        tc is not None and tc - (times[j - 1] if j else 0.0) <= s.fold_budget + 1e-9 for j, tc in enumerate(times))
    row.update({"success": int(ok), "folds_crossed": k, "model_time_s": float(r.t[-1]) if len(r.t) else 0.0,
                "boost_time_s": boost, "effort_N2s": effort, "backward_worst_m": back,
                "kicks": sum(e.attempts for e in getattr(ctrl, "events", []) or []),
                "crossing_times_s": ";".join("" if tc is None else repr(tc) for tc in times)})
    if ok:
        T = float(times[-1])
        row.update({"failed_fold": "", "reason": "", "transit_time_s": T, "distance_m": far[-1] - x0,
                    "transit_speed_m_s": (far[-1] - x0) / T, "time_per_fold_s": T / len(far)})
    else:
        j = k   # the first fold not crossed
        why = st["why"]
        if why in ("budget", ""):
            x_end = float(r.x_c[-1]) if len(r.x_c) else x0
            if st["xmax"] < starts[j]:
                why = "never reached the fold"
            elif x_end < starts[j] - BACKED_UP:
                why = "thrown back"
            else:
                why = "stalled"
            why += f" (not crossed within {s.fold_budget:g} s)"
        row.update({"failed_fold": j, "reason": why})
    return _fill(row)


def _fill(row: dict[str, Any]) -> dict[str, Any]:
    for c in RUN_COLUMNS:
        row.setdefault(c, "")
    return row


def run_trial_task(task: TrialTask) -> list[dict[str, Any]]:
    """Every segment of the task with its strategy (the executor's entry point)."""
    return [run_segment(task.settings, task.strategy, i, seed) for i, seed in task.items]


# --- the open-loop strategy: one (A, f) the paper's way ------------------------------------

def _open_loop_point(args: tuple[float, float, tuple[str, ...], tuple[float, ...], float]
                     ) -> tuple[float, float, dict[str, float | None]]:
    """(A, f, {'case@phase': crossing time or None}): the model alone at constant (A, f) from rest
    before each Table-2 fold (the paper's crossing maps, Fig. 12a, are from rest at phase 0),
    started at each drive phase (the trial draws the phase at the start)."""
    from capsule_model.analysis import crossing_time
    from capsule_model.dynamics import IntegrationError, Model, advance, initial_state
    from capsule_model.presets import load_fold

    A, f, cases, phases, duration = args
    out: dict[str, float | None] = {}
    for case, psi in ((c, p) for c in cases for p in phases):
        fit = load_fold(case)
        model = Model.build(fold=fit)
        st = initial_state(model, phase=psi, dt_out=1e-3)
        key = f"{case}@{psi:.4f}"
        t, out[key] = 0.0, None
        try:
            while t < duration - 1e-12:
                t = min(duration, t + 1.0)
                st, seg = advance(model, st, t, A, f, dt_out=1e-3)
                hit, tc = crossing_time(seg, fit.far_end)
                if hit:
                    out[key] = tc
                    break
        except IntegrationError:
            pass    # no answer at this point: it does not count as crossing
    return A, f, out


OPEN_LOOP_GRID = {"amplitude": (0.10, 0.20, 0.02), "frequency": (10.0, 80.0, 2.0),
                  "cases": ("case2", "case3", "case4", "case5"), "phases": (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi),
                  "duration": 5.0}


def choose_open_loop(executor, a_max: float, f_min: float, f_max: float) -> dict[str, Any]:
    """The best constant excitation within the coil's continuous limit and band: over crossing
    maps of Table 2's folds 2-5 (the model from rest, 5 s, started at four drive phases), the
    (A, f) that crosses in the most of these runs, then with the shortest worst crossing time,
    then the lowest A."""
    from .executor import run_all

    g = OPEN_LOOP_GRID
    amps = [round(a, 6) for a in np.arange(g["amplitude"][0], g["amplitude"][1] + 1e-9, g["amplitude"][2])
            if a <= a_max + 1e-12]
    freqs = [float(f) for f in np.arange(g["frequency"][0], g["frequency"][1] + 1e-9, g["frequency"][2])
             if f_min <= f <= f_max]
    pts = [(A, f, tuple(g["cases"]), tuple(g["phases"]), g["duration"]) for A in amps for f in freqs]
    res: dict[tuple[float, float], dict[str, float | None]] = {}
    run_all(executor, _open_loop_point, pts, lambda _i, r: res.__setitem__((r[0], r[1]), r[2]))

    def rank(key):
        ts = [v for v in res[key].values() if v is not None]
        return (-len(ts), max(ts) if ts else math.inf, key[0], key[1])

    best = min(res, key=rank)
    return {"amplitude": best[0], "frequency": best[1], "crossing_times_s": res[best],
            "cases_crossed": sum(v is not None for v in res[best].values()), "grid": g,
            "candidates": len(res)}


# --- files ---------------------------------------------------------------------------------

class TrialWriter:
    """runs.csv appended (and flushed) per finished task; a rerun with the same meta resumes."""

    def __init__(self, out: Path, meta: dict[str, Any], fresh: bool = False):
        self.out = Path(out)
        self.path = self.out / "runs.csv"
        meta_path = self.out / "meta.json"
        self.rows: list[dict[str, Any]] = []
        if self.path.exists() and meta_path.exists() and not fresh:
            old = json.loads(meta_path.read_text())
            keep = ("command", "strategies", "population")
            if {k: v for k, v in old.items() if k not in keep} != {k: v for k, v in meta.items() if k not in keep}:
                raise SweepInputError(f"--out {str(self.out)!r} holds a trial with other settings (meta.json); "
                                      f"give another --out or --fresh to start over")
            self.rows = read_runs(self.path)
            self._fh = open(self.path, "a", newline="")
        else:
            self._fh = open(self.path, "w", newline="")
            self._fh.write(",".join(RUN_COLUMNS) + "\n")
        meta_path.write_text(json.dumps(meta, indent=1) + "\n")
        self._csv = csv.writer(self._fh, lineterminator="\n")
        self.resumed = len(self.rows)

    @property
    def done(self) -> set[tuple[str, int]]:
        return {(r["strategy"], int(r["seed"])) for r in self.rows}

    def add(self, rows: list[dict[str, Any]]) -> None:
        for r in rows:
            self.rows.append(r)
            self._csv.writerow([_cell(r[c]) for c in RUN_COLUMNS])
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def read_runs(path: Path) -> list[dict[str, Any]]:
    out = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = dict(r)
            for c in ("index", "seed", "success", "folds", "folds_crossed", "kicks"):
                row[c] = int(row[c]) if row[c] not in ("", None) else ""
            for c in ("model_time_s", "transit_time_s", "distance_m", "transit_speed_m_s", "time_per_fold_s",
                      "boost_time_s", "effort_N2s", "backward_worst_m"):
                row[c] = float(row[c]) if row[c] not in ("", None) else ""
            out.append(row)
    return out


def aggregate(rows: list[dict[str, Any]], strategies: list[str]) -> list[dict[str, Any]]:
    from .probability import wilson

    out = []
    for name in strategies:
        rs = [r for r in rows if r["strategy"] == name]
        ok = [r for r in rs if r["success"] != -1]
        n, k = len(ok), sum(r["success"] == 1 for r in ok)
        lo, hi = wilson(k, n)
        wins = [r for r in ok if r["success"] == 1]
        crossed = sum(r["folds_crossed"] for r in ok)
        effort = sum(r["effort_N2s"] for r in ok)

        def med(key, scale=1.0, among=wins):
            v = [r[key] for r in among if r[key] != ""]
            return float(np.median(v)) * scale if v else math.nan

        back = [r["backward_worst_m"] for r in ok if r["backward_worst_m"] != ""]
        out.append({"strategy": name, "n": n, "success": k, "p": k / n if n else math.nan, "p_low": lo, "p_high": hi,
                    "folds_crossed_mean": crossed / n if n else math.nan,
                    "folds_crossed_min": min((r["folds_crossed"] for r in ok), default=0),
                    "transit_speed_median_mm_s": med("transit_speed_m_s", 1e3),
                    "time_per_fold_median_s": med("time_per_fold_s"),
                    "boost_time_mean_s": float(np.mean([r["boost_time_s"] for r in ok])) if ok else math.nan,
                    "effort_mean_N2s": effort / n if n else math.nan,
                    "effort_per_fold_N2s": effort / crossed if crossed else math.inf,
                    "backward_worst_mm": max(back) * 1e3 if back else math.nan,
                    "backward_median_mm": float(np.median(back)) * 1e3 if back else math.nan,
                    "kicks_per_fold": sum(r["kicks"] or 0 for r in ok) / crossed if crossed else math.nan,
                    "errors": len(rs) - n})
    return out


def write_table_csv(path: Path, table: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(TABLE_COLUMNS)
        for r in table:
            w.writerow([f"{r[c]:.6g}" if isinstance(r[c], float) else r[c] for c in TABLE_COLUMNS])


def markdown(table: list[dict[str, Any]], rows: list[dict[str, Any]], meta: dict[str, Any], max_failures: int = 30) -> str:
    def f(v, fmt):
        return "-" if isinstance(v, float) and (math.isnan(v) or math.isinf(v)) else format(v, fmt)

    head = ["strategy", "success k/M", "Wilson 95 %", "folds crossed (mean, min)", "transit speed [mm/s]",
            "time per fold [s]", "boost [s]", "effort [N^2 s]", "effort per fold [mN^2 s]",
            "worst backward [mm]", "kicks per fold"]
    ol = (f"; open loop: A = {meta['open_loop']['amplitude']:g} N, f = {meta['open_loop']['frequency']:g} Hz"
          if "open-loop" in meta["strategies"] else "")
    lines = [f"Virtual trial: {meta['population']} segments of {meta['folds']} folds, prior {meta['prior']['name']}, "
             f"seed {meta['seed']}, fold budget {meta['fold_budget_s']:g} s{ol}.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        lines.append("| " + " | ".join([
            r["strategy"], f"{r['success']}/{r['n']}", f"{f(r['p_low'], '.3f')}-{f(r['p_high'], '.3f')}",
            f"{f(r['folds_crossed_mean'], '.2f')}, {r['folds_crossed_min']}", f(r["transit_speed_median_mm_s"], ".2f"),
            f(r["time_per_fold_median_s"], ".2f"), f(r["boost_time_mean_s"], ".3f"), f(r["effort_mean_N2s"], ".4f"),
            f(r["effort_per_fold_N2s"] * 1e6, ".0f"), f(r["backward_worst_mm"], ".1f"),
            f(r["kicks_per_fold"], ".2f")]) + " |")
    lines += ["", "Medians over the successful segments (speed, time per fold); means over all (boost, effort); "
              "effort per fold = total effort / folds crossed.", ""]
    fails = [r for r in rows if r["success"] != 1]
    if fails:
        lines += [f"Failures ({len(fails)}; re-run one: ./capsule trial --replay SEED --strategy NAME --out DIR):", "",
                  "| strategy | segment | seed | fold (0 = first) | reason |", "|---|---|---|---|---|"]
        for r in sorted(fails, key=lambda r: (r["strategy"], r["index"]))[:max_failures]:
            lines.append(f"| {r['strategy']} | {r['index']} | {r['seed']} | {r['failed_fold']} | {r['reason']} |")
        if len(fails) > max_failures:
            lines.append(f"| ... | {len(fails) - max_failures} more in runs.csv | | | |")
    return "\n".join(lines) + "\n"


def trial_png(table: list[dict[str, Any]], path: Path, title: str) -> None:
    from .plotting import plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    x = np.arange(len(table))
    p = np.array([r["p"] for r in table], float)
    lo = np.array([r["p_low"] for r in table])
    hi = np.array([r["p_high"] for r in table])
    a1.errorbar(x, p, yerr=[np.clip(np.nan_to_num(p - lo), 0, None), np.clip(np.nan_to_num(hi - p), 0, None)],
                fmt="o", capsize=4, color="#1f4fd6")
    a1.set_xticks(x, [r["strategy"] for r in table], rotation=15, fontsize=8)
    a1.set_ylim(-0.03, 1.03)
    a1.set_ylabel("success (every fold within budget), Wilson 95 %")
    a1.grid(alpha=0.3)
    for r in table:
        e, v = r["effort_per_fold_N2s"] * 1e6, r["transit_speed_median_mm_s"]
        if math.isfinite(e) and math.isfinite(v):
            a2.scatter([v], [e], s=30)
            a2.annotate(r["strategy"], (v, e), fontsize=8, xytext=(4, 4), textcoords="offset points")
    a2.set_xlabel("transit speed, median over successes [mm/s]")
    a2.set_ylabel("effort per fold crossed [mN^2 s]")
    a2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plan(settings: TrialSettings, strategies: list[str], seeds: list[tuple[int, int]], done: set[tuple[str, int]],
         batch: int = 2) -> list[TrialTask]:
    tasks = []
    for name in strategies:
        todo = [(i, sd) for i, sd in seeds if (name, sd) not in done]
        for j in range(0, len(todo), batch):
            tasks.append(TrialTask(settings, name, todo[j:j + batch]))
    # interleave strategies so that a partial run has every strategy on the same first segments
    tasks.sort(key=lambda t: t.items[0][0])
    return tasks


# --- ./capsule trial --------------------------------------------------------------------------

def parser():

    p = Parser(prog="capsule trial", description=__doc__.split("\n\n")[0])
    p.add_argument("--prior", default="segment-default",
                   help="segment prior YAML (a file, or a name in config/priors/; default segment-default)")
    p.add_argument("--folds", type=int, default=10, help="folds per segment N (default 10)")
    p.add_argument("--population", type=int, default=None, help="segments M (required unless --replay)")
    p.add_argument("--strategy", action="append", default=None,
                   help=f"strategy (repeatable): {', '.join(BUILTIN)}, an entry point of {ENTRY_POINT_GROUP} "
                        f"or FILE.py:Class (default: the four built-in)")
    p.add_argument("--seed", type=int, default=0, help="population seed S: segment i has seed S*1000000+i")
    p.add_argument("--fold-budget", type=float, default=FOLD_BUDGET,
                   help=f"model time allowed per fold from the previous crossing [s] (default {FOLD_BUDGET:g})")
    p.add_argument("--controller-map", default=DEFAULT_MAP, help=f"the controller's map (default {DEFAULT_MAP})")
    p.add_argument("--probability-map", default=DEFAULT_PROBABILITY_MAP,
                   help=f"crossing_probability.csv for controller-probability (default {DEFAULT_PROBABILITY_MAP})")
    p.add_argument("--out", help="output directory (default out/trial-<prior>-<N>x<M>)")
    p.add_argument("--fresh", action="store_true", help="discard runs already in --out instead of resuming")
    p.add_argument("--replay", type=int, metavar="SEED",
                   help="re-run one segment (its seed from a failure list) and print its rows")
    p.add_argument("--bag", metavar="PATH", help="with --replay: record the run as an MCAP bag (one strategy)")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local process pool")
    p.add_argument("--scheduler-timeout", type=float, default=10.0, help="seconds to reach the scheduler (default 10)")
    p.add_argument("--workers", type=int, default=None, help="local pool size (default: usable cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _settings(a, open_loop: tuple[float, float]) -> TrialSettings:
    from capsule_control.params import repo_root

    def path(x: str) -> str:
        return str(Path(x) if Path(x).is_absolute() else repo_root() / x)

    return TrialSettings(load_segment_prior(a.prior), int(a.folds), float(a.fold_budget), path(a.controller_map),
                         path(a.probability_map), open_loop)


def check_args(a) -> list[str]:
    """Every check before any work; returns the strategies."""
    from capsule_control.crossing_map import CrossingMap, load_probability_map

    if not 1 <= a.folds <= 1000:
        raise SweepInputError(f"--folds {a.folds}: must be in [1, 1000]")
    if a.replay is None and a.population is None:
        raise SweepInputError("--population M is required (or --replay SEED)")
    if a.population is not None and not 1 <= a.population <= SEED_STRIDE:
        raise SweepInputError(f"--population {a.population}: must be in [1, {SEED_STRIDE}]")
    if a.replay is not None and a.replay < 0:
        raise SweepInputError(f"--replay {a.replay}: a segment seed is >= 0")
    if not 0 < a.fold_budget <= 1e4:
        raise SweepInputError(f"--fold-budget {a.fold_budget}: must be in (0, 10000] s")
    if a.workers is not None and a.workers < 1:
        raise SweepInputError(f"--workers {a.workers}: must be at least 1")
    if a.seed < 0:
        raise SweepInputError(f"--seed {a.seed}: must be >= 0")
    strategies = list(dict.fromkeys(a.strategy or BUILTIN))
    for name in strategies:
        if name not in BUILTIN:
            resolve_strategy(name)
    if a.bag and (a.replay is None or len(strategies) != 1):
        raise SweepInputError("--bag records one run: give it with --replay SEED and one --strategy")
    load_segment_prior(a.prior)
    s = _settings(a, (0.0, 0.0))
    try:
        CrossingMap.load(s.cmap_path)
    except ValueError as exc:
        raise SweepInputError(f"--controller-map: {exc}") from None
    if "controller-probability" in strategies:
        try:
            load_probability_map(s.probability_map)
        except ValueError as exc:
            raise SweepInputError(f"--probability-map: {exc}") from None
    return strategies


def main(argv: list[str], bag_writer=None, client: Any = None) -> int:
    """`./capsule trial` (argv[0] is the subcommand's name). bag_writer(path, runner, segment,
    strategy): what --bag records with (capsule_bringup.trial gives it; without one --bag is
    refused). client: a Dask client to run on (tests)."""
    from capsule_model.params import ParameterError

    args = argv[1:]
    try:
        return _main(args, bag_writer, client)
    except (SweepInputError, ParameterError) as exc:
        print(f"capsule trial: {exc}", file=sys.stderr)
        return exits.BAD_INPUT


def _limits() -> tuple[float, float, float]:
    from capsule_control.logic import ControllerConfig

    c = ControllerConfig.from_mapping({})
    return float(c.amplitude_limit), float(c.frequency_min), float(c.frequency_max)


def _main(args: list[str], bag_writer=None, client: Any = None) -> int:
    import time

    from .cli import _out_dir
    from .executor import open_executor, run_resumable

    a = parser().parse_args(args)
    strategies = check_args(a)
    if a.bag and bag_writer is None:
        raise SweepInputError("--bag needs the suite's recorder: run it as ./capsule trial")
    prior = load_segment_prior(a.prior)
    out = _out_dir(a.out, f"out/trial-{prior.name}-{a.folds}x{a.population or 'replay'}")
    meta_path = out / "meta.json"
    t0 = time.perf_counter()
    with open_executor(a.scheduler, a.workers, client=client, timeout=a.scheduler_timeout) as ex:
        old = json.loads(meta_path.read_text()) if meta_path.exists() and not a.fresh else {}
        a_max, f_min, f_max = _limits()
        ol = old.get("open_loop")
        if "open-loop" in strategies and (not ol or ol.get("limits") != [a_max, f_min, f_max]):
            print("trial: choosing the open-loop excitation (crossing map of Table 2's folds within the coil's "
                  "continuous limit)...", file=sys.stderr, flush=True)
            ol = choose_open_loop(ex, a_max, f_min, f_max)
            ol["limits"] = [a_max, f_min, f_max]
            print(f"trial: open loop A = {ol['amplitude']:g} N, f = {ol['frequency']:g} Hz (crosses "
                  f"{ol['cases_crossed']} of {len(OPEN_LOOP_GRID['cases']) * len(OPEN_LOOP_GRID['phases'])} "
                  f"case x start phase runs from rest; "
                  f"{time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
        ol = ol or {"amplitude": 0.0, "frequency": 0.0}
        s = _settings(a, (float(ol["amplitude"]), float(ol["frequency"])))
        if a.replay is not None:
            for name in strategies:
                rec = (lambda runner, seg, strat: bag_writer(a.bag, runner, seg, strat)) if a.bag else None
                row = run_segment(s, name, -1, int(a.replay), recorder=rec)
                print(json.dumps({k: row[k] for k in RUN_COLUMNS}))
            if a.bag:
                print(f"trial: wrote {a.bag}", file=sys.stderr)
            return exits.OK
        meta = {"command": "capsule trial " + " ".join(args), "prior": prior.to_json(), "folds": int(a.folds),
                "seed": int(a.seed), "fold_budget_s": s.fold_budget, "controller_map": a.controller_map,
                "probability_map": a.probability_map, "late_commands": s.late, "open_loop": ol,
                "strategies": strategies, "population": int(a.population)}
        writer = TrialWriter(out, meta, fresh=a.fresh)
        seeds = [(i, segment_seed(a.seed, i)) for i in range(int(a.population))]
        tasks = plan(s, strategies, seeds, writer.done)
        total = len(strategies) * len(seeds)
        complete = run_resumable(ex, run_trial_task, tasks, writer, total=total,
                                 initial=total - sum(len(t) for t in tasks), desc="trial",
                                 progress=not a.no_progress, mininterval=1.0)
    wall = time.perf_counter() - t0
    wanted = {(n, sd) for n in strategies for _, sd in seeds}
    rows = [r for r in writer.rows if (r["strategy"], int(r["seed"])) in wanted]
    table = aggregate(rows, strategies)
    write_table_csv(out / "strategies.csv", table)
    (out / "strategies.md").write_text(markdown(table, rows, meta))
    trial_png(table, out / "trial.png", f"{a.population} segments x {a.folds} folds, prior {prior.name}"
              + ("" if complete else " (partial)"))
    print(markdown(table, rows, meta, max_failures=10))
    print(f"{'complete' if complete else 'PARTIAL'}: {len(rows)} runs ({writer.resumed} resumed) in {wall:.1f} s; "
          f"wrote {out / 'runs.csv'}, {out / 'strategies.csv'}, {out / 'strategies.md'}, {out / 'trial.png'}")
    n_err = sum(r["errors"] for r in table)
    if not complete:
        return exits.INTERRUPTED
    return exits.FAILED if n_err else exits.OK
