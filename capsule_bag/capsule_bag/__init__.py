"""Recording, replay and offline loading of the suite's runs as rosbag2-layout MCAP bags.

`capsule_bag.load(path)` needs only numpy, mcap and rosbags (no ROS); the recorder and player
(`capsule_bag.recorder`, `capsule_bag.player`) need rclpy. Nothing here imports the model.
"""
from .loader import Run, Topic, load
from .reader import BagError, BagWarning

__all__ = ["load", "Run", "Topic", "BagError", "BagWarning"]
