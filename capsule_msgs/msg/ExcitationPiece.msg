# One stretch of the excitation a coil driver applied: F_e = A(t) sin(phase(t)) on [t0, t1],
# A and f linear in t in between, phase' = 2 pi f from phase0 at t0 (the driver's own phase).
# Consecutive pieces tile time. Times are the driver's clock: model time under use_sim_time.
float64 t0          # [s]
float64 t1          # [s]
float64 amplitude0  # A at t0 [N]
float64 amplitude1  # A at t1 [N]
float64 frequency0  # f at t0 [Hz]
float64 frequency1  # f at t1 [Hz]
float64 phase0      # drive phase at t0 [rad], in [0, 2 pi)
