"""The coil driver conformance suite: proves a driver against the contract (contract.py) by
driving it and reading only what it applied (its `Piece`s) and what it reports (`status()`).

By job: `measures` (pure functions of the applied pieces), `harness` (a driver on a synthetic
clock, the result row), `checks` (the scenarios and their judgement), `loading` (which driver,
with which limits and settings), `cli` (the command), `node` (the same checks against a driver
node over ROS: the only module that imports rclpy).

    ./capsule coil-check --driver NAME [--set KEY=VALUE ...] [--json]
    ./capsule coil-check --driver my_pkg.module:MyCoil        # a class not (yet) registered
    ./capsule coil-check --node [NAMESPACE]                    # a running driver node (node.py)

Each check runs a scenario on a fresh driver instance on a synthetic clock (update() every
`STEP` = 10 ms, as a driver node at 100 Hz; commands re-sent every 0.1 s, well inside the
watchdog), then judges the applied pieces with the driver's own limits. One row per check:
the measured figure, the limit, pass/fail. Exit 0 if every check passes, 1 if any fails, 2 on
bad usage (unknown driver, bad setting).

A driver whose output is measured (serial_coil) declares `amplitude_tolerance` [N] (its
measurement tolerance); amplitude checks allow it, slopes are measured over 10 ms windows
allowing twice it. `response_time` [s] is the lag the driver declares: the response-lag check
holds it to that, and the burst length allows it. A driver with a `port` text setting and no
port given is checked against a simulated amplifier (amplifier_sim.py) started for the run.

The checks (names as printed):
- lifecycle: transitions allowed only from their states; commands refused while not active,
  and nothing applied;
- activation_from_zero: after activate the amplitude starts at 0 and an earlier command is
  forgotten;
- continuous_limit: asked for the peak for 12 s, once the boost budget is spent the amplitude
  stays at the continuous limit (not above, not zero);
- peak_budget: from a full budget the first boost lasts at most `boost_time` (2 s) above the
  continuous limit, and it is delivered (> half of it); the budget
  replayed from the applied pieces (a leaky bucket: spent above, refilled below at
  boost_time / (boost_window - boost_time), capped: a thermal rating, as the contract counts
  it) never below zero; never above the peak. (The most time above in any 10 s window is
  printed too: a bucket that is not drained refills sooner, so it can exceed 2 s slightly);
- band: out-of-band frequencies refused; every applied frequency inside the band;
- slew: max dA/dt and df/dt of the applied excitation within the slew limits;
- refusal: NaN, inf, negative, over-peak, out-of-band values refused, counted, never applied
  (the applied output does not move from where it stood before them: an output that sits off
  the command is an offset, the tracking check's, not a movement);
- watchdog: after the last command, fault at `watchdog_timeout` (to a tick) and A = 0 within
  `fault_ramp_time`, then refusals until reset;
- phase_continuity: pieces tile time, A continuous, f jumps only at A = 0, and each piece's
  phase0 is the phase integrated over the pieces before it (across frequency changes);
- burst_phase / burst_length: a synchronised burst starts within a tick of the asked phase,
  once despite repeats, and lasts as asked (full width at half maximum = burst_time);
- status: status() reports the applied A and f of the last piece at every update;
- response_lag: after a step, the applied amplitude settles (2 % of the step, around the
  value it settles to) within the declared response_time of the rate-limited setpoint;
- tracking: in steady state (held past the slews and 3 response_times) the applied amplitude and
  frequency follow the command, at four points across the envelope, within the driver's
  declared calibration tolerance `coil.calibration_tolerance` (relative; default 1 %, plus the
  measurement tolerance `amplitude_tolerance` on the amplitude). A gain error fails this check
  alone: continuous_limit compares with the driver's own steady output for a command at the
  continuous limit, refusal with where the output stood, response_lag with where it settles.
"""
from __future__ import annotations

from .checks import CHECKS, run_checks, run_with
from .cli import main
from .harness import FAULTS_SEEN, RESEND, STEP, Harness, Row, harness

__all__ = ["CHECKS", "FAULTS_SEEN", "RESEND", "STEP", "Harness", "Row", "harness", "main", "run_checks", "run_with"]
