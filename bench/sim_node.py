"""Benchmark of the simulator node over DDS (separate processes, loopback discovery).

1. Real-time mode (RTF 1): achieved real-time factor and the period jitter of per-sample
   /capsule/state (1 kHz of model time) as received by a subscriber (tests/sim_probe.py);
   goal RTF 1.00 +- 0.01, p99 jitter < 1 ms.
2. Fast mode: model time per wall time with a RELIABLE KEEP_ALL subscriber that receives
   every /capsule/state_batch; goal >= 50x with zero loss. Baselines in the same run: the
   simulation loop alone (SimRunner: driver + advance(), no ROS), so the ratio says what the
   ROS side costs; and (--kernel both, the default) the same node with the integrator as it was
   before issue 14a (bench/git_baseline.py, from git history), so the ratio says what the integrator gained.
Loss is counted from sequence numbers (state seq, batch_seq/first_seq).
3. Fast mode with the suite's recorder (--recorder): `./capsule record --suite` as the lossless
   subscriber of every topic the node publishes (the node waits for it: wait_for_recorder),
   no commanding client; the rate is model time over the bag's log-time span of the batches,
   and the bag's sequence check must be complete. `--state-rate 0` leaves out per-sample
   /capsule/state (every sample is in the batches); at 1000 Hz the recorder takes 30 k more
   messages per 30 s of model time. Baseline kernel and today's in the same run.

    python bench/sim_node.py            # 30 s real time + 30 s model time fast
    python bench/sim_node.py --short    # 5 s + 10 s
Options: --rt-seconds S, --fast-seconds S, --fold caseN, --chunk S, --domain N,
--kernel today|baseline|both, --fast-max-lead S, --recorder [--state-rate HZ].
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PROBE = ROOT / "tests" / "sim_probe.py"
NODE = {"today": ["-m", "capsule_sim.sim_node"],
        "baseline": [str(ROOT / "bench" / "git_baseline.py"), "--node"]}
CMD = [[0.0, 0.2, 45.0, 0.0]]  # re-sent every 50 ms of model time, like a 20 Hz controller


def start(argv: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen(argv, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def wait_line(p: subprocess.Popen, word: str, timeout: float) -> str:
    end = time.monotonic() + timeout
    out = []
    while time.monotonic() < end:
        line = p.stdout.readline()
        if not line and p.poll() is not None:
            break
        out.append(line)
        if word in line:
            return "".join(out)
    raise RuntimeError(f"{p.args[:3]}: no '{word}' within {timeout} s:\n{''.join(out)}")


def stop(p: subprocess.Popen) -> None:
    for sig, t in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
        if p.poll() is not None:
            break
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            break
        try:
            p.wait(t)
        except subprocess.TimeoutExpired:
            pass


def run(params: dict, probe_args: list[str], until: float, env: dict, tmp: Path,
        kernel: str = "today") -> tuple[dict, str]:
    out = tmp / "probe.npz"
    probe = start([sys.executable, str(PROBE), "--out", str(out), "--until", str(until),
                   "--schedule", json.dumps(CMD), "--period", "0.05", *probe_args], env)
    sim = None
    try:
        wait_line(probe, "READY", 60)
        ros = []
        for k, v in {**params, "required_subscribers": 1, "duration": until}.items():
            ros += ["-p", f"{k}:={v}"]
        sim = start([sys.executable, *NODE[kernel], "--ros-args", *ros], env)
        wait_line(sim, "running", 300)
        probe.wait(timeout=until * 10 + 120)
        sim_out, _ = sim.communicate(timeout=60)
        return dict(np.load(out)), sim_out
    finally:
        for p in (sim, probe):
            if p is not None:
                stop(p)


def realtime(args, env, tmp) -> None:
    d, sim_out = run({"fold": args.fold, "real_time_factor": 1.0, "required_topics": '["capsule/state"]',
                "chunk": args.chunk}, ["--topics", "state"], args.rt_seconds, env, tmp)
    seq, stamp, wall = d["state_seq"], d["state_stamp"] * 1e-9, d["state_wall"]
    lost = int(seq[-1] - seq[0] + 1 - len(seq)) + int(seq[0])
    skip = min(len(wall) // 10, 200)  # the first 0.2 s: start-up of both processes
    rtf = (stamp[-1] - stamp[skip]) / (wall[-1] - wall[skip])
    period = np.diff(wall[skip:])
    jitter = np.abs(period - 1e-3)
    print(f"real-time mode, {args.rt_seconds:g} s at RTF 1 (fold {args.fold}, chunk {args.chunk * 1e3:g} ms): "
          f"{len(seq)} states, lost {lost}")
    print(f"  achieved RTF          {rtf:.4f}   (goal 1.00 +- 0.01)")
    print(f"  state period          p50 {np.percentile(period, 50) * 1e3:.3f} ms")
    print(f"  period jitter |T-1ms| p50 {np.percentile(jitter, 50) * 1e3:.3f} ms, p99 "
          f"{np.percentile(jitter, 99) * 1e3:.3f} ms, max {jitter.max() * 1e3:.3f} ms   (goal p99 < 1 ms)")
    print("  sender side: " + [l for l in sim_out.splitlines() if "lateness" in l][-1].split(": ", 1)[1])


def baseline(args, kernel: str = "today") -> float:
    from capsule_sim import sim_runner
    from capsule_sim.sim_config import build_config
    from capsule_sim.sim_runner import SimRunner
    today = sim_runner.advance
    if kernel == "baseline":
        sys.path.insert(0, str(ROOT / "bench"))
        from git_baseline import baseline_kernel
        sim_runner.advance = baseline_kernel().advance
    try:
        r = SimRunner(build_config({"fold": args.fold, "fast": True, "fast_chunk": args.fast_chunk}))
        r.warm_up()
        t0 = time.perf_counter()
        while r.t < min(args.fast_seconds, 5.0):
            r.driver.command(0.2, 45.0, 0.0)
            r.step()
        return r.t / (time.perf_counter() - t0)
    finally:
        sim_runner.advance = today


def fast(args, env, tmp, kernel: str = "today") -> float:
    d, sim_out = run({"fold": args.fold, "fast": "true", "required_topics": '["capsule/state_batch"]',
                      "fast_chunk": args.fast_chunk, "fast_max_lead": args.fast_max_lead},
                     ["--topics", "batch"], args.fast_seconds, env, tmp, kernel)
    bseq, first, n = d["batches_batch_seq"], d["batches_first_seq"], d["batches_len"]
    lost_batches = int(bseq[-1] + 1 - len(bseq))
    expected = np.concatenate([[0], np.cumsum(n)[:-1]])
    lost_samples = int(round(args.fast_seconds / 1e-4)) + 1 - int(n.sum())
    gaps = int(np.count_nonzero(first != expected))
    wall, tb = d["batches_wall"], d["batch_t"][np.cumsum(n) - 1]
    ratio = (tb[-1] - tb[0]) / (wall[-1] - wall[0])
    base = baseline(args, kernel)
    print(f"fast mode, {kernel}'s kernel, {args.fast_seconds:g} s of model time (fold {args.fold}, "
          f"chunk {args.fast_chunk * 1e3:g} ms, fast_max_lead {args.fast_max_lead:g} s), "
          f"RELIABLE KEEP_ALL batch subscriber:")
    print(f"  model time / wall time  {ratio:.1f}x   (goal >= 50x)")
    print(f"  loop alone (no ROS)     {base:.1f}x   -> ROS side costs {100 * (1 - ratio / base):.0f}% of it")
    print("  " + [l for l in sim_out.splitlines() if "since start-up" in l][-1])
    print(f"  received {len(bseq)} batches, {int(n.sum())} samples; lost batches {lost_batches}, "
          f"lost samples {lost_samples}, seq gaps {gaps}")
    return ratio


def fast_recorded(args, env, tmp: Path, kernel: str = "today") -> float:
    """Fast mode, `./capsule record --suite` as the subscriber (see the module docstring, 3)."""
    from capsule_bag.reader import BagReader
    from capsule_bag.info import bag_info
    bag = tmp / f"rec-{kernel}"
    rec = start([sys.executable, str(ROOT / "tools" / "capsule_cli.py"), "record", "--suite", "-o", str(bag)], env)
    sim = None
    try:
        wait_line(rec, "READY", 60)
        ros = []
        for k, v in {"fold": args.fold, "fast": "true", "fast_chunk": args.fast_chunk, "duration": args.fast_seconds,
                     "state_rate": args.state_rate, "wait_for_recorder": "capsule_recorder"}.items():
            ros += ["-p", f"{k}:={v}"]
        sim = start([sys.executable, *NODE[kernel], "--ros-args", *ros], env)
        sim_out, _ = sim.communicate(timeout=args.fast_seconds * 10 + 300)
    finally:
        for p in (sim, rec):
            if p is not None:
                stop(p)
    if sim.returncode != 0 or rec.returncode != 0:
        raise SystemExit(f"simulator exit {sim.returncode}, recorder exit {rec.returncode}:\n{sim_out[-2000:]}")
    counts: dict[str, int] = {}
    logs = []
    for m in BagReader(bag).messages_by_time():
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if m.topic == "/capsule/state_batch":
            logs.append(m.log_time)
    if len(logs) < 2:
        raise SystemExit(f"the bag holds {len(logs)} batch(es):\n{sim_out[-2000:]}")
    span = (logs[-1] - logs[0]) * 1e-9
    ratio = (len(logs) - 1) * args.fast_chunk / span
    info = bag_info(bag)
    lossless, problems = info.lossless(sorted(t for t in counts if t != "/clock"))   # /clock has no seq
    print(f"fast mode, {kernel}'s kernel, {args.fast_seconds:g} s of model time (fold {args.fold}, chunk "
          f"{args.fast_chunk * 1e3:g} ms, state_rate {args.state_rate:g} Hz), ./capsule record --suite:")
    print(f"  model time / wall time  {ratio:.1f}x   (goal >= 50x)   from the bag's batch log times")
    print(f"  recorded {sum(counts.values())} messages: " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))
    print(f"  sequence check of every topic: {'complete' if lossless else 'INCOMPLETE: ' + '; '.join(problems)}")
    print("  " + [line for line in sim_out.splitlines() if "since start-up" in line][-1])
    return ratio


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true", help="5 s real time and 10 s fast")
    ap.add_argument("--rt-seconds", type=float, default=30.0)
    ap.add_argument("--fast-seconds", type=float, default=30.0)
    ap.add_argument("--fold", default="case3")
    ap.add_argument("--chunk", type=float, default=0.01, help="chunk in real-time mode [s]")
    ap.add_argument("--fast-chunk", type=float, default=0.05, help="chunk in fast mode [s] (fast_chunk)")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "61")))
    ap.add_argument("--skip-rt", action="store_true")
    ap.add_argument("--skip-fast", action="store_true")
    ap.add_argument("--fast-max-lead", type=float, default=0.1,
                    help="the node's fast_max_lead [s]: how far it may run ahead of the probe's command "
                         "stamps (0: not bound to the commanding probe, only to the batch subscriber's "
                         "back-pressure)")
    ap.add_argument("--recorder", action="store_true",
                    help="fast mode with ./capsule record --suite as the subscriber (no commanding probe)")
    ap.add_argument("--state-rate", type=float, default=0.0,
                    help="with --recorder: the node's state_rate (per-sample /capsule/state) [Hz]")
    ap.add_argument("--kernel", choices=("today", "baseline", "both"), default="both",
                    help="fast mode with today's integrator, the one before issue 14a, or both (ratio)")
    args = ap.parse_args()
    if args.short:
        args.rt_seconds, args.fast_seconds = 5.0, 10.0
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_rt:
            realtime(args, env, Path(tmp))
        if not args.skip_fast:
            kernels = ("baseline", "today") if args.kernel == "both" else (args.kernel,)
            run_fast = fast_recorded if args.recorder else fast
            rtf = {k: run_fast(args, env, Path(tmp), k) for k in kernels}
            if len(rtf) == 2:
                print(f"fast mode RTF: today {rtf['today']:.1f}x, baseline kernel {rtf['baseline']:.1f}x, "
                      f"ratio {rtf['today'] / rtf['baseline']:.2f}x")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
