"""`./capsule classify | simulate | fit-folds`: the model from the command line (no ROS).

Flags take SI units (N, Hz, s, m); --amplitude-mn is offered for the paper's mN.
"""
from __future__ import annotations

import argparse
import json
import sys

from capsule_params.cli import Parser

from .params import ParameterError
from .presets import FOLD_NAMES, load_fold

# The integrator (numba) and the fits (scipy) are imported once the options are parsed: a
# refused option or --help answers in a fraction of a second, not after 1.5 s of imports.


def _fold_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fold", default="none", help=f"fold preset: {', '.join(FOLD_NAMES)} (default none)")


def _excitation_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--amplitude", type=float, help="excitation amplitude A [N]")
    g.add_argument("--amplitude-mn", type=float, help="excitation amplitude A [mN]")
    p.add_argument("--frequency", type=float, required=True, help="excitation frequency f [Hz]")
    p.add_argument("--x-c", type=float, default=0.0, help="initial capsule position [m]")


def _amplitude(a: argparse.Namespace) -> float:
    return a.amplitude if a.amplitude is not None else a.amplitude_mn * 1e-3


def main(argv: list[str]) -> int:
    # exit codes by number here: 0, 1, 2 are capsule_graph.exits' OK, FAILED, BAD_INPUT, which
    # this pure package may not import (tests/test_layout.py: the model imports capsule_params only)
    name, rest = argv[0], argv[1:]
    try:
        if name == "classify":
            return _classify(rest)
        if name == "simulate":
            return _simulate(rest)
        if name == "fit-folds":
            return _fit(rest)
    except ParameterError as exc:
        print(f"capsule {name}: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:     # the integrator's IntegrationError (dynamics: imported late)
        from .dynamics import IntegrationError
        if not isinstance(exc, IntegrationError):
            raise
        print(f"capsule {name}: {exc}", file=sys.stderr)
        return 1
    print(f"capsule: no such model subcommand {name!r}", file=sys.stderr)
    return 2


def _classify(args: list[str]) -> int:
    p = Parser(prog="capsule classify",
                                description="Classify the steady motion from rest at (A, f) as P-l-m-n.")
    _excitation_args(p)
    _fold_arg(p)
    p.add_argument("--transient", type=float, default=3.0, help="transient skipped [s] (default 3)")
    p.add_argument("--periods", type=int, default=100, help="periods analysed (default 100)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(args)
    from .analysis import classify
    from .dynamics import Model, initial_state
    fold = load_fold(a.fold)
    model = Model.build(fold=fold)
    c = classify(model, _amplitude(a), a.frequency, a.transient, a.periods,
                 state=initial_state(model, x_c=a.x_c, dt_out=1e-3),
                 fold_far_end=fold.far_end if fold is not None else None)
    out = c.to_json()
    out.pop("poincare_v_r")
    out["fold"] = a.fold
    if a.json:
        print(json.dumps(out))
    else:
        print(f"{c.label} {c.direction}: V_avg = {c.v_avg * 1e3:.4f} mm/s at A = {c.amplitude * 1e3:g} mN, "
              f"f = {c.frequency:g} Hz" + ("" if c.crossed is None else
                                           f"; fold crossed: {c.crossed}"
                                           + (f" at t = {c.crossing_time:.4f} s" if c.crossed else "")))
    return 0


def _simulate(args: list[str]) -> int:
    p = Parser(prog="capsule simulate", description="Integrate the model, write an .npz.")
    _excitation_args(p)
    _fold_arg(p)
    p.add_argument("--duration", type=float, default=5.0, help="model time [s] (default 5)")
    p.add_argument("--dt-out", type=float, default=1e-4, help="output sample spacing [s] (default 1e-4)")
    p.add_argument("--out", required=True, help="output .npz file")
    a = p.parse_args(args)
    out = a.out if a.out.endswith(".npz") else a.out + ".npz"     # numpy appends .npz anyway
    try:                                     # refuse an unwritable output before integrating
        with open(out, "ab"):
            pass
    except OSError as exc:
        print(f"capsule simulate: cannot write --out {out}: {exc.strerror}", file=sys.stderr)
        return 2
    import numpy as np

    from .dynamics import EVENT_NAMES, MODE_NAMES, Model, initial_state, simulate
    model = Model.build(fold=load_fold(a.fold))
    st0 = initial_state(model, x_c=a.x_c, dt_out=a.dt_out)
    st, seg = simulate(model, _amplitude(a), a.frequency, a.duration, state=st0, dt_out=a.dt_out)
    arrays = {f: getattr(seg, f) for f in seg.FIELDS}
    arrays.update(x_m=seg.x_m, v_m=seg.v_m, events=seg.events, poincare=seg.poincare,
                  mode_names=np.array(MODE_NAMES), event_names=np.array(EVENT_NAMES))
    np.savez_compressed(out, **arrays)
    print(f"wrote {out}: {len(seg.t)} samples, {len(seg.events)} events, {len(seg.poincare)} Poincare "
          f"points; x_c from {seg.x_c[0]:.6g} to {seg.x_c[-1]:.6g} m")
    return 0


def _fit(args: list[str]) -> int:
    p = Parser(prog="capsule fit-folds",
                                description="Tabulate F_x (Eq. 14) for Table 2's folds, fit F_b (Eq. 15), "
                                            "write config/folds.yaml.")
    p.add_argument("--step", type=float, default=0.02e-3, help="x_c grid step [m] (default 2e-5)")
    a = p.parse_args(args)
    from .presets import regenerate
    regenerate(step=a.step)
    return 0
