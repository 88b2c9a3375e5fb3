"""capsule_view: the capsule run in Foxglove, live (`./capsule view --live`) or from a bag
(`./capsule view BAG`). `scene` builds the 3D scene as pure functions, `folds` the fold
geometry, `server` the foxglove-sdk WebSocket server, `cli` the subcommand."""
