"""The coil driver contract without ROS: lifecycle, limits, boost budget, watchdog, refusals,
phase continuity, and the RL coil's first-order lag."""
from __future__ import annotations

import math

import numpy as np
import pytest

from capsule_coil.contract import (CoilDriver, CoilLimits, DriverState, ParameterError, Piece,
                              Transition)
from capsule_coil.drivers.rl import RLCoil
from capsule_coil.drivers.sim import SimulatedCoil
from capsule_coil.registry import drivers, make_driver

LIM = CoilLimits()  # 0.2 N continuous, 0.25 N peak, 2 s boost in 10 s, 10-80 Hz, 5 N/s, 200 Hz/s


def active(cls=SimulatedCoil, **limits) -> SimulatedCoil:
    d = cls(CoilLimits(**limits)) if limits else cls()
    assert d.transition(Transition.CONFIGURE).success
    assert d.transition(Transition.ACTIVATE).success
    return d


def run(d, t_end: float, every: float = 0.01, command=None) -> list[Piece]:
    """Advance in steps of `every`, re-sending `command` at each step like a controller."""
    pieces = []
    t = d.t
    while t < t_end - 1e-12:
        t = min(t_end, t + every)
        if command is not None:
            d.command(*command)
        pieces += d.update(t)
    return pieces


def amplitude_at(pieces: list[Piece], t: float) -> float:
    for p in pieces:
        if p.t0 <= t <= p.t1:
            return p.amplitude0 + (p.amplitude1 - p.amplitude0) * (t - p.t0) / (p.t1 - p.t0)
    raise ValueError(t)


@pytest.mark.parametrize("name", sorted(drivers()))
def test_every_registered_driver_starts_unconfigured_at_zero_and_refuses_commands(name):
    """The protocol's face before any hardware is touched (the full behaviour of each driver is
    tests/test_coil_conformance.py): unconfigured, named by its registry name, a command refused
    with a reason, and time tiled at A = 0 (... and do what they say)."""
    d = drivers()[name]()
    assert isinstance(d, CoilDriver)                 # the methods exist (runtime_checkable) ...
    assert d.state == DriverState.UNCONFIGURED and d.status().state == DriverState.UNCONFIGURED
    assert d.status().driver == name
    r = d.command(0.1, 45.0, 0.0, -1.0, 0.0)
    assert not r.accepted and "unconfigured" in r.reason
    pieces = d.update(0.05)
    assert pieces[0].t0 == 0.0 and pieces[-1].t1 == 0.05
    assert all(a.t1 == b.t0 for a, b in zip(pieces, pieces[1:]))
    assert all(p.amplitude0 == p.amplitude1 == 0.0 for p in pieces)


def test_lifecycle_follows_unconfigured_inactive_active():
    d = SimulatedCoil()
    assert d.state == DriverState.UNCONFIGURED
    r = d.transition(Transition.ACTIVATE)
    assert not r.success and "only from inactive" in r.message and d.state == DriverState.UNCONFIGURED
    assert d.transition(Transition.CONFIGURE).state == DriverState.INACTIVE
    assert d.transition(Transition.ACTIVATE).state == DriverState.ACTIVE
    assert d.transition(Transition.DEACTIVATE).state == DriverState.INACTIVE
    assert d.transition(Transition.CLEANUP).state == DriverState.UNCONFIGURED
    assert not d.transition(Transition.RESET_FAULT).success


def test_commands_refused_unless_active():
    d = SimulatedCoil()
    r = d.command(0.1, 45.0, 0.0)
    assert not r.accepted and "unconfigured" in r.reason
    d.transition(Transition.CONFIGURE)
    assert "activate it first" in d.command(0.1, 45.0, 0.0).reason
    assert d.refused == 2 and d.accepted == 0


@pytest.mark.parametrize("A, f, ramp, why", [
    (math.nan, 45.0, 0.0, "amplitude = nan is not finite"),
    (math.inf, 45.0, 0.0, "amplitude = inf is not finite"),
    (-0.1, 45.0, 0.0, "amplitude = -0.1 is negative"),
    (0.3, 45.0, 0.0, "above the peak limit 0.25 N"),
    (0.1, math.nan, 0.0, "frequency = nan is not finite"),
    (0.1, -45.0, 0.0, "frequency = -45 is negative"),
    (0.1, 5.0, 0.0, "outside the band [10, 80] Hz"),
    (0.1, 500.0, 0.0, "outside the band [10, 80] Hz"),
    (0.1, 45.0, -1.0, "ramp_time = -1 is negative"),
    (0.1, 45.0, math.inf, "ramp_time = inf is not finite"),
])
def test_bad_command_refused_counted_and_never_applied(A, f, ramp, why):
    d = active()
    run(d, 0.1, command=(0.1, 40.0, 0.0))
    before = (d.A, d.f, d.accepted)
    r = d.command(A, f, ramp)
    assert not r.accepted and why in r.reason
    assert d.refused == 1 and d.status().last_refusal == r.reason
    pieces = d.update(0.2)
    assert all(p.amplitude0 == p.amplitude1 == 0.1 and p.frequency1 == 40.0 for p in pieces)
    assert (d.A, d.f, d.accepted) == before


def test_activation_starts_from_zero_not_from_the_last_command():
    d = active()
    run(d, 0.2, command=(0.15, 45.0, 0.0))
    assert d.A == 0.15
    d.transition(Transition.DEACTIVATE)
    run(d, 0.3)
    assert d.A == 0.0
    d.transition(Transition.ACTIVATE)
    pieces = run(d, 0.4)  # no new command: nothing applied
    assert all(p.amplitude0 == p.amplitude1 == 0.0 for p in pieces)


def test_activate_refused_while_still_ramping_down():
    d = active()
    run(d, 0.1, command=(0.2, 45.0, 0.0))
    d.transition(Transition.DEACTIVATE)
    d.update(0.101)  # 5 N/s: 0.2 N needs 40 ms to reach zero
    r = d.transition(Transition.ACTIVATE)
    assert not r.success and "ramping down" in r.message


def test_amplitude_slew_limit_holds_for_a_step_command():
    d = active()
    pieces = run(d, 0.1, command=(0.2, 45.0, 0.0))
    for p in pieces:
        assert abs(p.amplitude1 - p.amplitude0) <= LIM.amplitude_slew * (p.t1 - p.t0) * (1 + 1e-9)
    # 0 -> 0.2 N at 5 N/s takes 40 ms
    assert amplitude_at(pieces, 0.02) == pytest.approx(0.1, abs=1e-12)
    assert amplitude_at(pieces, 0.05) == pytest.approx(0.2, abs=1e-15)


def test_ramp_time_makes_the_change_linear_over_that_time():
    d = active()
    run(d, 0.1, command=(0.1, 40.0, 0.0))
    d.command(0.15, 50.0, 0.5)  # 0.1 N/s and 20 Hz/s: both under the slew limits
    pieces = d.update(0.6)
    assert amplitude_at(pieces, 0.35) == pytest.approx(0.125, abs=1e-12)
    assert d.A == pytest.approx(0.15, abs=1e-12) and d.f == pytest.approx(50.0, abs=1e-9)


def test_frequency_change_is_slewed_and_phase_continuous():
    d = active()
    run(d, 0.1, command=(0.2, 45.0, 0.0))
    pieces = run(d, 0.3, command=(0.2, 55.0, 0.0))
    for a, b in zip(pieces, pieces[1:]):
        assert a.t1 == b.t0 and a.frequency1 == b.frequency0 and a.amplitude1 == b.amplitude0
    for p in pieces:
        assert abs(p.frequency1 - p.frequency0) <= LIM.frequency_slew * (p.t1 - p.t0) * (1 + 1e-9)
    # the driver's phase is the integral of 2 pi f over the pieces
    expected = 0.0
    d2 = active()
    pieces2 = run(d2, 0.1, command=(0.2, 45.0, 0.0)) + run(d2, 0.3, command=(0.2, 55.0, 0.0))
    for p in pieces2:
        expected += 2 * math.pi * 0.5 * (p.frequency0 + p.frequency1) * (p.t1 - p.t0)
    assert d2.phase == pytest.approx(expected % (2 * math.pi), abs=1e-9)


@pytest.mark.parametrize("psi", [0.0, 1.0, 4.0, 6.2])
def test_synchronised_start_waits_for_the_drive_phase_whatever_the_command_time(psi):
    f, tick = 12.0, LIM.tick
    starts = []
    for t_cmd in (0.3, 0.31, 0.3333, 0.37):   # a controller's latency varies
        d = active()
        run(d, t_cmd, command=(0.0, f, 0.0))   # A = 0 at the kick frequency: the phase runs
        pieces = run(d, t_cmd + 0.3, command=(0.18, f, 0.0, psi))   # re-sent every 10 ms
        t_on = next(p.t0 for p in pieces if p.amplitude1 > p.amplitude0)
        # the phase is 2 pi f t (f taken at once at A = 0, from t = 0): the ramp starts at the
        # tick where it passes psi, at most one tick early, and less than a period after the command
        assert t_cmd <= t_on < t_cmd + 1.0 / f
        assert 0.0 <= ((psi - 2 * math.pi * f * t_on) % (2 * math.pi)) <= 2 * math.pi * f * tick + 1e-9
        assert d.A == pytest.approx(0.18)   # then it ramps at the slew limit and holds, not re-armed
        starts.append((2 * math.pi * f * t_on) % (2 * math.pi))
    assert max(starts) - min(starts) <= 2 * math.pi * f * tick + 1e-9 or psi < 2 * math.pi * f * tick


def test_burst_ends_burst_time_after_its_synchronised_start_and_repeats_do_not_rearm():
    f, psi, burst = 12.0, 4.4, 0.08
    lengths = []
    for t_cmd in (0.3, 0.3333, 0.37):
        d = active()
        run(d, t_cmd, command=(0.0, f, 0.0))
        pieces = run(d, t_cmd + 0.4, command=(0.18, f, 0.0, psi, burst))   # re-sent every 10 ms
        t_on = next(p.t0 for p in pieces if p.amplitude1 > p.amplitude0)
        t_off = next(p.t0 for p in pieces if p.t0 > t_on and p.amplitude1 < p.amplitude0)
        lengths.append(t_off - t_on)
        # 0.18 N at 5 N/s: 36 ms up, held, 36 ms down; then zero while the repeats go on
        assert amplitude_at(pieces, t_on + 0.05) == pytest.approx(0.18)
        assert all(p.amplitude0 == p.amplitude1 == 0.0 for p in pieces if p.t0 >= t_off + 0.037)
        assert d.A == 0.0 and d.state == DriverState.ACTIVE
    assert lengths == pytest.approx([burst] * 3, abs=LIM.tick + 1e-9)


def test_start_phase_out_of_range_is_refused():
    d = active()
    r = d.command(0.1, 45.0, 0.0, 2 * math.pi)
    assert not r.accepted and "start_phase = 6.28319 rad not below 2 pi" in r.reason
    assert not d.command(0.1, 45.0, 0.0, math.nan).accepted
    assert "burst_time = -1 is negative" in d.command(0.1, 45.0, 0.0, -1.0, -1.0).reason and d.refused == 3


def test_frequency_jumps_only_while_amplitude_is_zero():
    d = active()
    pieces = run(d, 0.02, command=(0.1, 70.0, 0.0))
    assert pieces[0].frequency0 == 70.0  # A was 0: no force to keep continuous, f taken at once


def test_watchdog_ramps_to_zero_within_ramp_time_and_faults():
    d = active()
    run(d, 1.0, command=(0.2, 45.0, 0.0))  # last command at t = 0.99
    pieces = run(d, 2.0)
    assert d.state == DriverState.FAULT and "watchdog" in d.fault_reason
    # trips at 0.99 + 0.5 = 1.49 (tick resolution), then zero within fault_ramp_time = 0.1 s
    assert amplitude_at(pieces, 1.489) == 0.2
    assert amplitude_at(pieces, 1.49 + LIM.fault_ramp_time + LIM.tick) == 0.0
    assert all(p.amplitude1 == 0.0 for p in pieces if p.t0 >= 1.6)
    # stays at zero: commands refused until reset_fault + activate
    r = d.command(0.1, 45.0, 0.0)
    assert not r.accepted and "fault" in r.reason
    assert d.transition(Transition.RESET_FAULT).state == DriverState.INACTIVE
    assert d.transition(Transition.ACTIVATE).state == DriverState.ACTIVE
    assert d.command(0.1, 45.0, 0.0).accepted


def test_watchdog_arms_at_the_first_command_after_activation():
    d = active()
    run(d, 5.0)  # nobody commands: amplitude stays zero, no fault
    assert d.state == DriverState.ACTIVE and d.A == 0.0
    run(d, 5.1, command=(0.1, 45.0, 0.0))
    run(d, 5.7)
    assert d.state == DriverState.FAULT


def test_refused_commands_do_not_feed_the_watchdog():
    d = active()
    run(d, 0.1, command=(0.1, 45.0, 0.0))
    run(d, 1.0, command=(math.nan, 45.0, 0.0))
    assert d.state == DriverState.FAULT


def test_boost_above_continuous_limit_lasts_only_the_budget():
    d = active()
    pieces = run(d, 6.0, command=(0.25, 45.0, 0.0))
    t = np.arange(0.0, 6.0, 1e-3)
    A = np.array([amplitude_at(pieces, x) for x in t])
    above = (A > LIM.continuous_amplitude + 1e-12).sum() * 1e-3
    assert above <= LIM.boost_time + 1e-3
    assert above > 0.9 * LIM.boost_time
    assert A.max() == pytest.approx(0.25)
    assert A[-1] == pytest.approx(LIM.continuous_amplitude)
    assert d.status().boost_budget >= 0.0
    # the budget refills at boost_time / (window - boost_time): full again 8 s after it ran out
    run(d, 6.0 + 9.0, command=(0.15, 45.0, 0.0))
    assert d.status().boost_budget == pytest.approx(LIM.boost_time)


def test_rl_coil_amplitude_follows_first_order_lag():
    d = active(RLCoil)
    tau = d.tau  # 20 ms
    big_slew = dict(amplitude_slew=1e6)
    d = RLCoil(CoilLimits(**big_slew), inductance=0.02, resistance=1.0)
    d.transition(Transition.CONFIGURE)
    d.transition(Transition.ACTIVATE)
    pieces = run(d, 0.2, command=(0.1, 45.0, 0.0))
    # step of the setpoint (slew 1e6 N/s: within the first microseconds of the first tick)
    for t in (0.02, 0.04, 0.1):
        assert amplitude_at(pieces, t) == pytest.approx(0.1 * (1 - math.exp(-t / tau)), rel=2e-2)
    assert amplitude_at(pieces, 0.2) <= 0.1


def test_rl_coil_fault_stop_reaches_exact_zero():
    d = active(RLCoil)
    run(d, 0.5, command=(0.2, 45.0, 0.0))
    run(d, 1.5)
    assert d.state == DriverState.FAULT and d.A == 0.0


def test_make_driver_by_name_and_refuses_unknown_settings():
    assert isinstance(make_driver("rl_coil", LIM, {"inductance": 0.01}), RLCoil)
    with pytest.raises(ParameterError, match="coil.driver"):
        make_driver("hardware", LIM)
    with pytest.raises(ParameterError, match=r"coil.rl_coil.inductance = -1.*\[1e-06, 10\] H"):
        make_driver("rl_coil", LIM, {"inductance": -1})


@pytest.mark.parametrize("kw, name", [
    ({"peak_amplitude": 0.1}, "coil.peak_amplitude"),
    ({"frequency_max": 5.0}, "coil.frequency_max"),
    ({"amplitude_slew": -1.0}, "coil.amplitude_slew"),
    ({"watchdog_timeout": math.nan}, "coil.watchdog_timeout"),
    ({"boost_time": 20.0}, "coil.boost_time"),
])
def test_limits_refuse_inconsistent_values_naming_the_parameter(kw, name):
    with pytest.raises(ParameterError, match=name):
        CoilLimits(**kw)


def test_driver_phase_is_the_phase_the_model_integrates():
    """The driver's waveform phase (used for a synchronised start) and the model's phase are
    integrated separately from the same pieces; on the simulator's loop they must agree."""
    from capsule_sim.sim_config import build_config
    from capsule_sim.sim_runner import SimRunner
    r = SimRunner(build_config({"fold": "case3"}))
    d = r.driver
    plan = {5: (0.15, 45.0, 0.0), 100: (0.0, 12.0, 0.0), 150: (0.18, 12.0, 0.0, 2.0), 200: (0.15, 50.0, 0.3)}
    worst, cmd = 0.0, None
    for k in range(300):   # 3 s in 10 ms chunks: slews, a jump at A = 0, a synchronised start
        cmd = plan.get(k, cmd)
        if cmd is not None:   # re-sent every chunk, like a controller
            assert d.command(*cmd).accepted
        r.step()
        diff = (d.phase - r.state.phase + math.pi) % (2 * math.pi) - math.pi
        worst = max(worst, abs(diff))
    assert worst < 1e-9
