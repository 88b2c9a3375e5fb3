"""How long a demo takes to end after one of its required parts freezes (issue 23's must-show:
"the demo exits 1 within 5 s of the stop"), and where that time goes.

Runs `./capsule demo --verbose --json --duration 10` (with `--external-coil sim` for the driver
node), SIGSTOPs the chosen child once the controller says `phase crossed`, and stamps on one
wall clock the stop, every line after it (the supervisor's own steps come as `[supervisor]`
lines with --verbose: the freeze found, each stop signal, each child's exit) and the demo's
exit. The frozen child gets SIGCONT afterwards in any case (the demo has SIGKILLed it by then).
`--busy N` runs N `python -c 'while True: pass'` loops beside the demos (killed by their pid at
the end), the issue's "two busy loops".

    .venv/bin/python bench/freeze_exit.py --part control --part record --part coil --runs 3
    .venv/bin/python bench/freeze_exit.py --part control --runs 3 --busy 2 --domain-id 87

One line per run: wall time from the SIGSTOP to the freeze found, to the last child's exit and
to the demo's exit; the model time at which the freeze was found (the demo's error) and where
the bag ends; then the supervisor's steps of the first run. Not a test: numbers, no verdict.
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
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRACE = False   # --trace: every line after the stop, not only the supervisor's
EXTRA = {"control": [], "record": [], "coil": ["--external-coil", "sim"]}


def one_run(part: str, domain: int | None, out: Path) -> dict:
    cmd = [str(ROOT / "capsule"), "demo", "--verbose", "--json", "--duration", "10", "-o", str(out),
           *EXTRA[part], *(["--domain-id", str(domain)] if domain is not None else [])]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         start_new_session=True)
    lines: list[tuple[float, str]] = []
    got = threading.Condition()

    def read_err() -> None:
        assert p.stderr is not None
        for ln in p.stderr:
            with got:
                lines.append((time.monotonic(), ln.rstrip("\n")))
                got.notify_all()

    def wait_line(pattern: str, timeout: float) -> re.Match | None:
        end = time.monotonic() + timeout
        i = 0
        with got:
            while time.monotonic() < end and p.poll() is None:
                while i < len(lines):
                    m = re.search(pattern, lines[i][1])
                    i += 1
                    if m:
                        return m
                got.wait(0.2)
        return None

    th = threading.Thread(target=read_err, daemon=True)
    th.start()
    pid = None
    try:
        m = wait_line(r"children: .*", 180)
        if m is None:
            raise RuntimeError("the demo did not start its children")
        pid = int(re.search(rf"\b{part} pid (\d+)", m.group(0)).group(1))
        if wait_line(r"\[control\] .*phase crossed", 120) is None:
            raise RuntimeError("the controller never said 'phase crossed'")
        t_stop = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        out_text = p.stdout.read() if p.stdout else ""
        p.wait()
        t_exit = time.monotonic()
    finally:
        if pid is not None:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    th.join(5)
    res = json.loads(out_text.strip().splitlines()[-1]) if out_text.strip() else {}
    after = [(t - t_stop, ln) for t, ln in lines if t >= t_stop]
    steps = [(dt, ln.split(": ", 1)[1] if ln.startswith("[supervisor]") else ln) for dt, ln in after
             if TRACE or ln.startswith("[supervisor]") or ln.startswith("demo: FAILED")]
    found = next((dt for dt, ln in after if ln.startswith("[supervisor]") and "frozen" in ln), None)
    exits = [dt for dt, ln in after if ln.startswith("[supervisor]") and "after its stop began" in ln]
    err = res.get("error", "")
    mt = re.search(r"model time ([0-9.]+) s", err)
    return {"rc": p.returncode, "exit": t_exit - t_stop, "found": found, "children_down": max(exits) if exits else None,
            "model_found": float(mt.group(1)) if mt else None, "model_bag": res.get("model_time"),
            "error": err.split(";")[0][:110], "steps": steps}


def live_run(domain: int | None, out: Path) -> dict:
    """A whole demo with nothing stopped: was a live part called frozen, and how close did each
    part's liveliness come to its lease (its `liveliness: asserted X s after` warnings)?"""
    cmd = [str(ROOT / "capsule"), "demo", "--verbose", "--json", "--duration", "10", "-o", str(out),
           *(["--domain-id", str(domain)] if domain is not None else [])]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    res = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {}
    gaps: dict[str, float] = {}
    for ln in r.stderr.splitlines():
        m = re.match(r"\[(\w+)\] .*liveliness: asserted ([0-9.]+) s after", ln)
        if m:
            gaps[m.group(1)] = max(gaps.get(m.group(1), 0.0), float(m.group(2)))
    return {"rc": r.returncode, "froze": "froze" in res.get("error", ""), "error": res.get("error", "")[:120],
            "gaps": gaps}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", action="append", choices=sorted(EXTRA), help="child to SIGSTOP (repeatable)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--busy", type=int, default=0, help="busy loops beside the demos")
    ap.add_argument("--domain-id", type=int, help="ROS domain of the demos (default: the demo's own choice)")
    ap.add_argument("--live", type=int, metavar="N", help="instead: N whole demos with nothing stopped, counting "
                    "live parts called frozen and the liveliness warnings (assertions more than half a lease apart)")
    ap.add_argument("--trace", action="store_true", help="print every line after the stop (first run of each part)")
    a = ap.parse_args(argv)
    global TRACE
    TRACE = a.trace
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    if busy:
        print(f"busy loops: pids {', '.join(str(b.pid) for b in busy)}", flush=True)
    rows = []
    if a.live:
        try:
            with tempfile.TemporaryDirectory(prefix="freeze-live-") as tmp:
                froze = 0
                for k in range(a.live):
                    r = live_run(a.domain_id, Path(tmp) / f"live-{k}")
                    froze += r["froze"]
                    print(f"live run {k + 1}: exit {r['rc']}; load {os.getloadavg()[0]:.1f}; longest assertion gaps over "
                          f"half the lease: {r['gaps'] or 'none'}; {r['error'] or 'no error'}", flush=True)
                print(f"{froze} of {a.live} demos called a live part frozen")
        finally:
            for b in busy:
                b.kill()
                b.wait()
        return 0
    try:
        with tempfile.TemporaryDirectory(prefix="freeze-exit-") as tmp:
            for part in a.part or ["control"]:
                for k in range(a.runs):
                    try:
                        r = one_run(part, a.domain_id, Path(tmp) / f"{part}-{k}")
                    except RuntimeError as exc:   # the run never got to the stop: said, not counted
                        print(f"{part:8s} run {k + 1}: not measured: {exc}", flush=True)
                        continue
                    load = os.getloadavg()[0]
                    rows.append((part, r))
                    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
                    print(f"{part:8s} run {k + 1}: exit {r['rc']}  found {f(r['found'])} s  children down "
                          f"{f(r['children_down'])} s  demo exit {r['exit']:.2f} s after the SIGSTOP; model time "
                          f"found {f(r['model_found'])} s, bag ends {f(r['model_bag'])} s; load {load:.1f}; "
                          f"{r['error']}", flush=True)
                    if k == 0:
                        for dt, text in r["steps"]:
                            print(f"    +{dt:6.3f} s  {text[:150]}", flush=True)
    finally:
        for b in busy:
            b.kill()
            b.wait()
    for part in dict.fromkeys(p for p, _ in rows):
        ex = [r["exit"] for p, r in rows if p == part]
        print(f"{part}: demo exit {min(ex):.2f}-{max(ex):.2f} s after the SIGSTOP over {len(ex)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
