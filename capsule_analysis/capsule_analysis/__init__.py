"""The paper's analyses on the model: bifurcation sweeps, crossing maps, path-following (no ROS)."""
