"""The suite's topics, written once (docs/ros-graph.md): name, type, QoS, loss counter,
publisher, and what a run needs of each. The recorder, the demo, the view, the player, the
synthetic bags and the tests read this table instead of restating it.

Pure: no rclpy import (capsule_analysis and the bag core read the names without ROS). The QoS
is named here (`qos`: a key of capsule_graph.qos.PROFILES) and built in capsule_graph.qos.

Names are absolute (`/capsule/state`); nodes create their endpoints with `relative` names so
that `__ns` and `-r` remaps of a ROS user apply.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    """One topic of the suite.

    Attributes:
        name: absolute name in the default namespace.
        type: `pkg/msg/Type`.
        qos: the publisher's profile, a key of capsule_graph.qos.PROFILES.
        counter: the message field that counts messages from 0 (the loss check), or None.
        publisher: the node that publishes it in a run.
        required: a recorded run must hold it whole from its first message.
        unique: one publisher per run; a second one is another run on the domain (CONFLICT).
    """

    name: str
    type: str
    qos: str
    counter: str | None
    publisher: str
    required: bool
    unique: bool

    @property
    def relative(self) -> str:
        """The name without its leading slash, as nodes create it (namespaces and remaps apply)."""
        return self.name.lstrip("/")

    @property
    def leaf(self) -> str:
        """The last name component (a driver node creates `status` in its own namespace)."""
        return self.name.rsplit("/", 1)[-1]


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", "clock", None, "capsule_sim", False, False)
STATE = Topic("/capsule/state", "capsule_msgs/msg/CapsuleState", "lossless", "seq", "capsule_sim", True, True)
STATE_BATCH = Topic("/capsule/state_batch", "capsule_msgs/msg/CapsuleStateBatch", "lossless", "batch_seq",
                    "capsule_sim", True, True)
EVENTS = Topic("/capsule/events", "capsule_msgs/msg/HybridEventArray", "lossless", "batch_seq", "capsule_sim", True, True)
# /coil/command is not unique: an operator or a test probe may publish it too; the driver then
# obeys one commander (capsule_coil) and the recorder keeps the evidence
COIL_COMMAND = Topic("/coil/command", "capsule_msgs/msg/ExcitationCommand", "lossless", "seq",
                     "capsule_controller", True, False)
COIL_STATUS = Topic("/coil/status", "capsule_msgs/msg/CoilDriverStatus", "lossless", "seq", "coil driver", True, True)
# the excitation applied, as exact pieces: by the simulator for its in-process coil, by the driver
# node when the driver runs as its own node (coil.driver external)
COIL_APPLIED = Topic("/coil/applied", "capsule_msgs/msg/CoilApplied", "lossless", "seq", "coil driver", True, True)
CONTROLLER_STATUS = Topic("/controller/status", "capsule_msgs/msg/ControllerStatus", "lossless", "seq",
                          "capsule_controller", True, True)

TOPICS: tuple[Topic, ...] = (CLOCK, STATE, STATE_BATCH, EVENTS, COIL_COMMAND, COIL_STATUS, COIL_APPLIED,
                             CONTROLLER_STATUS)
BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}

# "every topic the suite publishes" (`record --suite`): name -> type
SUITE_TOPICS: dict[str, str] = {t.name: t.type for t in TOPICS}
# topics with one publisher in a run (a second is a CONFLICT)
UNIQUE_TOPICS: tuple[str, ...] = tuple(t.name for t in TOPICS if t.unique)
# topics a recorded run must hold whole
REQUIRED_TOPICS: tuple[str, ...] = tuple(t.name for t in TOPICS if t.required)
# topics whose messages carry a sequence number from 0
COUNTED_TOPICS: tuple[str, ...] = tuple(t.name for t in TOPICS if t.counter)


def required_topics(*, per_sample_state: bool = True) -> list[str]:
    """The topics a run's bag must hold whole: the required ones, without /capsule/state when
    the simulator publishes no per-sample state (state_rate 0: the batches hold every sample)."""
    return [t for t in REQUIRED_TOPICS if per_sample_state or t != STATE.name]
