"""`./capsule record | play | info | bag recover`: argument parsing and exit codes.

Exit codes: 0 done; 1 done in part (damaged bag: what was readable was used); 2 nothing done
(bad arguments, missing or non-MCAP file). Messages name the file and what is wrong with it.
ROS is imported only by `record` and `play`.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import fields

from capsule_graph.args import split as split_ros_args
from capsule_params import Spec
from capsule_params.cli import Parser, option

from capsule_graph import exits

from .play_options import LIMITS, MESSAGE_ORDERS, PlayOptions, flag

PLAY_DEFAULTS = {f.name: f.default for f in fields(PlayOptions)}


def _num(flag: str, lo: float | None, hi: float | None = None, unit: str = "s", *, lo_open: bool = False,
         integer: bool = False):
    """The argparse type of a numeric option: finite, in [lo, hi] (lo_open: (lo, hi])."""
    return option(Spec(int(lo or 0) if integer else float(lo or 0.0), lo, hi, unit, lo_open=lo_open), flag)


def _record_parser() -> argparse.ArgumentParser:
    p = Parser(prog="capsule record", description=(
        "Record topics into a rosbag2-layout MCAP bag (bags/NAME/NAME_0.mcap + metadata.yaml)."
        " Prints READY on stdout once subscribed to every requested topic."))
    p.add_argument("topics", nargs="*", metavar="TOPIC[:TYPE]",
                   help="topics to record; with :pkg/msg/Type (implied for the suite's topics) "
                        "the subscription exists before any publisher does (bring-up)")
    p.add_argument("-a", "--all", action="store_true", help="record every topic that appears")
    p.add_argument("--suite", action="store_true",
                   help="record the suite's topics (docs/ros-graph.md), subscribed at once")
    p.add_argument("-e", "--exclude", metavar="REGEX", help="with -a: topics not to record")
    p.add_argument("--include-hidden", action="store_true", help="with -a: also hidden topics")
    p.add_argument("-o", "--output", metavar="bags/NAME", help="bag directory to create")
    p.add_argument("--max-duration", type=_num("--max-duration", 0.0), default=0, metavar="S",
                   help="start a new file every S seconds of recording")
    p.add_argument("--max-size", type=_num("--max-size", 0, unit="bytes", integer=True), default=0, metavar="BYTES",
                   help="start a new file once the current one reaches BYTES")
    p.add_argument("--chunk-size", type=_num("--chunk-size", 1, unit="bytes", integer=True), default=1 << 20,
                   metavar="BYTES",
                   help="uncompressed chunk size (zstd per chunk); default 1 MiB")
    p.add_argument("--flush-interval", type=_num("--flush-interval", 0.0, 3600.0, lo_open=True), default=1.0,
                   metavar="S",
                   help="close the open chunk at least every S seconds: at most that much "
                        "is lost if the recorder is killed (default 1)")
    p.add_argument("--reorder-window", type=_num("--reorder-window", 0.0, 10.0), default=0.05, metavar="S",
                   help="write in log-time order across topics, holding messages this long past "
                        "the take loop's watermark (default 0.05); 0: in arrival order, as rosbag2")
    p.add_argument("--stop-after", type=_num("--stop-after", 0.0, lo_open=True), default=None, metavar="S",
                   help="stop recording after S seconds (default: until SIGINT/SIGTERM)")
    p.add_argument("--linger", type=float, default=0.0, metavar="S",
                   help="on the first SIGINT, record on until no other node publishes a recorded "
                        "topic, at most S s (a second SIGINT or a SIGTERM stops at once): for "
                        "bring-ups that signal every process at once (ros2 launch); default 0: stop")
    p.add_argument("--param-file", action="append", metavar="YAML",
                   help="store this parameter file in the bag (repeatable)")
    p.add_argument("--node-params", action="append", metavar="NODE",
                   help="at the end, store all parameters of this node (repeatable)")
    p.add_argument("--metadata", action="append", metavar="KEY=VALUE",
                   help="extra key in the capsule_run metadata record (repeatable)")
    p.add_argument("--realtime", action="store_true",
                   help="SCHED_FIFO for the recorder (receive stamps stay exact when other "
                        "processes load every core); needs the privilege, else a warning")
    p.add_argument("--rt-priority", type=_num("--rt-priority", 1, 99, unit="", integer=True), default=10,
                   metavar="PRIO")
    p.add_argument("--node-name", default="capsule_recorder")
    return p


def _play_type(name: str):
    """The argparse type of a numeric play option: its limits from play_options.LIMITS."""
    return option(LIMITS[name], flag(name))


def _play_num(name: str) -> dict:
    """type and default of a numeric play option, both from play_options (LIMITS, PlayOptions)."""
    return {"type": _play_type(name), "default": PLAY_DEFAULTS[name]}


def _play_parser() -> argparse.ArgumentParser:
    p = Parser(prog="capsule play", description=(
        "Republish a bag with its recorded timing, streaming (bounded read-ahead). Services on "
        "/capsule_player: pause, resume, toggle_paused, is_paused, get_rate, play_next "
        "(std_srvs/Trigger), set_paused (std_srvs/SetBool), set_rate (capsule_msgs/srv/SetRate), "
        "seek (capsule_msgs/srv/Seek), burst (capsule_msgs/srv/Burst)."))
    p.add_argument("bag", help=".mcap file or bag directory")
    p.add_argument("-r", "--rate", **_play_num("rate"),
                   help="playback rate factor")
    p.add_argument("-l", "--loop", action="store_true", help="play again from the start")
    p.add_argument("--clock", type=_play_type("clock_hz"), nargs="?", const=LIMITS["clock_hz"].default,
                   default=None, metavar="HZ",
                   help="publish /clock with bag time (log time) at HZ (default 40); the bag's own "
                        "/clock is then not played (as rosbag2)")
    p.add_argument("--start-offset", **_play_num("start_offset"), metavar="S",
                   help="start S seconds into the bag (as rosbag2's; with --skip-to-first: after "
                        "the played topics' first message)")
    p.add_argument("--skip-to-first", action="store_true",
                   help="start at the first message of the played topics, skipping the bag's "
                        "leading silence on them (rosbag2 has no such option; `./capsule info` "
                        "shows where each topic's first message lies)")
    p.add_argument("--message-order", choices=MESSAGE_ORDERS, default="received",
                   help="received (default, as rosbag2): in log-time order, when the recorder got "
                        "each message; sent: in the order the messages were published (publish "
                        "time), with their sent timing, as rosbag2's option of the same name "
                        "(Kilted on); what a subscriber of several publishers saw, when the "
                        "recorder got a repaired sample late")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    p.add_argument("--remap", action="append", metavar="FROM:=TO", help="rename a topic")
    p.add_argument("-p", "--start-paused", action="store_true", help="wait for ~/resume")
    p.add_argument("-e", "--regex", metavar="REGEX",
                   help="also play the topics matching REGEX (with --topics: either)")
    p.add_argument("-x", "--exclude", metavar="REGEX", help="do not play topics matching REGEX")
    p.add_argument("--read-ahead-queue-size", **_play_num("read_ahead"), metavar="N",
                   help="messages read ahead of playback (memory bound; default 1000)")
    p.add_argument("-d", "--delay", **_play_num("delay"), metavar="S",
                   help="wait S s (wall) before playing")
    p.add_argument("--playback-duration", **_play_num("playback_duration"), metavar="S",
                   help="play only S s of the bag from the start (offset); 0: all")
    p.add_argument("--playback-until", type=_play_type("playback_until"), default=None, metavar="T",
                   help="stop at log time T [s since the epoch, as recorded], like "
                        "`ros2 bag play --playback-until-sec`")
    p.add_argument("--wait-for-recorder", nargs="?", const="capsule_recorder", default=None,
                   metavar="NODE", help="publish nothing until the recorder node (default "
                   "capsule_recorder) is matched on every played topic")
    p.add_argument("--recorder-timeout", **_play_num("recorder_timeout"),
                   metavar="S")
    p.add_argument("--wait-for-node", action="append", default=[], metavar="NODE",
                   help="publish nothing until node NODE subscribes to every played topic and is "
                        "matched on it (repeatable; --topics to play only what it takes); exit 1 "
                        "if not within --node-timeout")
    p.add_argument("--node-timeout", **_play_num("node_timeout"), metavar="S",
                   help="with --wait-for-node: give up after S s of wall time (default 30)")
    p.add_argument("--wait-for-subscribers", **_play_num("wait_for_subscribers"), metavar="S",
                   help="before playing, wait up to S s for every topic to have a subscriber "
                        "(0: do not wait; default 2); short of a --min-subscribers that was given, "
                        "exit 1, else play anyway")
    p.add_argument("--min-subscribers", action="append", default=[], metavar="N|TOPIC:=N",
                   help="subscribers every played topic (N) or one topic (TOPIC:=N, repeatable) must "
                        "have before playing (default 1 each, not required)")
    p.add_argument("--wait-for-all-acked", **_play_num("wait_for_all_acked"), metavar="TIMEOUT",
                   help="at the end, wait until every reliable subscriber has acknowledged every "
                        "message, up to TIMEOUT ms (0: forever; negative: do not wait, rosbag2's "
                        "default; here 5000); exit 1 if not")
    p.add_argument("--realtime", action="store_true",
                   help="SCHED_FIFO for the player (timing within tens of microseconds when "
                        "other processes load every core); needs the privilege, else a warning")
    p.add_argument("--rt-priority", **_play_num("rt_priority"),
                   metavar="PRIO")
    return p


def _bag_error(cmd: str, e: Exception) -> int:
    print(f"{cmd}: {e}", file=sys.stderr)
    return exits.BAD_INPUT


def info_main(argv: list[str]) -> int:
    p = Parser(prog="capsule info",
                                description="What `ros2 bag info` prints, plus sequence gaps.")
    p.add_argument("bag")
    a = p.parse_args(argv)
    from .info import bag_info, format_info
    from .reader import BagError
    try:
        info = bag_info(a.bag)
    except BagError as e:
        return _bag_error("info", e)
    if info.problems and not sum(info.contents.counts.values()):   # nothing readable: as analyze says
        print(f"info: {a.bag}: no message readable: {info.problems[0]}", file=sys.stderr)
        return exits.BAD_INPUT
    print(format_info(info))
    if info.problems:
        print(f"info: {a.bag} is damaged: {info.problems[0]}", file=sys.stderr)
        return exits.FAILED
    if info.gaps:
        print(f"info: {a.bag}: messages missing (gaps in {', '.join(info.gaps)})",
              file=sys.stderr)
        return exits.FAILED
    if info.late_starts:
        print(f"info: {a.bag}: the recording starts after the first messages of "
              f"{', '.join(info.late_starts)} (counters not from 0: the recorder joined late)",
              file=sys.stderr)
        return exits.FAILED
    return exits.OK


def bag_main(argv: list[str]) -> int:
    p = Parser(prog="capsule bag", description="Bag maintenance.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("recover", help="rewrite a damaged bag, keeping every complete chunk")
    r.add_argument("bag")
    r.add_argument("-o", "--output", help="default: NAME.recovered.mcap / DIR.recovered")
    a = p.parse_args(argv)
    from .reader import BagError
    from .recover import OutputError, recover
    try:
        out, reports = recover(a.bag, a.output)
    except BagError as e:
        return _bag_error("bag recover", e)
    except OutputError as e:          # e.g. the disk is full: the run failed, nothing left
        print(f"bag recover: {e}", file=sys.stderr)
        return exits.FAILED
    for r in reports:
        state = "was complete" if r["source_complete"] and not r["problems"] else \
            "was damaged: " + "; ".join(r["problems"])
        print(f"bag recover: {r['source']} {state}; {r['messages']} messages recovered")
    print(f"bag recover: wrote {out}")
    return exits.OK


def main(argv: list[str]) -> int:
    """argv[0] is the subcommand name (record, play, info, bag). record and play are
    nodes: their own options, then the standard `--ros-args ...` (remaps, -p, --log-level)."""
    name, rest = argv[0], argv[1:]
    rest, ros_args = split_ros_args(rest)
    if name == "record":
        a = _record_parser().parse_args(rest)
        a.ros_args = ros_args
        if not a.topics and not a.all and not a.suite:
            print("record: give topics, --suite or -a", file=sys.stderr)
            return exits.BAD_INPUT
        from .recorder import record_main
        return record_main(a)
    if name == "play":
        a = _play_parser().parse_args(rest)
        a.ros_args = ros_args
        from .player import play_main
        return play_main(a)
    if name == "info":
        return info_main(rest)
    if name == "bag":
        return bag_main(rest)
    print(f"capsule_bag: unknown subcommand {name!r}", file=sys.stderr)
    return exits.BAD_INPUT


def record_entry() -> int:
    """The `recorder` executable (`ros2 run capsule_bag recorder -o DIR --suite --ros-args ...`)."""
    return _node_entry("record")


def play_entry() -> int:
    """The `player` executable (`ros2 run capsule_bag player BAG --clock 100 --ros-args ...`)."""
    return _node_entry("play")


def _node_entry(name: str) -> int:
    try:
        return main([name, *sys.argv[1:]])
    except KeyboardInterrupt:   # SIGINT during shutdown: the node has stopped
        return exits.OK


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
