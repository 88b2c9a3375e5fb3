# Simulator parameters: every parameter with its default (paper Table 1 for capsule.*).
# ROS parameter YAML: ./capsule sim --params config/sim/default.yaml, or
# python -m capsule_sim.sim_node --ros-args --params-file config/sim/default.yaml
# Ranges are enforced at start-up; a value outside them stops the node with a message
# naming the parameter, the value and the range. Later files override earlier ones.
capsule_sim:
  ros__parameters:
    # --- run
    real_time_factor: 1.0                   # model seconds per wall second in real-time mode; [0.001, 1000]
    fast: false                             # true: as fast as the lossless subscribers allow (no pacing)
    duration: 0.0                           # model time to run, then exit cleanly; 0: until stopped; [0, 1e+07] s
    fast_max_lead: 0.1                      # fast mode: stay within this model time of the newest /coil/command stamp while a client commands on sim time; 0: off; [0, 3600] s
    fast_lead_timeout: 1.0                  # fast mode: stop waiting for a commanding client whose command stamps have not advanced for this wall time; [0, 3600] s
    start_paused: false                     # start paused (use /sim/step or /sim/pause false)
    required_subscribers: 0                 # wait until every lossless topic has this many subscribers; [0, 1000]
    required_topics: ["capsule/state", "capsule/state_batch", "capsule/events"]  # the lossless topics required_subscribers applies to
    subscriber_timeout: 0.0                 # give up waiting for subscribers after this wall time; 0: never; [0, 3600] s
    chunk: 0.01                             # model time integrated per step (one state batch per chunk); [0.0001, 1] s
    sample_period: 0.0001                   # integrator output sample spacing (>= 10 kHz); [1e-06, 0.0001] s
    state_rate: 1000.0                      # per-sample /capsule/state rate in model time; 0: off; [0, 1e+06] Hz
    clock_rate: 100.0                       # /clock rate in model time; [1, 1e+06] Hz
    status_rate: 50.0                       # /coil/status rate in model time; [1, 10000] Hz
    drain_timeout: 10.0                     # at exit, wall time allowed for lossless subscribers to catch up; [0, 3600] s
    x_c0: 0.0                               # initial capsule position; [-100, 100] m
    v_c0: 0.0                               # initial capsule velocity; [-10, 10] m/s
    x_r0: 0.0                               # initial relative displacement x_m - x_c; [-0.05, 0.05] m
    v_r0: 0.0                               # initial relative velocity; [-10, 10] m/s
    rtol: 1.0e-10                           # integrator relative tolerance; [1e-14, 0.001]
    max_step: 0.002                         # integrator maximum step; (0, 1] s
    fold: "none"                            # fold preset: none, case1, case2, case3, case4, case5, paper-fig2, preset@x_b (moved), or a YAML file
    folds: [""]                             # more folds of a train: entries like 'case3@0.05' or 'x_b=0.05,h=1.6e-3,w=1.665e-3,E=25e3'
    coil.driver: "sim"                      # coil driver implementation: sim, rl_coil
    coil.auto_activate: true                # configure and activate the coil driver at start
    # --- capsule (paper Table 1, SI)
    capsule.R: 0.0055                       # capsule radius; (0.0001, 0.05] m
    capsule.L: 0.015                        # capsule cylinder length; [0, 0.2] m
    capsule.c: 0.0156                       # damping of the primary spring; [0, 10] N s/m
    capsule.g1: 0.0016                      # front gap to spring k1; [0, 0.05] m
    capsule.g2: 0.0                         # back gap to spring k2; [0, 0.05] m
    capsule.k: 62.0                         # primary spring stiffness; (0, 1e+06] N/m
    capsule.k1: 27900.0                     # front impact spring stiffness; [0, 1e+08] N/m
    capsule.k2: 53500.0                     # back impact spring stiffness; [0, 1e+08] N/m
    capsule.m_m: 0.0018                     # magnet (inner) mass; (1e-06, 1] kg
    capsule.m_c: 0.00167                    # capsule shell mass; (1e-06, 1] kg
    capsule.E: 10000.0                      # Young's modulus of the intestine substrate; (0, 1e+08] Pa
    capsule.mu: 0.2293                      # Coulomb friction coefficient; [0, 5]
    capsule.H: 0.00069                      # thickness of the intestine wall; (0, 0.05] m
    # --- coil driver
    coil.continuous_amplitude: 0.2          # amplitude allowed indefinitely; [0, 10] N
    coil.peak_amplitude: 0.25               # amplitude allowed while the boost budget lasts; [0, 10] N
    coil.boost_time: 2.0                    # time above the continuous limit a full budget allows; [0, 600] s
    coil.boost_window: 10.0                 # thermal window: an empty budget refills in window - boost_time; [0.001, 3600] s
    coil.frequency_min: 10.0                # lowest frequency the driver applies; [0.001, 2000] Hz
    coil.frequency_max: 80.0                # highest frequency the driver applies; [0.001, 2000] Hz
    coil.amplitude_slew: 5.0                # maximum rate of change of the applied amplitude; [1e-06, 1e+06] N/s
    coil.frequency_slew: 200.0              # maximum rate of change of the applied frequency; [1e-06, 1e+06] Hz/s
    coil.watchdog_timeout: 0.5              # fault when no valid command for this long (0: off); [0, 60] s
    coil.fault_ramp_time: 0.1               # on fault the amplitude reaches zero within this time; [0, 10] s
    coil.tick: 0.001                        # resolution of limits, ramps and watchdog; [1e-05, 0.1] s
    coil.max_ramp_time: 60.0                # longest ramp_time a command may ask for; [0, 3600] s
    coil.inductance: 0.02                   # [rl_coil driver] coil inductance L; [1e-06, 10] H
    coil.resistance: 1.0                    # [rl_coil driver] coil resistance R (tau = L / R); [0.001, 1000] ohm
