"""What a run's bag says, read back after the run by `./capsule demo` and the demo launch alike:
the crossing figures (`outcome`: the crossing events of each fold, the average speed, the
controller's phases) and what the judge needs (`read_bag` -> judge.BagCheck: the sequence check
over every topic the run requires, the message counts, where /coil/applied ends).
"""
from __future__ import annotations

from pathlib import Path

from capsule_graph import topics as T
from capsule_graph.topics import required_topics

from .judge import BagCheck


def fold_extents(fold: str, train: str | None, sim_params: dict) -> list[tuple[float, float]]:
    """(g_b, far_end) of each fold, in x_c, sorted: where contact starts and ends."""
    from capsule_analysis.analyze import fold_extents as of_parameters

    return of_parameters({"fold": train or fold, **sim_params})


def outcome(bag: Path, extents: list[tuple[float, float]]) -> dict:
    """What the run did, from its bag: the crossing events of each fold (extents: (g_b, far end)
    in x order, which the demo knows and the controller does not) under their one set of names
    (capsule_model.analysis.CROSSING_EVENTS, by `./capsule analyze`'s own reading of the bag), the
    average speed, the controller's phases."""
    import numpy as np
    from capsule_analysis.analyze import state_columns, summarize
    from capsule_bag.loader import load

    run = load(bag, topics=[T.STATE_BATCH.name, T.CONTROLLER_STATUS.name])
    st = run.get(T.STATE_BATCH.name)
    if st is None or "x_c" not in st or len(st["x_c"]) < 2:
        raise RuntimeError(f"{bag}: no recorded state")
    sm = summarize(run, folds=extents)
    s = state_columns(run, T.STATE_BATCH.name)
    t, x = s["t"], s["x_c"]
    crossed_at = [c.crossed_at for c in sm.crossings]
    crossed = bool(extents) and all(v is not None for v in crossed_at)
    cs = run.get(T.CONTROLLER_STATUS.name)
    boost = float(cs["boost_time_used"][-1]) if cs is not None and len(cs.get("boost_time_used", [])) else 0.0
    folds_ctrl = int(cs["folds_crossed"][-1]) if cs is not None and len(cs.get("folds_crossed", [])) else 0
    labels = cs["phase_label"].tolist() if cs is not None and "phase_label" in cs else []
    phases = sorted(set(labels))
    sequence = [p for i, p in enumerate(labels) if i == 0 or labels[i - 1] != p]   # phases in order
    far_ends = [fe for _, fe in extents]
    return {"crossed": crossed, "crossed_at": crossed_at,
            "crossings": [c.to_json() for c in sm.crossings],
            "v_avg": float((x[-1] - x[0]) / (t[-1] - t[0])),
            "x_c_final": float(x[-1]), "x_c_max": float(np.max(x)), "model_time": float(t[-1]),
            "fold_starts": [gb for gb, _ in extents], "fold_far_ends": far_ends,
            "folds_crossed_by_controller": folds_ctrl, "boost_time_used": boost, "phases": phases,
            "phase_sequence": sequence,
            "continued_forward": bool(crossed and x[-1] > far_ends[-1]), "bag": str(bag)}


def applied_until(bag: Path) -> float | None:
    """The end t1 of the last piece of /coil/applied in the bag (None: none recorded)."""
    from capsule_msgs.msg import CoilApplied
    from rclpy.serialization import deserialize_message

    from capsule_bag.reader import BagReader
    last = None
    for m in BagReader(bag).messages_by_time(topics={T.COIL_APPLIED.name}):
        last = m.data
    if last is None:
        return None
    msg = deserialize_message(bytes(last), CoilApplied)
    return float(msg.pieces[-1].t1) if msg.pieces else None


def read_bag(bag: Path, extents: list[tuple[float, float]], per_sample_state: bool,
             external_coil: bool) -> tuple[dict, BagCheck, str]:
    """The run's bag directory (or file) read back: the demo's outcome fields (`outcome`, the
    sequence check's), the judge's BagCheck, and the sequence check said in one line.
    per_sample_state: /capsule/state is a topic of the run (a simulator told state_rate 0
    publishes none: the batches hold every sample)."""
    from capsule_bag.info import bag_info

    mcap = sorted(bag.glob("*.mcap")) if bag.is_dir() else []
    res: dict = {}
    error = ""
    try:
        res = outcome(mcap[0] if mcap else bag, extents)
    except Exception as exc:  # noqa: BLE001 - a failed run may leave no readable state
        res, error = {"crossed": False}, f"bag {bag}: {exc}"
    res["bag"] = str(mcap[0] if mcap else bag)
    counts: dict[str, int] = {}
    try:
        info = bag_info(bag)
        counts = {t: s["count"] for t, s in info.seq.items()}
        res["messages_recorded"] = sum(counts.values())
        res["sequence_gaps"] = {t: len(g) for t, g in info.gaps.items()}
        res["lossless"], res["lossless_problems"] = info.lossless(required_topics(per_sample_state=per_sample_state))
        res["late_start"] = sorted(info.late_starts)     # topics the recorder joined late
        res["sequence_checked"] = sorted(info.seq)
        checked = ", ".join(f"{t} {s['count']} msgs" + (f" / {s['samples']} samples" if s["samples"] else "")
                            for t, s in info.seq.items())
        said = (f"sequence check {'complete, no message lost' if res['lossless'] else 'FAILED: ' + '; '.join(res['lossless_problems'])}"
                f" ({checked})")
        problems = tuple(res["lossless_problems"])
    except Exception as exc:  # noqa: BLE001
        res["lossless"], problems = False, (f"sequence check impossible: {exc}",)
        said = problems[0]
    if external_coil:
        res["applied_until"] = applied_until(bag)
    check = BagCheck(error=error, lossless=res["lossless"], problems=problems, counts=counts,
                     model_time=res.get("model_time"), applied_until=res.get("applied_until"))
    return res, check, said
