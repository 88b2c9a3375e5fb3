"""The capsule-fold model of the paper, pure Python (no ROS): parameters, contact, dynamics, analysis.

Quick tour (SI units everywhere):
    from capsule_model import Model, initial_state, advance, simulate, classify, load_fold
    model = Model.build(fold=load_fold("case3"))         # Table 1 params + Case-3 F_b fit
    st = initial_state(model)                             # zero state, consistent discrete state
    st, seg = advance(model, st, 0.01, 0.2, 45.0)         # to t = 0.01 s at A = 0.2 N, f = 45 Hz
    st, seg = advance(model, st, 0.02, 0.2, 45.0, amplitude_end=0.25)   # linear ramp of A
    seg.t, seg.x_c, seg.v_c, seg.x_r, seg.v_r, seg.f_e, seg.f_i, seg.f_b, seg.f_f, seg.mode, ...
    seg.events (structured: t, kind, x_c, v_c, x_r, v_r, mode_before, mode_after)
    seg.poincare (t, x_c, v_c, x_r, v_r, period): the state at every phase = 2 pi n
    c = classify(model, 0.135, 45.0)   # -> c.label "P-2-4-1", c.v_avg, c.direction
"""
from __future__ import annotations

import importlib

# Each public name and the module that defines it, imported on first use (PEP 562): the model's
# parameters, presets and crossing events come without numba and scipy (the integrator's kernel
# and the fold fits), so `./capsule classify --help` or a refused option does not wait 1.5 s for
# them. `from capsule_model import Model` imports the integrator as before.
_WHERE = {
    **dict.fromkeys(("Classification", "average_velocity", "classify", "velocity_psd"), "analysis"),
    **dict.fromkeys(("FoldPPoly", "fit_fold_force", "fit_to_ppoly", "fold_force_b", "horizontal_resistance",
                     "tabulate_resistance"), "contact"),
    **dict.fromkeys(("EVENT_NAMES", "MODE_NAMES", "HybridState", "IntegrationError", "Model", "Segment",
                     "advance", "initial_state", "simulate"), "dynamics"),
    **dict.fromkeys(("FOLD_CASES", "PAPER_FIG2_FIT", "CapsuleParams", "Fold", "FoldFit", "ParameterError",
                     "validate_excitation"), "params"),
    **dict.fromkeys(("FOLD_NAMES", "fold_train", "load_fold"), "presets"),
}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
