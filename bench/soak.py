"""Soak: one real-time demo (recorder + simulator + controller) of a long model time, with the
CPU and RSS of each child process sampled from /proc every `--interval` s of wall time.

Prints, per process: CPU as a percentage of one core (utime + stime over the wall time
between the first sample and the simulator's end: the run, not the bring-up or the drain),
RSS at the first and at the last sample and its maximum; then the demo's outcome (messages
recorded, lossless or the gaps). A benchmark, not a test: nothing is asserted.

    .venv/bin/python bench/soak.py --duration 600                 # the 600 s soak
    .venv/bin/python bench/soak.py --duration 60 --controller-param state_input:=state

bench/controller_cpu.py uses run() for the controller's CPU, batches against per-sample state.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def proc_sample(pid: int) -> tuple[float, int] | None:
    """(utime + stime [s], RSS [bytes]) of a process and its descendants, None if it is gone."""
    def one(p: int) -> tuple[float, int, int] | None:
        try:
            with open(f"/proc/{p}/stat") as f:
                rest = f.read().rsplit(")", 1)[1].split()
        except OSError:
            return None
        # fields after the name: state(3) ppid(4) ... utime(14) stime(15) ... rss(24)
        return (int(rest[11]) + int(rest[12])) / TICK, int(rest[21]) * PAGE, int(rest[1])

    me = one(pid)
    if me is None:
        return None
    cpu, rss = me[0], me[1]
    kids = {pid}
    for d in os.listdir("/proc"):          # children of the child (e.g. a wrapper's python)
        if d.isdigit() and int(d) != pid:
            s = one(int(d))
            if s is not None and s[2] in kids:
                cpu, rss = cpu + s[0], rss + s[1]
    return cpu, rss


def run(demo_args: list[str], interval: float, out: Path, verbose: bool = False) -> dict:
    """Run `./capsule demo --json -o OUT DEMO_ARGS`, sample its children; returns the report."""
    argv = [str(REPO / "capsule"), "demo", "--json", "-o", str(out), *demo_args]
    p = subprocess.Popen(argv, cwd=str(REPO), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pids: dict[str, int] = {}
    got = threading.Event()
    err_lines: list[str] = []

    def read_err() -> None:
        for line in p.stderr:
            err_lines.append(line)
            if verbose:
                sys.stderr.write(line)
            m = re.search(r"children: (.*)$", line)
            if m and "simulator and controller up" in line:
                for name, pid in re.findall(r"(\w+) pid (\d+)", m.group(1)):
                    pids[name] = int(pid)
                got.set()
    t_err = threading.Thread(target=read_err, daemon=True)
    t_err.start()
    samples: dict[str, list[tuple[float, float, int]]] = {}
    while not got.wait(0.2):
        if p.poll() is not None:
            break
    while got.is_set():
        now = time.monotonic()
        alive = False
        for name, pid in pids.items():
            s = proc_sample(pid)
            if s is not None:
                samples.setdefault(name, []).append((now, *s))
                alive = alive or name == "sim"
        if not alive:            # the simulator ran its duration: the run is over
            break
        time.sleep(interval)
    stdout = p.communicate()[0]
    t_err.join(5)
    last = stdout.strip().splitlines()[-1] if stdout.strip() else "{}"
    try:
        outcome = json.loads(last)
    except json.JSONDecodeError:
        outcome = {"error": last}
    t_end = samples.get("sim", [(time.monotonic(),)])[-1][0]
    procs = {}
    for name, ss in samples.items():
        run_ss = [s for s in ss if s[0] <= t_end] or ss
        a, b = run_ss[0], run_ss[-1]
        wall = b[0] - a[0]
        procs[name] = {"pid": pids[name], "wall_s": wall,
                       "cpu_percent": 100.0 * (b[1] - a[1]) / wall if wall > 0 else float("nan"),
                       "cpu_s": b[1] - a[1],
                       "rss_start_mb": a[2] / 2**20, "rss_end_mb": b[2] / 2**20,
                       "rss_max_mb": max(s[2] for s in run_ss) / 2**20, "samples": len(run_ss)}
    return {"demo_args": demo_args, "returncode": p.returncode, "processes": procs, "outcome": outcome,
            "stderr_tail": "".join(err_lines[-5:]) if p.returncode else ""}


def print_report(rep: dict) -> None:
    print(f"demo {' '.join(rep['demo_args'])}: exit {rep['returncode']}")
    for name, s in rep["processes"].items():
        print(f"  {name:8s} pid {s['pid']:7d}: CPU {s['cpu_percent']:5.1f} % of a core over {s['wall_s']:.0f} s "
              f"wall; RSS {s['rss_start_mb']:.1f} MB at start, {s['rss_end_mb']:.1f} MB at end, "
              f"max {s['rss_max_mb']:.1f} MB ({s['samples']} samples)")
    o = rep["outcome"]
    mt = o.get("model_time") or 0.0
    if mt > 0:   # a loaded machine stretches the run: CPU per model second is the real-time figure
        print("  CPU per model second (at real-time factor 1): " + ", ".join(
            f"{name} {100.0 * s['cpu_s'] / mt:.1f} %" for name, s in rep["processes"].items()))
    if "messages_recorded" in o:
        print(f"  messages recorded {o['messages_recorded']}, lossless {o['lossless']}"
              + ("" if o["lossless"] else f" ({o.get('lossless_problems')}, gaps {o.get('sequence_gaps')})")
              + f", model time {o['model_time']:g} s, crossed {o['crossed']}, bag {o['bag']}")
    else:
        print(f"  outcome: {o}")
    if rep["stderr_tail"]:
        print("  " + rep["stderr_tail"].replace("\n", "\n  "))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="model time [s] (real time)")
    ap.add_argument("--fold", default="case3")
    ap.add_argument("--interval", type=float, default=10.0, help="sampling period [s wall]")
    ap.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE")
    ap.add_argument("-o", "--output", default=str(REPO / "bags" / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"))
    ap.add_argument("--json", action="store_true", help="also print the report as one JSON line")
    a = ap.parse_args()
    args = ["--fold", a.fold, "--duration", f"{a.duration:g}"]
    for p in a.controller_param:
        args += ["--controller-param", p]
    rep = run(args, a.interval, Path(a.output))
    print_report(rep)
    if a.json:
        print(json.dumps(rep))
    return 0 if rep["returncode"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
