"""What `./capsule play` (and `ros2 run capsule_bag player`) is asked to do: the player's options
as one dataclass, their limits in one table that the command line's checks are built from too,
and the pure choices made from them (which topics play, how many subscribers each must have).
No ROS: the player (player.py) takes a PlayOptions and does it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Iterable

import capsule_params
from capsule_params import Spec

from .reader import MESSAGE_ORDERS

# The numeric options by PlayOptions field: limits, unit and default (--clock's: the rate of a
# bare --clock; --playback-until has none). The command line's types and defaults are made from
# these (cli._play_parser), and PlayOptions checks them again for whoever builds one in code.
LIMITS: dict[str, Spec] = {
    "rate": Spec(1.0, 0.0, 1000.0, "", lo_open=True),
    "clock_hz": Spec(40.0, 0.0, 1e4, "Hz", lo_open=True),
    "start_offset": Spec(0.0, 0.0, None, "s"),
    "read_ahead": Spec(1000, 1, None, ""),
    "delay": Spec(0.0, 0.0, None, "s"),
    "playback_duration": Spec(0.0, 0.0, None, "s"),
    "playback_until": Spec(0.0, None, None, "s"),
    "recorder_timeout": Spec(30.0, 0.0, None, "s", lo_open=True),
    "node_timeout": Spec(30.0, 0.0, None, "s", lo_open=True),
    "wait_for_subscribers": Spec(2.0, 0.0, None, "s"),
    "wait_for_all_acked": Spec(5000, None, None, "ms"),
    "rt_priority": Spec(10, 1, 99, ""),
}
# the command line's name of each field where it differs (refusals name the flag a user typed)
FLAGS: dict[str, str] = {"clock_hz": "--clock", "read_ahead": "--read-ahead-queue-size"}


def flag(name: str) -> str:
    """The command-line flag of a PlayOptions field."""
    return FLAGS.get(name, "--" + name.replace("_", "-"))


@dataclass(frozen=True)
class PlayOptions:
    """Everything the player is asked to do. Checked once, when made: a ValueError (a
    capsule_params.ParameterError for a number out of its LIMITS) names the option, its value
    and what is allowed."""

    bag: str
    rate: float = LIMITS["rate"].default
    loop: bool = False
    message_order: str = "received"        # reader.MESSAGE_ORDERS: by log time, or by publish time
    clock_hz: float | None = None          # publish /clock at this rate (None: not at all)
    start_offset: float = LIMITS["start_offset"].default
    skip_to_first: bool = False
    topics: tuple[str, ...] | None = None  # None: every topic (unless regex)
    regex: str | None = None
    exclude: str | None = None
    remap: dict[str, str] = field(default_factory=dict)
    start_paused: bool = False
    read_ahead: int = LIMITS["read_ahead"].default
    delay: float = LIMITS["delay"].default
    playback_duration: float = LIMITS["playback_duration"].default   # 0: all
    playback_until: float | None = None    # log time [s since the epoch]
    wait_for_recorder: str | None = None
    recorder_timeout: float = LIMITS["recorder_timeout"].default
    wait_for_node: tuple[str, ...] = ()
    node_timeout: float = LIMITS["node_timeout"].default
    wait_for_subscribers: float = LIMITS["wait_for_subscribers"].default
    min_subscribers: tuple[str, ...] = ()
    wait_for_all_acked: int = LIMITS["wait_for_all_acked"].default   # [ms]; 0 forever, < 0 not at all
    realtime: bool = False
    rt_priority: int = LIMITS["rt_priority"].default
    ros_args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name, spec in LIMITS.items():
            v = getattr(self, name)
            if v is not None:
                capsule_params.check(spec, flag(name), v)
        if self.message_order not in MESSAGE_ORDERS:
            raise ValueError(f"--message-order {self.message_order!r}: expected one of {', '.join(MESSAGE_ORDERS)}")
        for text in (self.regex, self.exclude):
            if text:
                try:
                    re.compile(text)
                except re.error as e:
                    raise ValueError(f"topic regex {e.pattern!r}: {e}") from None

    @classmethod
    def from_args(cls, args: Any) -> "PlayOptions":
        """From the command line's namespace (cli._play_parser; `--remap FROM:=TO` items parsed)."""
        return cls(bag=args.bag, rate=args.rate, loop=args.loop, message_order=args.message_order, clock_hz=args.clock, start_offset=args.start_offset,
                   skip_to_first=args.skip_to_first, topics=None if args.topics is None else tuple(args.topics),
                   regex=args.regex, exclude=args.exclude, remap=parse_remaps(args.remap or []),
                   start_paused=args.start_paused, read_ahead=args.read_ahead_queue_size, delay=args.delay,
                   playback_duration=args.playback_duration, playback_until=args.playback_until,
                   wait_for_recorder=args.wait_for_recorder, recorder_timeout=args.recorder_timeout,
                   wait_for_node=tuple(args.wait_for_node), node_timeout=args.node_timeout,
                   wait_for_subscribers=args.wait_for_subscribers, min_subscribers=tuple(args.min_subscribers),
                   wait_for_all_acked=args.wait_for_all_acked, realtime=args.realtime, rt_priority=args.rt_priority,
                   ros_args=tuple(getattr(args, "ros_args", ())))


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """`FROM:=TO` items as {FROM: TO}; ValueError naming a malformed one."""
    out: dict[str, str] = {}
    for r in items:
        src, sep, dst = r.partition(":=")
        if not sep or not src or not dst:
            raise ValueError(f"--remap {r!r}: expected FROM:=TO")
        out[src] = dst
    return out


def select_topics(names: Iterable[str], topics: Iterable[str] | None = None, regex: str | None = None,
                  exclude: str | None = None, remap: dict[str, str] | None = None,
                  clock: bool = False) -> tuple[list[str], list[str]]:
    """(the bag topics to play, in the given order; those left out because they would be
    published as /clock while the player publishes its own). A topic plays if no `topics` and
    no `regex` are given, or it is one of `topics`, or `regex` finds it; never if `exclude`
    finds it. As rosbag2: with --clock the bag's /clock is not played (a second /clock
    publisher would give subscribers two clocks)."""
    wanted = None if topics is None else set(topics)
    inc = re.compile(regex) if regex else None
    exc = re.compile(exclude) if exclude else None
    remap = remap or {}
    play: list[str] = []
    clocks: list[str] = []
    for name in names:
        chosen = (wanted is None and inc is None) or (wanted is not None and name in wanted) \
            or (inc is not None and inc.search(name) is not None)
        if not chosen or (exc is not None and exc.search(name)):
            continue
        if clock and remap.get(name, name) == "/clock":
            clocks.append(name)
            continue
        play.append(name)
    return play, clocks


def subscriber_counts(items: Iterable[str], topics: list[str]) -> tuple[dict[str, int], bool]:
    """The subscribers each played topic must have before playing, from --min-subscribers items
    (`N`: every topic; `TOPIC:=N`: that one, later items win), and whether any was given (then a
    shortfall fails the run; else 1 each, waited for but not required). ValueError naming a bad
    item or a topic that is not played."""
    items = list(items)
    counts = {t: 1 for t in topics}
    for item in items:
        topic, sep, text = item.rpartition(":=")
        try:
            n = int(text)
        except ValueError:
            n = -1
        if n < 0:
            raise ValueError(f"--min-subscribers {item!r}: expected N or TOPIC:=N with N >= 0")
        if not sep:
            counts = {t: n for t in topics}
        elif topic in counts:
            counts[topic] = n
        else:
            raise ValueError(f"--min-subscribers {item!r}: {topic} is not a played topic "
                             f"(played: {', '.join(topics) or 'none'})")
    return counts, bool(items)
