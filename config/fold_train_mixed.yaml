# A fold train for `./capsule demo --fold-train config/fold_train_mixed.yaml`: three Table-2
# folds of mixed cases, 32 mm apart (each fold's contact window is ~24 mm long, so 8 mm of flat
# substrate lie between them). Used by tests/test_control_ros.py and bench/controller_trials.py.
folds:
  - {preset: case2, x_b: 0.01266}
  - {preset: case5, x_b: 0.045}
  - {preset: case3, x_b: 0.077}
