"""The controller's CPU while it follows the simulator in real time: per-sample /capsule/state
(state_input: state, the former way) against /capsule/state_batch (the default), each in its
own real-time demo of the same model time, run one after the other in this command.

CPU = utime + stime of the controller process (/proc/<pid>/stat) from the first sample to the
simulator's end, per second of model time (= per wall second at real-time factor 1; a loaded
machine stretches the wall time, not the work), as a percentage of one core; the ratio
after / before is the figure to compare across machines (the load of the machine moves both).

    .venv/bin/python bench/controller_cpu.py                 # 30 s of case 3 each
    .venv/bin/python bench/controller_cpu.py --duration 60 --repeat 2
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from soak import print_report, run  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=30.0, help="model time of each demo [s] (real time)")
    ap.add_argument("--fold", default="case3")
    ap.add_argument("--interval", type=float, default=1.0, help="sampling period [s wall]")
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    res: dict[str, list[float]] = {"state": [], "state_batch": []}
    with tempfile.TemporaryDirectory(prefix="controller_cpu-") as tmp:
        for r in range(a.repeat):
            for mode in ("state", "state_batch"):
                rep = run(["--fold", a.fold, "--duration", f"{a.duration:g}",
                           "--controller-param", f"state_input:={mode}"], a.interval, Path(tmp) / f"{mode}-{r}")
                print_report(rep)
                if rep["returncode"] != 0 or "control" not in rep["processes"]:
                    print(f"controller_cpu: the {mode} demo failed", file=sys.stderr)
                    return 1
                res[mode].append(100.0 * rep["processes"]["control"]["cpu_s"] / a.duration)
    before, after = (sum(v) / len(v) for v in (res["state"], res["state_batch"]))
    print(f"controller CPU per model second, per-sample /capsule/state (before): {', '.join(f'{x:.1f}' for x in res['state'])} "
          f"% of a core; /capsule/state_batch (after): {', '.join(f'{x:.1f}' for x in res['state_batch'])} %; "
          f"after/before = {after / before:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
