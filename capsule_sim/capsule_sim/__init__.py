"""The capsule model (pure Python, no ROS import), analysis tools built on it, the simulated coil driver and the simulator node."""
