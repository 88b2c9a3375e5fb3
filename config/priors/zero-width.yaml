# A prior of zero width: every quantity at its nominal value (Tables 1-2, the capsule at rest at
# x_c = 0, drive phase 0). Its probability map is the deterministic outcome of ./capsule classify.
name: zero-width
source: Tables 1 and 2 of the paper, no spread (the deterministic model).
parameters: {}
