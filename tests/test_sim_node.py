"""The simulator node in its own process, talking DDS to a controller-like probe in another
(tests/sim_probe.py). What the probe received is compared with the model's own `advance` for
the same inputs, bit for bit. No wall-clock assertions: everything is checked in model time."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from capsule_coil.contract import DriverState
from capsule_sim.sim_config import build_config
from capsule_sim.sim_runner import SimRunner
from rosproc import call, ros_client, wait_until  # noqa: F401  (fixture)

PROBE = str(Path(__file__).with_name("sim_probe.py"))
SIM = ["-m", "capsule_sim.sim_node", "--ros-args"]
START_TIMEOUT = 240  # a cold numba cache compiles the model for ~1 min on this kind of machine
FIELDS = ("t", "x_c", "v_c", "x_r", "v_r", "f_e", "f_i", "f_b", "f_f", "amplitude", "frequency", "phase")


def ros_params(params: dict) -> list[str]:
    out = []
    for k, v in params.items():
        v = ("true" if v else "false") if isinstance(v, bool) else v
        out += ["-p", f"{k}:={v}"]
    return out


def run_pair(ros_procs, tmp_path, params: dict, until: float, schedule=(), once=(), sim_args=(),
             until_refused: int = 0, probe_args=()) -> dict:
    """Probe first (READY), then the simulator waiting for it; both run to `until` model time.
    until_refused N: the probe also waits for a /coil/status counting N refusals, and the
    simulator (no duration) is stopped by SIGINT once the probe has REACHED both."""
    out = tmp_path / "probe.npz"
    probe = ros_procs.start_python([PROBE, "--out", out, "--until", until, "--schedule", json.dumps(schedule),
                                    "--once", json.dumps(once), "--until-refused", until_refused, *probe_args],
                                   name="probe")
    probe.wait_for_line("READY", timeout=60)
    duration = 0.0 if until_refused else until
    sim = ros_procs.start_python([*SIM, *ros_params({"required_subscribers": 1, "duration": duration, **params}),
                                  *sim_args], name="sim")
    sim.wait_for_line(r"running", timeout=START_TIMEOUT)
    if until_refused:
        probe.wait_for_line("REACHED", timeout=120)
        assert sim.stop() == 0, sim.output()
    assert probe.wait(timeout=120) == 0, probe.output()
    assert sim.wait(timeout=60) == 0, sim.output()
    assert sim.returncode == 0 and probe.returncode == 0
    d = dict(np.load(out))
    d["sim_output"] = sim.output()
    return d


def first_sent(d: dict, cmd: tuple[float, float, float]) -> float:
    """Model time at which the probe first sent `cmd` (A, f, ramp_time)."""
    sent = d["sent"]
    hit = np.nonzero((sent[:, 1] == cmd[0]) & (sent[:, 2] == cmd[1]) & (sent[:, 3] == cmd[2]))[0]
    assert len(hit), f"the probe never sent {cmd}"
    return float(sent[hit[0], 0])


def replay(params: dict, d: dict, commands: list[tuple[float, float, float]], until: float):
    """Rebuild the run with the node's own classes and the model's `advance`: chunk by chunk,
    the driver sees either the command it had or the next distinct one, never a later one (so a
    lost command fails), and a command never acts in a chunk that starts before the probe sent
    it (the probe re-sends its current command like a controller; with ramp_time 0 a repeat
    changes nothing but the watchdog). The choice is the one whose excitation matches what was
    published bit for bit. Which boundary a command reaches is the race of DDS against the
    simulator's next chunk, so one or more chunks late is not refused here."""
    cfg = build_config(params)
    runner = SimRunner(cfg)
    ends = np.cumsum(d["batches_len"]) - 1
    t_ends = d["batch_t"][ends]
    pending = list(commands)
    current = None
    segs = []
    lo = 0
    for k, t1 in enumerate(t_ends):
        hi = ends[k] + 1
        want_A, want_f = d["batch_amplitude"][lo:hi], d["batch_frequency"][lo:hi]
        options = [current] + pending[:1]
        for n, cmd in enumerate(options):
            saved = (copy.deepcopy(runner.driver), runner.state, runner.batch_seq, runner.event_seq)
            if cmd is not None:
                runner.driver.command(*cmd)
            chunk = runner.step(runner.next_boundary(until))
            if np.array_equal(chunk.seg.amplitude, want_A) and np.array_equal(chunk.seg.frequency, want_f):
                if n > 0:
                    t_sent = first_sent(d, cmd)
                    assert chunk.t0 >= t_sent - 1e-9, f"command {cmd} acts from t = {chunk.t0}, sent at {t_sent}"
                    current = cmd
                    del pending[:n]
                break
            runner.driver, runner.state, runner.batch_seq, runner.event_seq = saved
        else:
            import os
            if os.environ.get("SIM_TEST_DUMP"):
                np.savez(os.environ["SIM_TEST_DUMP"], **{k: v for k, v in d.items() if k != "sim_output"})
            pytest.fail(f"chunk {k} (t1 = {t1}): no command sequence reproduces the published excitation")
        segs.append(chunk.seg)
        lo = hi
    return segs, cfg


def assert_equal_to_model(d: dict, segs) -> None:
    for f in FIELDS:
        ref = np.concatenate([getattr(s, f) for s in segs])
        assert np.array_equal(d[f"batch_{f}"], ref), f"batch field {f} differs from advance()"
    assert np.array_equal(d["batch_mode"], np.concatenate([s.mode for s in segs]))
    assert np.array_equal(d["batch_fold_contact"], np.concatenate([s.fold_contact for s in segs]))
    ev = np.concatenate([s.events for s in segs])
    assert len(ev) == len(d["event_t"]) > 0
    assert np.array_equal(d["event_t"], ev["t"]) and np.array_equal(d["event_kind"], ev["kind"])
    for f in ("x_c", "v_c", "x_r", "v_r", "mode_before", "mode_after"):
        assert np.array_equal(d[f"event_{f}"], ev[f]), f"event field {f} differs"


# --- one fast run with a case-3 fold and a frequency change; most properties checked on it ----
SCHEDULE = [[0.0, 0.2, 45.0, 0.0], [0.6, 0.2, 55.0, 0.0]]
STREAM_PARAMS = {"fold": "case3", "fast": True}


@pytest.fixture(scope="module")
def stream(tmp_path_factory):
    from rosproc import ProcessTracker
    tracker = ProcessTracker()
    try:
        d = run_pair(tracker, tmp_path_factory.mktemp("stream"), STREAM_PARAMS, 1.2, SCHEDULE)
    finally:
        tracker.close()  # every process proven gone
    return d


def test_state_arrives_at_state_rate_in_model_time_with_consecutive_seq(stream):
    d = stream
    n = len(d["state_seq"])
    assert n == 1201  # 0 .. 1.2 s at 1 kHz, both ends
    assert np.array_equal(d["state_seq"], np.arange(n))
    assert np.all(np.diff(d["state_stamp"]) == 1_000_000)  # exactly 1 ms of model time
    assert d["state_stamp"][0] == 0


def test_batches_carry_every_sample_and_tile_the_sequence(stream):
    d = stream
    assert np.array_equal(d["batches_batch_seq"], np.arange(len(d["batches_len"])))
    firsts = d["batches_first_seq"]
    assert firsts[0] == 0 and np.array_equal(firsts[1:], np.cumsum(d["batches_len"])[:-1])
    t = d["batch_t"]
    assert len(t) == 12001 and np.allclose(t, np.arange(len(t)) * 1e-4, rtol=0, atol=1e-12)
    assert np.all(d["batches_dt"] == 1e-4)
    # a per-sample state is the batch sample with the same model time, field for field
    idx = np.arange(0, len(t), 10)
    for f in ("x_c", "v_c", "x_r", "v_r", "f_e", "amplitude", "frequency", "phase"):
        assert np.array_equal(d[f"state_{f}"], d[f"batch_{f}"][idx])
    assert np.array_equal(d["state_mode"], d["batch_mode"][idx])


def test_batched_samples_and_events_equal_the_models_trajectory(stream):
    segs, _ = replay(STREAM_PARAMS, stream, [(0.2, 45.0, 0.0), (0.2, 55.0, 0.0)], 1.2)
    assert_equal_to_model(stream, segs)


def test_events_agree_with_the_sampled_trajectory(stream):
    d = stream
    assert np.array_equal(d["event_seq"], np.arange(len(d["event_seq"])))
    assert np.array_equal(d["events_batch_seq"], d["batches_batch_seq"])
    t, mode = d["batch_t"], d["batch_mode"]
    g1 = 1.6e-3
    k1 = d["event_kind"] == 0  # IMPACT_K1_BEGIN: x_r reaches g1
    assert k1.sum() > 10 and np.allclose(d["event_x_r"][k1], g1, atol=1e-9)
    checked = 0
    te = d["event_t"]
    for j in range(len(te)):
        i = np.searchsorted(t, te[j])  # first sample at or after the event
        if i == 0 or i >= len(t) or t[i] == te[j]:
            continue
        # only events alone in their sample interval can be compared with the samples
        if (j > 0 and te[j - 1] > t[i - 1]) or (j + 1 < len(te) and te[j + 1] < t[i]):
            continue
        assert mode[i - 1] == d["event_mode_before"][j] and mode[i] == d["event_mode_after"][j]
        checked += 1
    assert checked > 0.8 * len(te)
    # stamps are the located times, and each event sits in the batch that covers its time
    assert np.all(np.abs(d["event_stamp_ns"] - np.round(te * 1e9)) <= 1)


def test_clock_is_monotonic_and_matches_state_stamps(stream):
    clock = stream["clock"]
    # 100 Hz of model time; KEEP_LAST 10 by contract, so a slow subscriber in fast mode may
    # miss some, but never sees time go back and always gets the last one
    assert 10 < len(clock) <= 121 and clock[-1] == 1_200_000_000
    assert np.all(clock % 10_000_000 == 0)
    assert np.all(np.diff(clock) > 0)
    assert set(clock.tolist()) <= set(stream["state_stamp"].tolist())


def test_frequency_change_keeps_the_force_continuous(stream):
    d = stream
    f_e, freq, ph, A = d["batch_f_e"], d["batch_frequency"], d["batch_phase"], d["batch_amplitude"]
    changing = np.nonzero((freq > 45.0) & (freq < 55.0))[0]
    assert len(changing) > 10  # slewed at 200 Hz/s: 50 ms from 45 to 55 Hz
    # (linear interpolation inside advance() may put a sample an ulp past the ramp's end)
    assert np.all(np.diff(freq) >= -1e-12) and freq[-1] == pytest.approx(55.0, abs=1e-12)
    # f_e = A sin(phase): a restart of the phase would jump by up to 2A; continuous motion
    # moves at most A * 2 pi f * dt per sample
    dt = 1e-4
    assert np.max(np.abs(np.diff(f_e))) <= 0.2 * 2 * math.pi * 55.0 * dt * 1.01
    dph = np.diff(np.unwrap(ph))
    expected = 2 * math.pi * 0.5 * (freq[1:] + freq[:-1]) * dt
    driven = (A[1:] > 0) & (A[:-1] > 0)  # (f jumps once, at the start, while A is still 0)
    assert driven.sum() > 5000  # (before the first command arrives the simulator runs free)
    assert np.allclose(dph[driven], expected[driven], rtol=0, atol=1e-9)
    assert np.allclose(f_e, A * np.sin(ph), atol=1e-12)


def test_coil_status_reports_active_sim_driver(stream):
    d = stream
    assert set(d["status_driver"].tolist()) == {"sim"}
    assert d["status_state"][-1] == DriverState.ACTIVE
    assert d["status_applied_frequency"][-1] == 55.0
    assert np.all(np.diff(d["status_stamp"]) > 0)
    assert d["status_commands_refused"][-1] == 0


def test_fast_mode_does_not_wait_for_a_client_that_reports_its_progress_without_commanding(ros_procs, tmp_path):
    """Fast mode, a client that commands until 0.3 s and then only reports (its /controller/status
    stamped with the model time it has seen, as an idle controller does) and a fast_lead_timeout
    of an hour: the simulator follows the reports, runs to the end and never leaves the client
    behind; with only its commands as progress it would wait at 0.3 s + lead for the hour (the
    test's timeout). The driver's watchdog then fires 0.5 s of model time after the last command
    that reached it, as it should when nobody commands."""
    d = run_pair(ros_procs, tmp_path, {"fast": True, "fast_lead_timeout": 3600.0}, 1.5,
                 [[0.0, 0.15, 45.0, 0.0], [0.3, None]], probe_args=["--report-status"])
    assert "left behind" not in d["sim_output"]
    assert d["batch_t"][-1] == pytest.approx(1.5, abs=1e-9)
    st, state = d["status_stamp"] * 1e-9, d["status_state"]
    last_cmd = d["sent"][:, 0].max()
    assert last_cmd < 0.3 + 1e-9
    fault = st[state == DriverState.FAULT]
    assert len(fault) and last_cmd + 0.5 - 1e-9 <= fault[0] <= 1.5, (last_cmd, fault[:3])


# --- watchdog and refusals ------------------------------------------------------------------
BAD = [[0.20, "NaN", 45.0, 0.0], [0.22, "Infinity", 45.0, 0.0], [0.24, -0.1, 45.0, 0.0],
       [0.26, 0.3, 45.0, 0.0], [0.28, 0.1, "NaN", 0.0], [0.30, 0.1, 500.0, 0.0], [0.32, 0.1, 45.0, -1.0]]


def test_bad_commands_refused_counted_never_applied_and_watchdog_zeroes_force(ros_procs, tmp_path):
    schedule = [[0.0, 0.15, 45.0, 0.0], [0.6, None], [1.3, 0.15, 45.0, 0.0]]
    once = [[t, float(A), float(f), float(r)] for t, A, f, r in BAD]
    # (the simulator leaves the silent probe behind after fast_lead_timeout, 1 s here, so the commands it
    # sends from 1.3 s on may reach the simulator well after 1.8 s: wait for their refusal)
    d = run_pair(ros_procs, tmp_path, {"fast": True, "fast_lead_timeout": 1.0}, 1.8, schedule, once,
                 until_refused=len(BAD) + 1)
    A, t = d["batch_amplitude"], d["batch_t"]
    # never applied: the amplitude only ever is the valid command's, ramping, or zero
    assert np.all(np.isfinite(A)) and A.max() == pytest.approx(0.15, abs=1e-15)  # (interpolation ulp)
    assert np.all(np.isfinite(d["batch_frequency"])) and set(np.unique(d["batch_frequency"])) <= {10.0, 45.0}
    st = d["status_stamp"] * 1e-9
    refused = d["status_commands_refused"]
    # every bad command is counted once, whenever it reached the simulator (fast mode: the
    # simulator may run ahead of the probe, by how much depends on the machine's load)
    assert np.all(np.diff(refused) >= 0)
    reasons = set(d["status_last_refusal"].tolist())
    assert "ramp_time = -1 is negative" in reasons  # the last one sent, so the last refused
    # the last valid command was sent before 0.6 s (probe's model time); it reached the
    # simulator some model time later, at t_command = stamp - command_age of its status
    sent = d["sent"]
    last_valid = sent[(sent[:, 0] < 0.6) & (sent[:, 1] == 0.15), 0].max()
    active = (d["status_state"] == DriverState.ACTIVE) & (d["status_command_age"] >= 0.0) & (st < 1.3)
    t_command = np.max(st[active] - d["status_command_age"][active])
    assert t_command >= last_valid - 1e-9  # (causality: received after it was sent)
    full = t[np.nonzero(A >= 0.15 - 1e-12)[0][0]]  # (the first command may arrive late)
    drop = t[np.nonzero((t > full) & (A < 0.15 - 1e-12))[0][0]]  # the force starts to go away
    tick = 1e-3
    # the watchdog fires watchdog_timeout (0.5 s) after that arrival, to its tick
    assert t_command + 0.5 - 1e-9 <= drop <= t_command + 0.5 + 2 * tick
    # all bad ones arrived before the last valid one (one RELIABLE topic keeps order), and
    # none is refused after the fault until new commands come (sent from 1.3 s on)
    after = (st >= drop) & (st < 1.3)
    assert after.sum() > 0 and np.all(refused[after] == len(BAD))
    assert np.allclose(A[(t >= full) & (t < drop - tick)], 0.15, rtol=0, atol=1e-15)
    assert np.all(A[t >= drop + 0.1 + tick] == 0.0)  # zero within fault_ramp_time, and stays
    assert np.all(np.diff(A[t >= drop - tick]) <= 1e-15)
    faulted = d["status_state"] == DriverState.FAULT
    assert faulted[-1] and "watchdog" in d["status_fault_reason"][-1]
    # commands after the fault are refused too, and it stays at zero
    assert refused[-1] > len(BAD) and "fault" in d["status_last_refusal"][-1]


# --- the RL coil, swapped in by configuration; the probe is the same -------------------------
def test_rl_coil_swapped_by_configuration_controller_untouched(ros_procs, tmp_path):
    params = {"fast": True, "coil.driver": "rl_coil"}
    d = run_pair(ros_procs, tmp_path, params, 1.0, [[0.0, 0.2, 45.0, 0.0]])
    assert set(d["status_driver"].tolist()) == {"rl_coil"}
    A, t = d["batch_amplitude"], d["batch_t"]
    on = t[np.nonzero(A > 0)[0][0]]  # the first command may arrive late (fast mode runs free until then)
    assert on < 0.6
    # the ideal coil would be at 0.2 N 40 ms after the start (5 N/s); the RL coil (tau 20 ms)
    # is still below, and close to it after ~10 tau
    assert A[np.searchsorted(t, on + 0.045)] < 0.19
    assert A[np.searchsorted(t, on + 0.3)] == pytest.approx(0.2, abs=1e-4)
    assert np.all(np.diff(A[t >= on]) >= -1e-15)  # no overshoot-and-back
    segs, _ = replay(params, d, [(0.2, 45.0, 0.0)], 1.0)
    assert_equal_to_model(d, segs)


# --- parameters -------------------------------------------------------------------------------
@pytest.mark.parametrize("yaml_text, words", [
    ("capsule_sim:\n  ros__parameters:\n    capsule.k: -5.0\n", ["capsule.k", "-5.0", "(0, 1e+06] N/m"]),
    ("capsule_sim:\n  ros__parameters:\n    coil.peak_amplitude: 0.1\n", ["coil.peak_amplitude", "0.1"]),
    ("capsule_sim:\n  ros__parameters:\n    fold: case9\n", ["fold", "case9", "case5"]),
    ("capsule_sim:\n  ros__parameters:\n    capsul.k: 5.0\n", ["capsul.k", "unknown"]),
    ("capsule_sim:\n  ros__parameters:\n    state_rate: 3000.0\n", ["state_rate", "3000", "sample_period"]),
    ("capsule_sim: [1, 2\n", ["not valid YAML"]),
])
def test_bad_param_file_refused_naming_the_parameter(ros_procs, tmp_path, yaml_text, words):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml_text)
    p = ros_procs.start(["./capsule", "sim", "--params", str(f), "--duration", "0.1"], name="sim")
    rc = p.wait(timeout=120)
    out = p.output()
    assert rc != 0 and "running" not in out, out
    for w in words:
        assert w in out, out


@pytest.mark.parametrize("name", ["default", "case3", "fold_train", "custom_folds", "rl_coil"])
def test_repo_param_files_are_accepted(name):
    import yaml

    from capsule_model.presets import repo_root
    data = yaml.safe_load((repo_root() / "config" / "sim" / f"{name}.yaml").read_text())
    cfg = build_config(data["capsule_sim"]["ros__parameters"])
    assert cfg.values["capsule.k"] == 62.0
    if name == "fold_train":
        assert len(cfg.folds) == 3 and cfg.folds[1].g_b > 0.03
    if name == "custom_folds":
        assert len(cfg.folds) == 2


# --- services: step, pause/resume, reset (a client in this process, the simulator in its own) --


def test_step_pause_resume_and_reset_services(ros_procs, ros_client):
    from capsule_msgs.msg import CapsuleState
    from capsule_msgs.srv import ResetSimulation, StepSimulation
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import SetBool
    got: list[tuple[int, int, float]] = []
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
    sub = ros_client.create_subscription(
        CapsuleState, "capsule/state",
        lambda m: got.append((m.seq, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.x_c)), qos)
    sim = ros_procs.start_python([*SIM, *ros_params({"start_paused": True, "real_time_factor": 2.0})], name="sim")
    sim.wait_for_line("running", timeout=START_TIMEOUT)
    wait_until(lambda: sub.get_publisher_count() >= 1)  # paused: nothing is published before the step

    r = call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.05))
    assert r.success and r.model_time == pytest.approx(0.05, abs=1e-12), r.message
    wait_until(lambda: len(got) >= 51)
    assert [g[0] for g in got] == list(range(51)) and got[-1][1] == 50_000_000
    r = call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.0305))
    assert r.success and r.model_time == pytest.approx(0.0805, abs=1e-12)  # a step may end mid-chunk
    wait_until(lambda: len(got) >= 81)
    assert not call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=-1.0)).success

    assert call(ros_client, SetBool, "sim/pause", SetBool.Request(data=False)).success  # resume, paced x2
    wait_until(lambda: got[-1][1] >= 300_000_000)
    r = call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.01))
    assert not r.success and "paused" in r.message  # stepping a running simulator is refused
    r = call(ros_client, SetBool, "sim/pause", SetBool.Request(data=True))
    assert r.success and "paused" in r.message
    t_paused = float(r.message.split("t = ")[1].split()[0])
    wait_until(lambda: got[-1][1] >= round(t_paused * 1e9))  # everything up to the pause arrives
    n = len(got)
    stamps = np.array([g[1] for g in got])
    assert np.array_equal([g[0] for g in got], np.arange(n)) and np.all(np.diff(stamps) == 1_000_000)
    assert stamps[-1] == round(t_paused * 1e9)  # nothing published beyond the pause
    assert call(ros_client, SetBool, "sim/pause", SetBool.Request(data=True)).success  # idempotent

    r = call(ros_client, ResetSimulation, "sim/reset",
             ResetSimulation.Request(use_state=True, x_c=0.001, fold="case2"))
    assert r.success, r.message
    bad = call(ros_client, ResetSimulation, "sim/reset", ResetSimulation.Request(fold="case9"))
    assert not bad.success and "case9" in bad.message
    # the coil driver's lifecycle over /coil/transition, served while paused
    from capsule_msgs.srv import DriverTransition as DT
    r = call(ros_client, DT, "coil/transition", DT.Request(transition=DT.Request.CONFIGURE))
    assert not r.success and r.state == DriverState.ACTIVE and "only from unconfigured" in r.message
    r = call(ros_client, DT, "coil/transition", DT.Request(transition=DT.Request.DEACTIVATE))
    assert r.success and r.state == DriverState.INACTIVE
    r = call(ros_client, DT, "coil/transition", DT.Request(transition=DT.Request.ACTIVATE))
    assert r.success and r.state == DriverState.ACTIVE
    got.clear()
    assert call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.02)).model_time == \
        pytest.approx(0.02, abs=1e-12)
    wait_until(lambda: len(got) >= 21)
    assert got[0][:2] == (0, 0) and got[0][2] == 0.001  # seq and time start again, from the given state
    assert sim.stop() == 0  # SIGINT: clean exit
    assert "stopped at t = 0.020000 s" in sim.output()


def test_a_step_past_the_duration_is_answered_and_the_simulator_exits(ros_procs, ros_client):
    """Paused at 0, duration 0.2 s, a step of 0.5 s: integrated to 0.2 s, answered refused with
    the time reached and the reason (the sim/* services are coroutines awaiting the simulation
    thread, which ends at the duration: the reply must still go out), then exit 0. Before, the
    step looped at the duration without end, and a reply pending at the thread's end was lost."""
    from capsule_msgs.srv import StepSimulation
    sim = ros_procs.start_python([*SIM, *ros_params({"start_paused": True, "duration": 0.2})], name="sim")
    sim.wait_for_line("running", timeout=START_TIMEOUT)
    r = call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.5))
    assert not r.success and r.model_time == pytest.approx(0.2, abs=1e-12), r.message
    assert "before the step's end 0.500000 s (the run's duration)" in r.message, r.message
    assert sim.wait(timeout=60) == 0, sim.output()
    assert "stopped at t = 0.200000 s" in sim.output()


# --- stopping mid-run leaves no half chunk and lets the lossless subscriber catch up --------
def test_sigint_mid_run_finishes_the_chunk_and_drains(ros_procs, tmp_path):
    import re
    import signal
    out = tmp_path / "probe.npz"
    probe = ros_procs.start_python([PROBE, "--out", out, "--progress", "0.1",
                                    "--schedule", json.dumps([[0.0, 0.1, 40.0, 0.0]])], name="probe")
    probe.wait_for_line("READY", timeout=60)
    sim = ros_procs.start_python([*SIM, *ros_params({"required_subscribers": 1, "fast": True})], name="sim")
    sim.wait_for_line("running", timeout=START_TIMEOUT)
    probe.wait_for_line(r"AT 0\.[3-9]", timeout=120)
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=60) == 0, sim.output()
    t_end = float(re.search(r"stopped at t = ([0-9.]+) s", sim.output()).group(1))
    probe.send_signal(signal.SIGINT)
    assert probe.wait(timeout=30) == 0, probe.output()
    d = dict(np.load(out))
    n_batches = len(d["batches_len"])
    assert np.array_equal(d["batches_batch_seq"], np.arange(n_batches))
    assert d["batch_t"][-1] == pytest.approx(t_end, abs=1e-9)  # the last chunk is whole
    assert round(t_end / 0.01, 6).is_integer()
    assert len(d["batch_t"]) == round(t_end / 1e-4) + 1  # every sample up to the stop
    assert np.array_equal(d["state_seq"], np.arange(round(t_end * 1000) + 1))  # and every state
    assert len(d["events_batch_seq"]) == n_batches


@pytest.mark.no_lab_driver   # the file lists the suite's own drivers' settings: not while a lab's is installed
def test_default_param_file_lists_every_parameter_with_its_default():
    from capsule_model.presets import repo_root
    from capsule_sim.sim_config import defaults_yaml
    assert (repo_root() / "config" / "sim" / "default.yaml").read_text() == defaults_yaml(), \
        "regenerate: python -m capsule_sim.sim_config > config/sim/default.yaml"
