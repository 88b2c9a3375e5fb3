# Friction and the start only (no refit of the fold force: cheap); the tissue at Table 1-2 values.
name: friction-start
source: >
  mu uniform x0.8-1.2 about Table 1's 0.2293 (the paper's ref. [36]: uncertain friction; +-20 %
  the suite's robustness convention); the magnet at rest anywhere in its gap (0 <= x_r <= g1 =
  1.6 mm, Table 1) and the drive phase at the start uniform over a period.
parameters:
  mu_factor: {uniform: [0.8, 1.2]}
  x_r0: {uniform: [0.0, 1.6e-3]}
  phase0: {uniform: [0.0, 6.283185307179586]}
