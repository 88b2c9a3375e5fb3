"""The coil driver contract, the drivers and their registry. Imports neither the model, numba
nor scipy, nor rclpy: a lab installs a hardware driver without the physics. The ROS faces
(`capsule_coil.ros`, `capsule_coil.node`) import rclpy when they are imported themselves."""
from .contract import (TWO_PI, CoilDriver, CoilDriverBase, CoilLimits, Command, CommandResult, DriverState,
                       DriverStatus, ParameterError, Piece, Transition, TransitionResult, send)
from .registry import all_driver_parameters, driver_class, drivers, make_driver

__all__ = ["TWO_PI", "CoilDriver", "CoilDriverBase", "CoilLimits", "Command", "CommandResult", "DriverState",
           "DriverStatus", "ParameterError", "Piece", "Transition", "TransitionResult", "all_driver_parameters",
           "driver_class", "drivers", "make_driver", "send"]
