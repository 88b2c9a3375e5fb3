"""The player's options (capsule_bag/play_options.py), no ROS: one dataclass checked once, the
command line built from its limits, and the pure topic filter (which bag topics `./capsule
play` publishes for --topics, --regex, --exclude, --remap and --clock, as rosbag2's player)."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest

from capsule_bag.cli import _play_parser
from capsule_bag.play_options import LIMITS, PlayOptions, parse_remaps, select_topics
from capsule_params import ParameterError

BAG = ["/capsule/state", "/capsule/state_batch", "/capsule/events", "/clock", "/coil/command", "/coil/status",
       "/controller/status"]


@pytest.mark.parametrize("kw, played", [
    ({}, BAG),                                                                  # nothing given: every topic
    ({"topics": ["/coil/command", "/nope"]}, ["/coil/command"]),                # only those (an absent one: none)
    ({"regex": "^/coil/"}, ["/coil/command", "/coil/status"]),
    ({"topics": ["/clock"], "regex": "^/coil/"}, ["/clock", "/coil/command", "/coil/status"]),   # either
    ({"regex": "^/coil/", "exclude": "status"}, ["/coil/command"]),           # exclude wins
    ({"exclude": "^/capsule/"}, ["/clock", "/coil/command", "/coil/status", "/controller/status"]),
])
def test_the_topic_filter_is_rosbag2s(kw, played):
    assert select_topics(BAG, **kw) == (played, [])


def test_with_clock_the_bags_clock_is_not_played_even_remapped_onto_it():
    """--clock: the player is the /clock publisher; the bag's /clock, and a topic remapped onto
    /clock, would be a second one."""
    play, skipped = select_topics(BAG, clock=True)
    assert "/clock" not in play and skipped == ["/clock"]
    play, skipped = select_topics(BAG, topics=["/coil/status", "/clock"], remap={"/coil/status": "/clock",
                                                                                 "/clock": "/bag_clock"},
                                  clock=True)
    assert (play, skipped) == (["/clock"], ["/coil/status"])
    assert select_topics(BAG, topics=["/clock"], clock=False) == (["/clock"], [])


def test_options_are_checked_once_when_made_naming_the_flag():
    assert PlayOptions("b").rate == 1.0 and PlayOptions("b").read_ahead == 1000
    for kw, flag in [({"rate": 0.0}, "--rate"), ({"rate": math.nan}, "--rate"), ({"rate": 1001.0}, "--rate"),
                     ({"read_ahead": 0}, "--read-ahead-queue-size"), ({"start_offset": math.inf}, "--start-offset"),
                     ({"clock_hz": 0.0}, "--clock"), ({"delay": -1.0}, "--delay"), ({"node_timeout": 0.0},
                                                                                   "--node-timeout"),
                     ({"rt_priority": 100}, "--rt-priority"), ({"playback_duration": -0.5}, "--playback-duration")]:
        with pytest.raises(ParameterError) as err:
            PlayOptions("b", **kw)
        assert err.value.name == flag
    with pytest.raises(ValueError, match="topic regex '\\('"):
        PlayOptions("b", exclude="(")
    assert parse_remaps(["/a:=/b", "/c:=/d"]) == {"/a": "/b", "/c": "/d"}
    with pytest.raises(ValueError, match="--remap '/a': expected FROM:=TO"):
        parse_remaps(["/a"])


def test_the_command_line_fills_the_dataclass_with_its_defaults_and_limits():
    """The parser's defaults are the dataclass's; its refusals are the same limits (one table)."""
    a = _play_parser().parse_args(["bag"])
    assert PlayOptions.from_args(a) == PlayOptions("bag")
    a = _play_parser().parse_args(["bag", "--clock", "--rate", "2", "--topics", "/a", "/b", "--remap", "/a:=/x",
                                   "--wait-for-node", "n1", "--wait-for-node", "n2"])
    o = PlayOptions.from_args(a)
    assert (o.clock_hz, o.rate, o.topics, o.remap, o.wait_for_node) == \
        (LIMITS["clock_hz"].default, 2.0, ("/a", "/b"), {"/a": "/x"}, ("n1", "n2"))
    res = subprocess.run([sys.executable, "-c", "from capsule_bag.cli import _play_parser; "
                          "_play_parser().parse_args(['bag', '--rate', '1001'])"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"capsule play: argument -r/--rate: '1001': allowed {LIMITS['rate'].allowed} (see capsule play --help)"]


def test_the_options_import_no_ros():
    res = subprocess.run([sys.executable, "-c", "import sys, capsule_bag.play_options, capsule_bag.cli; "
                          "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'capsule_msgs')))"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"
