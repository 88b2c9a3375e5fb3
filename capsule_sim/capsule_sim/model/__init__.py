"""The capsule-fold model of the paper, pure Python (no ROS): parameters, contact, dynamics, analysis."""
