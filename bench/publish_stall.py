"""What a controller SIGKILLed mid-run costs the simulator in wall time: the longest time one of
its lossless publishes stayed blocked (the SUMMARY line's `longest_stall`) against its
`publish_timeout` (1 s), the wall time from the kill to the demo's exit, and the simulator's
own wall time. tests/test_faults.py once asserted `longest_stall <= 1.5 s`; a wall-clock bound
on a shared 2-core machine is a figure, printed here, and the test keeps what does not depend
on the clock (the run fails naming the controller, the bag closes whole).

    .venv/bin/python bench/publish_stall.py [--runs 3] [--duration 6]

Prints, per run: longest stall, its ratio to publish_timeout, blocked publishes, kill -> exit.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PUBLISH_TIMEOUT = 1.0   # [s] capsule_sim's default (sim_config.py), which the demo keeps


def run_once(duration: float, out: Path) -> dict:
    demo = subprocess.Popen([str(REPO / "capsule"), "demo", "--json", "--verbose", "--duration", f"{duration:g}",
                             "-o", str(out)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    lines: list[str] = []
    ctl, t_kill = None, None
    assert demo.stdout is not None
    for line in demo.stdout:
        lines.append(line.rstrip("\n"))
        if ctl is None and (m := re.search(r"children: .*control pid (\d+)", line)):
            ctl = int(m.group(1))
        if ctl is not None and t_kill is None and re.search(r"\[control\] .*phase cruise", line):
            os.kill(ctl, signal.SIGKILL)
            t_kill = time.monotonic()
    rc = demo.wait()
    t_exit = time.monotonic()
    summary = next((json.loads(ln.split("SUMMARY ", 1)[1]) for ln in lines if "[sim] SUMMARY " in ln), None)
    if t_kill is None or summary is None:
        raise SystemExit(f"demo did not run as planned (rc {rc}):\n" + "\n".join(lines[-30:]))
    return {"rc": rc, "stall": summary["longest_stall"], "blocked": summary["blocked"],
            "sim_wall": summary["wall"], "kill_to_exit": t_exit - t_kill}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--duration", type=float, default=6.0, help="model time of each demo [s]")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="publish-stall-") as tmp:
        for k in range(args.runs):
            r = run_once(args.duration, Path(tmp) / f"bag{k}")
            print(f"run {k + 1}: exit {r['rc']}, longest stall {r['stall']:.3f} s = "
                  f"{r['stall'] / PUBLISH_TIMEOUT:.2f} x publish_timeout, {r['blocked']} blocked publish(es), "
                  f"kill -> demo exit {r['kill_to_exit']:.2f} s, simulator wall {r['sim_wall']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
