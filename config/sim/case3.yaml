# Table 2, Case 3 (h = 1.6 mm, w = 1.665 mm, E = 25 kPa) at x_b = 12.66 mm; other values default.
capsule_sim:
  ros__parameters:
    fold: case3
