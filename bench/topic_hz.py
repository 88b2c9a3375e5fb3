"""The wall-clock rate of /capsule/state at real-time factor 1, as `./capsule topic hz` measures it:
the figure tests/test_inspect.py used to assert (1000 +- 20 Hz) and no longer does, because a
wall rate on a shared 2-core machine says as much about the machine as about the simulator.

A real-time simulator (case 3, RTF 1) on a free ROS domain of its own; `topic hz` over a
5000-message window twice at once, on the wall clock and on the stamps (--use-sim-time), the
second being the baseline measured in the same run: the model-time rate is exactly the
simulator's `rate` (1000 Hz) whatever the load, so the ratio wall / model is the share of real
time the simulator kept (1.000 = it kept pace; the test suite asserts the model-time figure).

    .venv/bin/python bench/topic_hz.py [--duration 7] [--runs 1]

Prints, per run, both rates, both windows and the ratio.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, str(REPO / "tools" / "capsule_cli.py")]
RATE = re.compile(r"average rate: ([\d.]+)\n\tmin: \S+ max: \S+ std dev: \S+ window: (\d+)")


def _last_rate(text: str) -> tuple[float, int]:
    m = RATE.findall(text)
    if not m:
        raise SystemExit(f"topic hz printed no rate:\n{text}")
    return float(m[-1][0]), int(m[-1][1])


def run_once(duration: float, env: dict) -> tuple[tuple[float, int], tuple[float, int]]:
    sim = subprocess.Popen([sys.executable, "-m", "capsule_sim.sim_node", "--ros-args",
                            "-p", "real_time_factor:=1.0", "-p", "fold:=case3"], env=env, cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        assert sim.stdout is not None
        for line in sim.stdout:
            if "running (real-time" in line:
                break
        else:
            raise SystemExit(f"simulator did not start: rc {sim.wait()}")
        hz = ["topic", "hz", "/capsule/state", "--window", "5000", "--duration", f"{duration:g}"]
        wall, model = (subprocess.Popen([*CLI, *hz, *extra], env=env, cwd=REPO, text=True,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                       for extra in ([], ["--use-sim-time"]))
        out_w, _ = wall.communicate(timeout=duration + 120)
        out_m, _ = model.communicate(timeout=duration + 120)
        return _last_rate(out_w), _last_rate(out_m)
    finally:
        os.killpg(sim.pid, signal.SIGINT)
        try:
            sim.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(sim.pid, signal.SIGKILL)
            sim.communicate()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=7.0, help="each topic hz run [s wall]")
    ap.add_argument("--runs", type=int, default=1)
    args = ap.parse_args()
    sys.path.insert(0, str(REPO / "capsule_bringup"))
    from capsule_bringup.domains import allocate_domain_id
    domain, _lock = allocate_domain_id()   # held until this process exits
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    for k in range(args.runs):
        (w, nw), (m, nm) = run_once(args.duration, env)
        print(f"run {k + 1}: wall {w:.2f} Hz (window {nw}), model time {m:.2f} Hz (window {nm}), "
              f"wall / model {w / m:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
