# The same simulator with the first-order RL coil driver instead of the ideal one
# (tau = L / R = 20 ms); the controller and every topic stay the same.
capsule_sim:
  ros__parameters:
    coil.driver: rl_coil
    coil.rl_coil.inductance: 0.02
    coil.rl_coil.resistance: 1.0
