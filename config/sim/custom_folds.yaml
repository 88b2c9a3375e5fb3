# Custom folds from a fold file (config/sim/folds_custom.yaml): explicit Eq. 15 parameters
# and a geometry, both accepted by capsule_sim.model.presets.fold_from_spec.
capsule_sim:
  ros__parameters:
    fold: config/sim/folds_custom.yaml
