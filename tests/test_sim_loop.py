"""The simulator's loop without ROS (capsule_sim.loop): what it publishes through its port, in
what order, and how it answers pause/step/reset, checked against hand counts (1 kHz state, 100 Hz
clock, one batch per chunk) without a DDS participant. rclpy is blocked from the interpreter in
the first test, so the loop cannot lean on it."""
from __future__ import annotations

import math
import subprocess
import sys
import threading
import time

import pytest

from rosproc import REPO_ROOT


def test_the_loop_imports_without_rclpy():
    code = ("import importlib.abc, sys\n"
            "class NoRos(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('rclpy', 'capsule_msgs', 'rosgraph_msgs', 'builtin_interfaces'):\n"
            "            raise ModuleNotFoundError(name)\n"
            "sys.meta_path.insert(0, NoRos())\n"
            "import capsule_sim.loop\nprint('ok')")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO_ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


class RecordingPort:
    """A port that keeps what the loop publishes, in order: ('state', t, seq), ('clock', t),
    ('batch', t0, t1), ('status', t)."""

    def __init__(self, client=(-math.inf, -math.inf)) -> None:
        self.log: list[tuple] = []
        self.client_t, self.client_wall = client
        self.drained = None
        self._chunk = None

    def ready(self) -> bool:
        return True

    def wants_state(self) -> bool:
        return True

    def start_chunk(self, chunk, idx) -> None:
        self._chunk, self._idx = chunk, idx

    def state(self, n: int, seq: int) -> None:
        self.log.append(("state", float(self._chunk.seg.t[self._idx[n]]), seq))

    def clock(self, t: float) -> None:
        self.log.append(("clock", t))

    def end_chunk(self, chunk) -> tuple[int, int]:
        self.log.append(("batch", chunk.t0, chunk.t1))
        return 1, len(chunk.seg.events)

    def status(self, driver, t: float) -> None:
        self.log.append(("status", t))

    def apply_pending(self, driver) -> bool:
        return False

    def pending(self) -> bool:
        return False

    def cancel_pending(self, why: str, driver) -> None:
        pass

    def client(self) -> tuple[float, float]:
        return self.client_t, self.client_wall

    def conflict(self) -> bool:
        return False

    def finish(self, drain: bool) -> None:
        self.drained = drain

    def account(self) -> dict:
        return {"conflict": ""}

    def kind(self, k: str) -> list[tuple]:
        return [e for e in self.log if e[0] == k]


def make(port, **params):
    from capsule_sim.loop import SimLoop
    from capsule_sim.sim_config import build_config
    lines: list[str] = []
    return SimLoop(build_config({"fold": "case3", **params}), port, log=lines.append), lines


def test_a_fast_run_publishes_every_state_clock_and_batch_in_model_time_order(capsys):
    """0.2 s of model time, fast chunks of 50 ms: 200 states at 1 kHz (seq 0..199, t = seq ms;
    the first chunk holds t = 0 too, so 201), clock at 100 Hz, 4 batches tiling (0, 0.2],
    statuses at 10 Hz; nothing stamped later than the batch that closes its chunk."""
    port = RecordingPort()
    loop, lines = make(port, fast=True, duration=0.2, fast_max_lead=0.0)
    loop.run()
    states, clocks, batches = port.kind("state"), port.kind("clock"), port.kind("batch")
    # status_rate 50 Hz, at most one per 50 ms chunk
    assert [s[1] for s in port.kind("status")] == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2])
    assert [s[2] for s in states] == list(range(201))
    assert [s[1] for s in states] == pytest.approx([k * 1e-3 for k in range(201)], abs=1e-12)
    assert [c[1] for c in clocks] == pytest.approx([k * 1e-2 for k in range(21)], abs=1e-12)
    assert [x for b in batches for x in b[1:]] == pytest.approx([0.0, 0.05, 0.05, 0.1, 0.1, 0.15, 0.15, 0.2])
    # states, clock and batches in model-time order (a driver status between chunks is stamped
    # with the integrated time, up to one chunk ahead of the published one: not checked here)
    stamps = [e[1] if e[0] != "batch" else e[2] for e in port.log if e[0] != "status"]
    assert stamps == sorted(stamps)
    assert loop.runner.t == pytest.approx(0.2) and loop.exit_code == 0 and port.drained is True
    assert loop.counts["state"] == 201 and loop.counts["batch"] == 4
    assert any("duration 0.2 s of model time reached" in ln for ln in lines)
    from capsule_graph.log import parse_summary
    summary = [parse_summary(ln) for ln in capsys.readouterr().out.splitlines() if parse_summary(ln)]
    assert len(summary) == 1 and summary[0]["node"] == "capsule_sim"
    assert summary[0]["state"] == 201 and summary[0]["batches"] == 4 and summary[0]["zero_force_chunks"] == 0
    assert summary[0]["model_time"] == pytest.approx(0.2) and summary[0]["exit_code"] == 0
    # the in-process driver's pieces cover the whole run; the port's own fields are in the same line
    assert summary[0]["applied_until"] == pytest.approx(0.2) and summary[0]["conflict"] == ""


def _running(loop):
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    return th


def test_pause_step_and_reset_are_answered_by_the_loop_between_chunks():
    """Started paused: a step of 30 ms integrates exactly to t = 0.03 s; a step while running is
    refused; a reset goes back to t = 0; after the loop stops, a request is refused at once."""
    from capsule_sim.loop import SimRequest
    port = RecordingPort()
    loop, _ = make(port, start_paused=True, fast=True, fast_chunk=0.01, fast_max_lead=0.0)
    th = _running(loop)

    def ask(kind, **args):
        r = loop.submit(SimRequest(kind, **args))
        assert r.wait(60), kind
        return r

    r = ask("step", duration=0.03)
    assert r.ok and r.model_time == pytest.approx(0.03), r.message
    assert port.kind("batch")[-1][2] == pytest.approx(0.03)
    assert ask("pause", pause=False).ok
    r = ask("step", duration=0.01)
    assert not r.ok and "paused simulator" in r.message
    assert ask("pause", pause=True).ok
    r = ask("reset", use_state=False, x_c=0.0, v_c=0.0, x_r=0.0, v_r=0.0, fold="")
    assert r.ok and r.model_time == 0.0 and loop.runner.t == 0.0
    loop.request_stop()
    th.join(30)
    assert not th.is_alive()
    late = loop.submit(SimRequest("pause", pause=False))
    assert late.wait(0) and not late.ok and "simulator stopped" in late.message


def test_fast_mode_stays_within_its_lead_of_a_commanding_client():
    """A client that has seen t = 0 (and keeps answering: fresh wall time) holds the loop within
    fast_max_lead + 2 chunks (+ the chunk integrated ahead) until its stamps advance."""
    port = RecordingPort(client=(0.0, time.monotonic() + 3600.0))
    loop, _ = make(port, fast=True, fast_chunk=0.01, fast_max_lead=0.05, fast_lead_timeout=3600.0)
    th = _running(loop)
    end = time.monotonic() + 60
    while loop.timing["wait_client"] == 0.0 and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(0.2)      # held: it does not move on
    held = loop.runner.t
    assert 0.05 < held <= 0.05 + 2 * 0.01 + 0.01 + 1e-9, held
    port.client_t = 0.5  # the client has caught up to 0.5 s
    loop.notify()
    while loop.runner.t < 0.5 and time.monotonic() < end:
        time.sleep(0.01)
    loop.request_stop()
    th.join(30)
    assert 0.5 <= loop.runner.t <= 0.5 + 0.05 + 3 * 0.01 + 1e-9


def test_fast_mode_counts_its_patience_from_its_own_wait_not_from_the_clients_last_command():
    """A client that last advanced 5 s of wall time ago, as a simulator stopped (SIGSTOP) or
    starved for 5 s finds its controller on resuming: the silence was the simulator's own, so it
    still waits for the client its whole fast_lead_timeout (1 s), from the wait's start, before
    leaving it behind, once, with one line saying so; it does not wait again for the same
    stamp. (Before: 5 s > 1 s, the client counted as silent at once; the loop ran ahead without
    waiting, further than the driver's 0.5 s watchdog before the client's next command.)"""
    port = RecordingPort(client=(0.0, time.monotonic() - 5.0))
    loop, lines = make(port, fast=True, fast_chunk=0.01, fast_max_lead=0.05, fast_lead_timeout=1.0, duration=0.3)
    loop.run()
    behind = [ln for ln in lines if "left behind" in ln]
    assert len(behind) == 1 and "silent at model time 0.000 s for 1 s (wall) of waiting" in behind[0], lines
    assert loop.timing["wait_client"] >= 1.0     # the patience given, waited (a lower bound)
    assert loop.runner.t == pytest.approx(0.3)   # then left behind: the run went on to its end
