# Default prior of ./capsule sweep crossing-probability (keys: capsule_analysis/prior.py).
# Factors multiply the nominal value (Table 1 for the capsule and substrate, Table 2 for the fold
# given by --fold); fold_dx [m] moves the fold; x_c0..v_r0 [m, m/s] the capsule's start; phase0 [rad].
name: default
source: >
  The paper's own ranges, not measured patient statistics. Fold: Table 2 (from the paper's
  ref. [18]) spans h 1.6-2.347 mm and w 1.545-1.665 mm over its cases, i.e. +-19 % and +-3.7 %
  about their means, and fold moduli 10-25 kPa; uniform within h x0.85-1.15, w x0.96-1.04,
  E x0.8-1.2 about the chosen case. Friction and substrate modulus: uniform x0.8-1.2 about
  Table 1 (mu = 0.2293, E = 10 kPa; the paper's ref. [36] treats mu as uncertain, and +-20 % is
  the suite's robustness convention for both). Fold position +-1 mm about x_b = 12.66 mm.
  Start: the capsule at rest at x_c = 0 with the magnet at rest anywhere in its gap
  (0 <= x_r <= g1 = 1.6 mm, Table 1); the drive phase at the start uniform over a period.
parameters:
  mu_factor: {uniform: [0.8, 1.2]}
  substrate_E_factor: {uniform: [0.8, 1.2]}
  fold_E_factor: {uniform: [0.8, 1.2]}
  fold_h_factor: {uniform: [0.85, 1.15]}
  fold_w_factor: {uniform: [0.96, 1.04]}
  fold_dx: {uniform: [-1.0e-3, 1.0e-3]}
  x_r0: {uniform: [0.0, 1.6e-3]}
  phase0: {uniform: [0.0, 6.283185307179586]}
