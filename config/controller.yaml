# Fold-crossing controller (capsule_control): every parameter with its default.
# ./capsule control --params config/controller.yaml   (the default file), or ./capsule demo.
# Ranges are enforced before the node starts (capsule_control/params.py); a value outside
# them, or an unknown name, is refused with the parameter's name and allowed range.
capsule_controller:
  ros__parameters:
    crossing_map: config/crossing_map.yaml   # regenerate: ./capsule crossing-map
    probability_map: none         # or out/.../crossing_probability.csv (./capsule sweep crossing-probability --closed-loop): kicks by the highest lower bound
    # Limits the controller allows itself; the driver's own (from /coil/status) narrow them.
    amplitude_limit: 0.20         # continuous A [N]: forward motion below ~0.18 N at 35 Hz is stopped by every fold
    peak_amplitude_limit: 0.25    # boost A [N], only while the driver's boost budget lasts
    frequency_min: 10.0           # [Hz]
    frequency_max: 80.0           # [Hz]
    cruise_frequency_min: 35.0    # cruise band [Hz]: the paper's regimes (35-55 Hz)
    cruise_frequency_max: 55.0
    cruise_amplitude: 0.0         # 0: best robust flat-substrate point of the map
    cruise_frequency: 0.0
    cruise_phase_sync: true       # start that cruise at the drive phase the map's scan found best from rest
    fixed_cruise: false           # true: cruise only (baseline without fold-crossing logic)
    warmup_time: 0.3              # [s] model time
    stall_window: 0.4             # [s]
    stall_speed: 0.0025           # [m/s] progress rate below which a fold is engaged
    min_progress: 0.002           # [m] forward advance since cruise began before a stall counts as a fold
                                  #     (backward drift from rest or a capsule that never moved is no fold)
    reverse_distance: 0.004       # [m] lost over a stall window while cruising (a failed kick can leave the
                                  #     capsule on a backward attractor of the cruise): rest, cruise from rest
    near_distance: 0.005          # [m] kick again only this close behind the fold (stall point)
    # [m] past the stall point: crossed. The capsule's whole body must move past the obstacle:
    # >= L + 2R + 2 w_max = 15 + 11 + 3.3 mm (capsule length, cap radii, fold width); for the
    # Table-2 folds contact runs from g_b ~ 8 mm to the far end ~ 32 mm, so 7 mm was a phantom.
    clear_distance: 0.03
    kick_time: 0.08               # [s] per attempt: a burst the driver starts at the kick phase and ends
    kick_phase: 4.9               # [rad] kick phase for a map entry without its own (the map's phase scan
                                  #   gives each entry one); -1: no synchronisation
    kick_phase_spread: 1.0        # [rad] later attempts step through phase +- spread/2 (golden ratio)
    kick_tail: 0.05               # [s] after a burst, time for the driver's ramp to zero
    settle_time: 0.3              # [s] at zero amplitude before each kick
    reset_timeout: 1.0            # [s]
    prep_timeout: 0.3             # [s]
    attempts_per_candidate: 3
    give_up_time: 11.0            # [s] engaged with one fold, then back off
    back_off_time: 1.0            # [s]
    boost_reserve: 0.1            # [s] of the driver's boost budget left unused
    crossed_hold_time: 0.2        # [s]
    v_avg_window: 1.0             # [s]
    command_period: 0.02          # [s] model time; the driver's watchdog is 0.5 s
    status_period: 0.05           # [s] model time (20 Hz)
    stale_timeout: 0.25           # [s] wall
    ramp_time: 0.0                # [s] 0: the driver's slew limits
    state_input: state_batch      # state_batch: follow /capsule/state_batch (a fraction of a core); state: every /capsule/state
    state_rate: 1000.0            # [Hz] batch samples taken (as the simulator's state_rate)
