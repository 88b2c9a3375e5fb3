"""The conformance suite's measures (capsule_coil/conformance/measures.py) on hand-built pieces,
no driver and no ROS: each answer is worked out by hand in the test's docstring or comment."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest

from capsule_coil.conformance import measures as m
from capsule_coil.contract import Piece


def hold(t0, t1, a, f=30.0, phase0=0.0):
    return Piece(t0, t1, a, f, a, f, phase0)


def ramp(t0, t1, a0, a1, f=30.0, phase0=0.0):
    return Piece(t0, t1, a0, f, a1, f, phase0)


def test_value_at_reads_the_line_of_the_piece_that_holds_t():
    ps = [ramp(0.0, 0.1, 0.0, 0.2), hold(0.1, 0.3, 0.2)]
    assert m.value_at(ps, 0.025) == pytest.approx(0.05)       # a quarter up a 0 -> 0.2 N ramp
    assert m.value_at(ps, 0.2) == 0.2
    assert m.value_at(ps, 0.1, "frequency") == 30.0


def test_a_step_settles_when_it_last_leaves_the_two_percent_band():
    """0 -> 0.1 N in four 10 ms pieces (0.06, 0.09, 0.099, 0.1 N): the 2 % band is +-2 mN
    around 0.1 N; the piece ending at 0.03 s still starts 10 mN off, the next one starts 1 mN
    off: settled at 0.03 s."""
    ps = [ramp(0.00, 0.01, 0.0, 0.06), ramp(0.01, 0.02, 0.06, 0.09), ramp(0.02, 0.03, 0.09, 0.099),
          ramp(0.03, 0.04, 0.099, 0.1), hold(0.04, 0.2, 0.1)]
    t_set, final = m.settled_at(ps, 0.0, 0.02 * 0.1)
    assert final == 0.1
    assert t_set == 0.03


def test_a_known_lag_is_measured_after_the_rate_limited_setpoint():
    """A 15 ms dead time, then the 2 N/s slew from 0 to 0.1 N: the rate-limited setpoint
    arrives at 0.1 / 2 = 0.05 s, the output at 0.015 + 0.05 = 0.065 s: lag 15 ms (what
    check_lag holds to the declared response_time)."""
    slew, a = 2.0, 0.1
    ps = [hold(0.0, 0.015, 0.0), ramp(0.015, 0.065, 0.0, a), hold(0.065, 0.5, a)]
    t_set, _ = m.settled_at(ps, 0.0, 0.02 * a)
    assert t_set - a / slew == pytest.approx(0.015, abs=1e-12)


def test_a_gain_error_is_the_tracking_error():
    """A gain of 0.97 on a 0.1 N, 30 Hz command: 3 mN off (3 %), frequency exact, mean 0.097 N."""
    ps = [hold(0.0, 0.1, 0.097), hold(0.1, 0.2, 0.097)]
    e_a, e_f, mean_a = m.tracking_error(ps, 0.1, 30.0)
    assert e_a == pytest.approx(0.003)
    assert e_a / 0.1 == pytest.approx(0.03)
    assert e_f == 0.0
    assert mean_a == pytest.approx(0.097)


def test_max_slope_is_the_ramp_and_ignores_a_frequency_jump_at_zero_amplitude():
    """0 -> 0.2 N in 0.1 s is 2 N/s. The frequency jumps 20 -> 70 Hz while A = 0 (allowed),
    then rises 70 -> 71 Hz over 0.1 s with force on: 10 Hz/s is the steepest change counted."""
    amp = [ramp(0.0, 0.1, 0.0, 0.2), hold(0.1, 0.3, 0.2)]
    assert m.max_slope(amp, "amplitude", 0.01) == pytest.approx(2.0)
    freq = [hold(0.0, 0.1, 0.0, 20.0), hold(0.1, 0.2, 0.0, 70.0), Piece(0.2, 0.3, 0.1, 70.0, 0.1, 71.0)]
    assert m.max_slope(freq, "frequency", 0.01) == pytest.approx(10.0)


def test_the_replayed_boost_budget_reaches_zero_after_boost_time_above():
    """boost_time 2 s in a 10 s window: the budget refills at 2 / (10 - 2) = 0.25 s per s below.
    2 s above the continuous level spend it to 0; 8 s below refill it; 2.5 s above overdraw it
    by 0.5 s."""
    level = 0.2
    exact = [hold(0.0, 2.0, 0.25), hold(2.0, 10.0, 0.2)]
    assert m.budget_low(exact, level, 2.0, 10.0) == pytest.approx(0.0)
    over = [hold(0.0, 2.5, 0.25), hold(2.5, 10.0, 0.2)]
    assert m.budget_low(over, level, 2.0, 10.0) == pytest.approx(-0.5)
    # a ramp from 0.1 to 0.3 N crosses 0.2 N at its middle: half of its 1 s is above
    assert m.time_above([ramp(0.0, 1.0, 0.1, 0.3)], level) == [(0.0, 1.0, pytest.approx(0.5))]


def test_the_most_time_above_in_a_window():
    """1 s above at [0, 1] and at [5, 6]: a 6 s window holds both (2 s), a 4 s one only one (1 s)."""
    ps = [hold(0.0, 1.0, 0.25), hold(1.0, 5.0, 0.1), hold(5.0, 6.0, 0.25), hold(6.0, 8.0, 0.1)]
    assert m.max_window_above(ps, 0.2, 6.0, 0.01) == pytest.approx(2.0, abs=1e-9)
    assert m.max_window_above(ps, 0.2, 4.0, 0.01) == pytest.approx(1.0, abs=1e-9)


def test_the_width_of_a_trapezoid_burst_at_half_its_maximum():
    """0 -> 0.2 N in 20 ms, held 60 ms, down in 20 ms: half of 0.2 N is reached 10 ms into the
    rise and left 10 ms into the fall: FWHM = 0.08 s (to one sample), peak 0.2 N. Rises: the
    burst and a second one from zero; a rise that does not start at zero is none."""
    burst = [hold(0.0, 0.1, 0.0), ramp(0.1, 0.12, 0.0, 0.2), hold(0.12, 0.18, 0.2), ramp(0.18, 0.2, 0.2, 0.0),
             hold(0.2, 0.3, 0.0)]
    dt = 0.0025
    width, peak = m.fwhm(burst, 0.1, dt)
    assert peak == 0.2
    assert width == pytest.approx(0.08, abs=dt)
    two = burst + [ramp(0.3, 0.32, 0.0, 0.1), ramp(0.32, 0.34, 0.1, 0.2)]
    assert m.rises(two, 1e-9) == [0.1, 0.3]


def test_phase_continuity_finds_a_restarted_phase_and_passes_an_integrated_one():
    """12.5 Hz for 0.1 s advances the phase by 2 pi 1.25 = pi/2 (mod 2 pi); 10 -> 20 Hz linearly
    over 0.1 s by 2 pi (10 0.1 + 0.5 10 0.1) = 3 pi -> pi. A next piece starting at those phases
    is continuous; one restarting at 0 jumps pi/2."""
    good = [hold(0.0, 0.1, 0.1, 12.5), hold(0.1, 0.2, 0.1, 12.5, math.pi / 2),
            Piece(0.2, 0.3, 0.1, 12.5, 0.1, 12.5, math.pi)]
    assert m.continuity(good) == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-12)
    restarted = [good[0], hold(0.1, 0.2, 0.1, 12.5, 0.0)]
    assert m.continuity(restarted)[3] == pytest.approx(math.pi / 2)
    chirp = [Piece(0.0, 0.1, 0.1, 10.0, 0.1, 20.0, 0.0)]
    assert m.continuity(chirp, end_phase=math.pi)[3] == pytest.approx(0.0, abs=1e-12)
    assert m.phase_at([hold(0.0, 0.1, 0.1, 12.5)], 0.05) == pytest.approx(1.25 * math.pi)
    # a gap of 5 ms and an amplitude jump of 0.05 N, f jumping 12.5 -> 20 Hz with force on
    broken = [hold(0.0, 0.1, 0.1, 12.5), hold(0.105, 0.2, 0.15, 20.0, math.pi / 2)]
    gap, jump_a, jump_f, _ = m.continuity(broken)
    assert (gap, jump_a, jump_f) == pytest.approx((0.005, 0.05, 7.5))


def test_wrap_phase_is_the_shortest_signed_angle():
    assert m.wrap_phase(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)
    assert m.wrap_phase(-0.25 * math.pi) == pytest.approx(-0.25 * math.pi)


def test_the_in_process_suite_imports_no_ros():
    """`./capsule coil-check --driver` runs without a ROS graph: only the node harness imports rclpy."""
    code = ("import sys, capsule_coil.conformance, capsule_coil.conformance.measures; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'capsule_msgs')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"
