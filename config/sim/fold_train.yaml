# A train of folds along the intestine: Case 2 at 12.66 mm, Case 3 moved to 40 mm and
# Case 5 moved to 70 mm. A custom fold by geometry is also accepted here, e.g.
# "x_b=0.100,h=2.0e-3,w=1.6e-3,E=18.0e3" (fitted to Eq. 15 at start-up, ~10 s).
capsule_sim:
  ros__parameters:
    fold: case2
    folds: ["case3@0.040", "case5@0.070"]
