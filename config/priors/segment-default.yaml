# Default segment prior of ./capsule trial (keys: capsule_analysis/segment_prior.py). SI units.
# segment: drawn once per segment; fold: drawn for every fold of the train.
name: segment-default
source: >
  From the paper: each fold's height h uniform over Table 2's span 1.6-2.347 mm, half-width w
  over 1.545-1.665 mm, modulus E over 10-25 kPa (Table 2, from the paper's ref. [18]), drawn
  independently (Table 2 pairs the higher fold with the narrower one; independence is an
  assumption); the first fold centred at Table 2's x_b = 12.66 mm +-1 mm; the capsule at rest
  at x_c = 0 with the magnet anywhere in its gap (0 <= x_r <= g1 = 1.6 mm, Table 1).
  Assumptions, not from the paper and not measured anatomy: friction mu and substrate modulus
  uniform x0.8-1.2 about Table 1 (0.2293, 10 kPa; the paper's ref. [36] treats mu as uncertain,
  +-20 % is the suite's robustness convention); fold spacing (centre to centre) uniform 32-48 mm
  (the paper gives none; >= 32 mm keeps each fold's ~24 mm contact window apart, so the capsule
  meets one fold at a time, as the paper's single-fold model assumes); the coil's drive phase
  at the start uniform over a period.
segment:
  mu_factor: {uniform: [0.8, 1.2]}
  substrate_E_factor: {uniform: [0.8, 1.2]}
  x_r0: {uniform: [0.0, 1.6e-3]}
  phase0: {uniform: [0.0, 6.283185307179586]}
  first_x_b: {uniform: [11.66e-3, 13.66e-3]}
fold:
  spacing: {uniform: [0.032, 0.048]}
  h: {uniform: [1.6e-3, 2.347e-3]}
  w: {uniform: [1.545e-3, 1.665e-3]}
  E: {uniform: [10000.0, 25000.0]}
