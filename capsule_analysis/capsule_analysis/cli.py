"""`./capsule sweep bifurcation | crossing-map | crossing-probability` and `./capsule continue`: the paper's analyses.

Every input is checked (ranges, fold, excitation limits, output directory, scheduler) before
any work starts; a bad one exits with status 2 and one line naming it. Amplitudes are in N,
or in mN with an explicit suffix (5mN:220mN:1mN); frequencies in Hz.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from capsule_model.params import ParameterError, validate_excitation
from capsule_model.presets import FOLD_NAMES, load_fold
from capsule_graph import exits
from capsule_params.cli import Parser


def main(argv: list[str]) -> int:
    name, rest = argv[0], argv[1:]
    from .sweeps import SweepInputError

    try:
        if name == "sweep":
            return _sweep(rest)
        if name == "continue":
            return _continue(rest)
    except (SweepInputError, ParameterError) as exc:
        print(f"capsule {name}: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    print(f"capsule: no such analysis subcommand {name!r}", file=sys.stderr)
    return exits.BAD_INPUT


def _model(fold_name: str):
    from capsule_model.dynamics import Model

    fold = load_fold(fold_name)            # ParameterError for an unknown name
    return Model.build(fold=fold), fold


def _amplitude_value(text: str) -> float:
    from .sweeps import SweepInputError, parse_range

    v = parse_range(text, "amplitude", "N")
    if len(v) != 1:
        raise SweepInputError(f"--amplitude {text!r}: one value expected")
    return float(v[0])


def _check_grid(amplitudes, frequencies) -> None:
    for a in (amplitudes.min(), amplitudes.max()):
        for f in (frequencies.min(), frequencies.max()):
            validate_excitation(a, f)


def _out_dir(arg: str | None, default: str) -> Path:
    from .sweeps import SweepInputError

    out = Path(arg or default)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepInputError(f"--out {str(out)!r}: cannot create it: {exc}") from None
    if not os.access(out, os.W_OK):
        raise SweepInputError(f"--out {str(out)!r}: not writable")
    return out


def _common_sweep_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="output directory (default out/<kind>-<f>Hz-<fold>)")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local process pool")
    p.add_argument("--workers", type=int, default=None, help="local pool size (default: usable cores)")
    p.add_argument("--transient", type=float, default=3.0, help="transient skipped per point [s] (default 3)")
    p.add_argument("--periods", type=int, default=120, help="periods per analysis window (default 120)")
    p.add_argument("--scheduler-timeout", type=float, default=10.0, help="seconds to reach the scheduler (default 10)")
    p.add_argument("--max-time", type=float, default=200.0,
                   help="model time allowed to settle a fold's fate [s] (default 200)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sweep(args: list[str]) -> int:
    # the options are checked before the integrator, the executors and matplotlib are imported
    from .sweeps import PointSettings, ResultWriter, SweepInputError, load_results, parse_range

    p = Parser(prog="capsule sweep", description="Parameter sweeps of the model.")
    sub = p.add_subparsers(dest="kind", required=True)
    b = sub.add_parser("bifurcation", help="Poincare v_r, P-l-m-n and V_avg over A at fixed f (Figs. 3, 6-8)")
    b.add_argument("--frequency", type=float, required=True, help="excitation frequency [Hz]")
    b.add_argument("--fold", default="none", help=f"fold preset: {', '.join(FOLD_NAMES)} (default none)")
    b.add_argument("--amplitude", required=True, help="START:STOP:STEP in N (or with mN suffixes)")
    b.add_argument("--both-directions", action="store_true",
                   help="also sweep forward and backward carrying the last state (coexisting attractors)")
    b.add_argument("--chain-length", type=int, default=0,
                   help="split each direction's sweep into chains of N amplitudes, each from rest (default: one)")
    _common_sweep_args(b)
    c = sub.add_parser("crossing-map", help="crossed or not from rest over an (A, f) grid (Fig. 12a)")
    c.add_argument("--fold", required=True, help="fold preset: case2..case5 or paper-fig2")
    c.add_argument("--amplitude", required=True, help="START:STOP:STEP in N (or with mN suffixes)")
    c.add_argument("--frequency", required=True, help="START:STOP:STEP in Hz, or one value")
    c.add_argument("--overlay", help="CSV with amplitude_N,frequency_Hz columns drawn on the map "
                                     "(e.g. the v_avg_zero_curve.csv of `capsule continue --two-parameter`)")
    _common_sweep_args(c)
    from . import probability
    probability.add_parser(sub)
    a = p.parse_args(args)
    if a.kind == "crossing-probability":
        return probability.sweep_cli(a, args)
    from . import bifurcation, crossing_map
    from .executor import open_executor, run_sweep
    from .plotting import bifurcation_png, crossing_map_png

    # --- every check before any work ---
    amps = parse_range(a.amplitude, "amplitude", "N")
    if a.kind == "bifurcation":
        freqs = np.array([float(a.frequency)])
    else:
        freqs = parse_range(a.frequency, "frequency", "Hz")
    _check_grid(amps, freqs)
    model, fold = _model(a.fold)
    curve = None
    if getattr(a, "overlay", None):
        try:
            curve = np.loadtxt(a.overlay, delimiter=",", skiprows=1, usecols=(0, 1), ndmin=2)
        except (OSError, ValueError) as exc:
            raise SweepInputError(f"--overlay {a.overlay!r}: {exc}") from None
    settings = PointSettings(transient=a.transient, periods=a.periods, max_time=a.max_time)
    if a.transient < 0 or a.periods < 1 or a.max_time <= 0:
        raise SweepInputError("--transient must be >= 0, --periods >= 1, --max-time > 0")
    if a.workers is not None and a.workers < 1:
        raise SweepInputError(f"--workers {a.workers}: must be at least 1")
    if a.kind == "bifurcation":
        tasks = bifurcation.plan(model, amps, float(a.frequency), a.both_directions, settings, a.chain_length)
        default = f"out/bifurcation-{a.frequency:g}Hz-{a.fold}"
    else:
        tasks = crossing_map.plan(model, amps, freqs, settings)
        default = f"out/crossing-map-{a.fold}"
    meta = {"command": "capsule sweep " + " ".join(args), "kind": a.kind, "fold": a.fold,
            "amplitudes_N": [float(amps[0]), float(amps[-1]), len(amps)],
            "frequencies_Hz": [float(f) for f in freqs], "transient_s": a.transient, "periods": a.periods,
            "both_directions": bool(getattr(a, "both_directions", False)),
            "executor": a.scheduler or f"local pool ({a.workers or 'all cores'})"}
    stem = "bifurcation" if a.kind == "bifurcation" else "crossing_map"
    t0 = time.perf_counter()
    complete = False
    with open_executor(a.scheduler, a.workers, timeout=a.scheduler_timeout) as ex:   # unreachable: error here
        out = _out_dir(a.out, default)
        writer = ResultWriter(out, stem, meta)
        try:
            complete = run_sweep(tasks, ex, writer, desc=f"{a.kind} {a.fold}", progress=not a.no_progress)
        except KeyboardInterrupt:
            print(f"\ninterrupted: keeping the {len(writer.results)} points finished", file=sys.stderr)
        finally:
            att = bifurcation.assign_attractors(writer.results) if a.kind == "bifurcation" else None
            writer.close(complete, att)
    wall = time.perf_counter() - t0
    data = load_results(writer.npz_path)
    title = (f"f = {freqs[0]:g} Hz, fold {a.fold}" if a.kind == "bifurcation" else f"fold {a.fold}")
    if a.kind == "bifurcation":
        png = out / "bifurcation.png"
        bifurcation_png(data, png, title + ("" if complete else " (partial)"))
    else:
        g = crossing_map.grid(writer.results, amps, freqs)
        np.savez_compressed(out / "crossing_grid.npz", **g)
        png = out / "crossing_map.png"
        crossing_map_png(g, png, title + ("" if complete else " (partial)"), curve)
    print(f"{'complete' if complete else 'PARTIAL'}: {len(writer.results)} points in {wall:.1f} s; "
          f"wrote {writer.npz_path}, {out / 'points.csv'}, {out / 'poincare.csv'}, {png}")
    return exits.OK if complete else exits.INTERRUPTED


def _continue(args: list[str]) -> int:
    from .sweeps import SweepInputError, parse_range, settle

    p = Parser(prog="capsule continue",
                                description="Periodic orbits of the hybrid model followed in A from the orbit "
                                            "direct simulation reaches from rest at (A, f); special points.")
    p.add_argument("--frequency", type=float, required=True, help="excitation frequency [Hz]")
    p.add_argument("--amplitude", required=True, help="start amplitude [N] (or e.g. 208.4mN)")
    p.add_argument("--fold", default="none", help=f"fold preset: {', '.join(FOLD_NAMES)} (default none)")
    p.add_argument("--direction", choices=("both", "up", "down"), default="both", help="in A (default both)")
    p.add_argument("--span", default="6mN", help="follow A within start +- span (default 6mN)")
    p.add_argument("--max-steps", type=int, default=300, help="steps per direction (default 300)")
    p.add_argument("--two-parameter", metavar="F_MIN:F_MAX",
                   help="also follow V_avg = 0 in (A, f) for f in [F_MIN, F_MAX] Hz (Fig. 11a)")
    p.add_argument("--transient", type=float, default=3.0, help="transient of the direct simulation [s]")
    p.add_argument("--out", help="output directory (default out/continue-<f>Hz-<A>mN)")
    p.add_argument("--json", action="store_true", help="last line: a JSON object with the special points")
    a = p.parse_args(args)
    from . import continuation as C
    from .plotting import branch_png, two_parameter_png
    from capsule_model.dynamics import Model
    A0 = _amplitude_value(a.amplitude)
    span = _amplitude_value(a.span)
    validate_excitation(A0, a.frequency)
    f_range = None
    if a.two_parameter:
        fr = a.two_parameter.split(":")
        if len(fr) != 2:
            raise SweepInputError(f"--two-parameter {a.two_parameter!r}: expected F_MIN:F_MAX")
        f_range = (float(parse_range(fr[0], "two-parameter", "Hz")[0]),
                   float(parse_range(fr[1], "two-parameter", "Hz")[0]))
        if not f_range[0] < a.frequency < f_range[1]:
            raise SweepInputError(f"--two-parameter {a.two_parameter!r}: must contain f = {a.frequency:g} Hz")
    model, fold = _model(a.fold)
    out = _out_dir(a.out, f"out/continue-{a.frequency:g}Hz-{A0 * 1e3:g}mN-{a.fold}")

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    r = settle(model, A0, a.frequency, settings=C_settings(a.transient))
    if r.period is None:
        raise SweepInputError(f"direct simulation from rest at A = {A0 * 1e3:g} mN, f = {a.frequency:g} Hz "
                              f"reaches an irregular motion: no periodic orbit to continue")
    s = r.final_state
    held = fold is not None and r.motion in ("forward_stopped", "backward_stopped")
    if held:
        cont_model, trans_inv = model, False
        y0 = np.array([s.x_c, s.v_c, s.x_r, s.v_r])
        note = "orbit held by the fold: periodic in x_c too (4 unknowns)"
    else:
        cont_model, trans_inv = Model.build(params=model.params), True
        y0 = np.array([0.0, s.v_c, s.x_r, s.v_r])
        note = ("free orbit (does not touch the fold): followed without it, x_c dropped by translation "
                "invariance" if fold is not None else "no fold: x_c dropped by translation invariance")
    prob = C.ShootingProblem(cont_model, r.period, s.slide == 0, trans_inv)
    start = C.correct_at(prob, y0, A0, a.frequency)
    log(f"start: direct simulation from rest reaches {r.label} ({r.motion}, V_avg = {r.v_avg * 1e3:.4f} mm/s); "
        f"{note}; corrected orbit {start.label}, V_avg = {start.v_avg * 1e3:.4f} mm/s, "
        f"|mu|max = {np.max(np.abs(start.multipliers)):.4f}")
    branches, special, stops = [], [], []
    dirs = {"both": (+1, -1), "up": (+1,), "down": (-1,)}[a.direction]
    for d in dirs:
        br = C.continue_amplitude(cont_model, start, d, a_min=max(0.0, A0 - span), a_max=A0 + span,
                                  max_steps=a.max_steps, translation_invariant=trans_inv)
        log(f"{'up' if d > 0 else 'down'}: {len(br.points)} orbits, stopped: {br.stop_reason}")
        for sp in br.special:
            log(f"  {sp.type:16s} A = {sp.amplitude * 1e3:.4f} mN  V_avg = {sp.v_avg * 1e3:.4f} mm/s")
        branches.append(br.points)
        special += br.special
        stops.append(br.stop_reason)
    _write_branches(out, branches)
    branch_png(branches, special, out / "branch.png",
               f"f = {a.frequency:g} Hz, from {start.label} at {A0 * 1e3:g} mN")
    result = {"points": [sp.to_json() for sp in special], "start": start.to_json(),
              "direct_simulation": {"label": r.label, "motion": r.motion, "v_avg": r.v_avg},
              "stop": stops}
    if f_range:
        p0 = next((sp for sp in special if sp.type == "v_avg_zero"), None)
        if p0 is None:
            log("two-parameter: no V_avg = 0 point on the branch, skipped")
        else:
            curve = C.continue_v_avg_zero(cont_model, p0, f_range[0], f_range[1])
            arr = np.array([[q.amplitude, q.frequency, q.v_avg, float(q.stable)] for q in curve])
            np.savetxt(out / "v_avg_zero_curve.csv", arr, delimiter=",", header="amplitude_N,frequency_Hz,v_avg_m_s,stable",
                       comments="")
            two_parameter_png(curve, out / "v_avg_zero_curve.png", f"from P0 at {p0.amplitude * 1e3:.3f} mN")
            log(f"two-parameter: {len(curve)} points, f from {arr[:, 1].min():.3f} to {arr[:, 1].max():.3f} Hz, "
                f"A from {arr[:, 0].min() * 1e3:.3f} to {arr[:, 0].max() * 1e3:.3f} mN")
            result["v_avg_zero_curve"] = {"points": len(arr), "file": str(out / "v_avg_zero_curve.csv"),
                                          "amplitude_N": [float(arr[:, 0].min()), float(arr[:, 0].max())],
                                          "frequency_Hz": [float(arr[:, 1].min()), float(arr[:, 1].max())]}
    log(f"wrote {out}/branch.csv, branch.png in {time.perf_counter() - t0:.1f} s")
    if a.json:
        print(json.dumps(result))
    else:
        for sp in special:
            print(f"{sp.type} at A = {sp.amplitude * 1e3:.4f} mN (V_avg = {sp.v_avg * 1e3:.4f} mm/s)")
    return exits.OK


def C_settings(transient):
    from .sweeps import PointSettings

    return PointSettings(transient=transient)


def _write_branches(out: Path, branches) -> None:
    rows = []
    for k, pts in enumerate(branches):
        for p in pts:
            mu = np.abs(p.multipliers)
            rows.append(f"{k},{p.amplitude:.12g},{p.frequency:.9g},{p.v_avg:.9g},{int(p.stable)},{p.label},"
                        f"{mu.max():.6g}," + " ".join(f"{m.real:.6g}{m.imag:+.6g}j" for m in p.multipliers)
                        + "," + " ".join(f"{v:.12g}" for v in p.y0))
    with open(out / "branch.csv", "w") as fh:
        fh.write("branch,amplitude_N,frequency_Hz,v_avg_m_s,stable,label,max_abs_multiplier,multipliers,y0\n")
        fh.write("\n".join(rows) + "\n")
