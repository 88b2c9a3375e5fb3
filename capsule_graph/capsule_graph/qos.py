"""The suite's QoS profiles, and the one rule for adapting to what publishers offer.

- LOSSLESS: publishers of recorded topics. A KEEP_LAST writer overwrites samples a slow
  (recording) reader has not acknowledged yet, which lost /coil/status messages in fast mode;
  KEEP_ALL keeps them until every reliable reader has them.
- COMMAND: readers of /coil/command. Every command counts (accepted/refused counters, its seq,
  the watchdog), so none may be overwritten while the driver's owner is busy: a KEEP_LAST 10
  reader drops the oldest of a burst of more than 10 commands not yet taken by its executor (a
  fast-mode simulator's executor thread lags behind its simulation thread under load).
- CONTROL: readers that need the newest messages only (driver status in the controller).
- CLOCK: /clock, the newest time is what a reader needs.
- OBSERVER: the view's and the inspectors' readers: BEST_EFFORT never back-pressures a
  lossless producer (ros2cli's `qos_profile_sensor_data` for hz/bw).
- LIVELINESS: a required part's `~/alive` and its watcher (liveliness.py): MANUAL_BY_TOPIC (the
  part's own assertion thread) with a lease of LIVELINESS_LEASE, the issue-23 bound "a frozen
  part found within about a second".
"""
from __future__ import annotations

from typing import Any, Iterable

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from .topics import Topic

LOSSLESS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
COMMAND = LOSSLESS
CONTROL = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
CLOCK = CONTROL
OBSERVER = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=50)
# [s] a frozen part is "not alive" this long after its last assertion (asserted every 0.1 s: a
# live one may be 0.9 s late; 0.427 s measured loaded, liveliness.py)
LIVELINESS_LEASE = 1.0
LIVELINESS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                        liveliness=LivelinessPolicy.MANUAL_BY_TOPIC,
                        liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE))

PROFILES: dict[str, QoSProfile] = {"lossless": LOSSLESS, "command": COMMAND, "control": CONTROL,
                                   "clock": CLOCK, "observer": OBSERVER}


def of(topic: Topic) -> QoSProfile:
    """The publisher profile of a suite topic (topics.Topic.qos)."""
    return PROFILES[topic.qos]


def _policy(offer: Any, key: str) -> str:
    """'reliable' / 'best_effort' / 'transient_local' / 'volatile' of an offered profile: a
    QoSProfile (from the graph) or a rosbag2 `offered_qos_profiles` dict (from a bag)."""
    v = offer.get(key) if isinstance(offer, dict) else getattr(offer, key)
    return str(getattr(v, "name", v)).lower()


def adapted(offers: Iterable[Any], *, history: str = "keep_all", depth: int = 1000) -> QoSProfile:
    """The profile to pair with what publishers offer (rosbag2's adaptation, also ros2cli
    echo's): RELIABLE unless a publisher is BEST_EFFORT, TRANSIENT_LOCAL only if every one is.
    No offer at all: RELIABLE, VOLATILE. `history`: 'keep_all', 'keep_last' (depth), or
    'keep_all_if_reliable' (a player: lossless where the recording was, else the newest).

    Used by the recorder (subscribing lossless), the player (publishing as recorded) and the
    inspector's echo (KEEP_LAST, never slowing a lossless producer)."""
    offers = list(offers)
    reliable = all(_policy(o, "reliability") != "best_effort" for o in offers)
    latched = bool(offers) and all(_policy(o, "durability") == "transient_local" for o in offers)
    keep_all = history == "keep_all" or (history == "keep_all_if_reliable" and reliable)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def serving(subscriptions: Iterable[Any], *, depth: int = 10) -> QoSProfile:
    """A publisher profile every subscription in the list accepts (`topic pub`): RELIABLE
    (serves best-effort readers too), TRANSIENT_LOCAL if any reader asks for it, KEEP_LAST."""
    latched = any(_policy(s, "durability") == "transient_local" for s in subscriptions)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
