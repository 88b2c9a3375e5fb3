"""Controller trials on the running system, repeated for a crossing rate (the same scenarios run
offline, without ROS, in tests/test_control_logic.py; over DDS the trains and robustness
variants are too long for the test suite, apart from one train).

Each trial is one `./capsule demo --json` (recorder, simulator and controller over DDS, real
time) judged from its recorded bag. Prints a crossing rate per group:
- fold train: config/fold_train_mixed.yaml (case2 at 12.66 mm, case5 at 45 mm, case3 at 77 mm)
  end to end in 12 s of model time;
- robustness: friction coefficient mu x 0.8 / 1.2, tissue stiffness (substrate E and the fold's
  modulus, the Table-2 fold refitted) x 0.8 / 1.2, each on every Table-2 case 2-5;
- nominal: cases 2-5.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=57 .venv/bin/python bench/controller_trials.py [--repeat N] [--only train|robust|nominal]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MU, E = 0.2293, 10e3
TRAIN = ROOT / "config" / "fold_train_mixed.yaml"


def demo(args: list[str]) -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with tempfile.TemporaryDirectory() as d:
        p = subprocess.run([str(ROOT / "capsule"), "demo", "--json", "-o", f"{d}/bag", *args],
                           capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
        if p.returncode != 0:
            return {"error": p.stderr[-300:]}
        return json.loads(p.stdout.splitlines()[-1])


def judged(res: dict, n: int) -> bool:
    return (not res.get("error")) and bool(res.get("crossed")) and len(res.get("fold_far_ends", [])) == n \
        and res["x_c_final"] > res["fold_far_ends"][-1] and all(t is not None for t in res["crossed_at"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--only", choices=("train", "robust", "nominal"))
    a = ap.parse_args()
    groups: dict[str, list[tuple[str, list[str], int]]] = {}
    groups["train"] = [("case2+case5+case3", ["--fold-train", str(TRAIN), "--duration", "12"], 3)]
    variants = [("mu x0.8", ["--sim-param", f"capsule.mu:={MU * 0.8:.6g}"]),
                ("mu x1.2", ["--sim-param", f"capsule.mu:={MU * 1.2:.6g}"]),
                ("tissue x0.8", ["--sim-param", f"capsule.E:={E * 0.8:.6g}", "--sim-param", "fold_stiffness_scale:=0.8"]),
                ("tissue x1.2", ["--sim-param", f"capsule.E:={E * 1.2:.6g}", "--sim-param", "fold_stiffness_scale:=1.2"])]
    groups["robust"] = [(f"{c} {v}", ["--fold", c, "--duration", "12", *extra], 1)
                        for v, extra in variants for c in ("case2", "case3", "case4", "case5")]
    groups["nominal"] = [(c, ["--fold", c, "--duration", "12"], 1) for c in ("case2", "case3", "case4", "case5")]
    for name, trials in groups.items():
        if a.only and name != a.only:
            continue
        ok = total = 0
        for _ in range(a.repeat):
            for label, args, n in trials:
                res = demo(args)
                good = judged(res, n)
                ok, total = ok + good, total + 1
                print(f"{name:8s} {label:20s} crossed={good} crossed_at={res.get('crossed_at')} "
                      f"boost={res.get('boost_time_used')} counted={res.get('folds_crossed_by_controller')}"
                      + (f" error={res['error']!r}" if res.get("error") else ""), flush=True)
        print(f"{name}: crossing rate {ok}/{total}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
