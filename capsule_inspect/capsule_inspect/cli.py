"""`./capsule topic|node|param|service|lifecycle ...`: the ros2cli verbs a user reaches for
first, for a pip-installed suite where ros2cli does not exist. Output follows ros2cli's
(`ros2 topic hz` lines, `ros2 param get` labels, YAML documents separated by `---`), so habits
and scripts carry over.

Discovery is the suite's: loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set
otherwise), the domain from ROS_DOMAIN_ID or `--domain-id N`. Each command is a short-lived
hidden node (`_capsule_inspect_<pid>`, not listed by `node list`) that waits for discovery:
lists gather for `--spin-time` (and until the graph stops changing), a named topic, node or
service is waited for up to `--timeout` seconds.

Exit codes: 0 ok (a streaming command stopped by Ctrl-C included); 1 the target refused (a
parameter set or a lifecycle transition that the node rejected); 2 bad input (unknown topic,
node, service or type, malformed YAML, a type that does not match the topic, bad options),
printed as one line on stderr.
"""
from __future__ import annotations

import argparse
import math
import sys

from capsule_graph import exits

from .graph import BadInput, DEFAULT_SPIN_TIME, DEFAULT_TIMEOUT, DEFAULT_TRUNCATE, Refused, Ros, _Parser
from .lifecycle import lifecycle_get, lifecycle_list, lifecycle_nodes, lifecycle_set
from .node import node_info, node_list
from .param import param_describe, param_dump, param_get, param_list, param_set
from .service import service_call, service_list, service_type
from .topic import topic_bw, topic_echo, topic_hz, topic_info, topic_list, topic_pub


# --- argument parsing --------------------------------------------------------------------------

def _positive(kind):
    def conv(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not v > 0 or (isinstance(v, float) and not math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
        return v
    return conv


def _nonneg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return v


def _domain(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= v <= 232:
        raise argparse.ArgumentTypeError(f"{v} is outside 0..232")
    return v


def build_parser(cmd: str) -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    g = common.add_argument_group("discovery")
    g.add_argument("--domain-id", type=_domain, metavar="N",
                   help="ROS domain of the run (default: $ROS_DOMAIN_ID, else 0); a demo prints its domain")
    g.add_argument("--spin-time", type=_nonneg, default=DEFAULT_SPIN_TIME, metavar="S",
                   help=f"lists: gather discovery at least this long (default {DEFAULT_SPIN_TIME:g} s: "
                        "participants on this machine are discovered up to ~3 s after start)")
    g.add_argument("--timeout", type=_positive(float), default=DEFAULT_TIMEOUT, metavar="S",
                   help=f"wait this long for a named topic/node/service or a response (default {DEFAULT_TIMEOUT:g} s)")

    top = _Parser(prog=f"./capsule {cmd}", description=f"ros2 {cmd}, for a suite installed from pip")
    sub = top.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True

    def verb(name: str, func, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, parents=[common], help=help_, description=help_)
        p.set_defaults(func=func)
        return p

    if cmd == "topic":
        p = verb("list", topic_list, "topics on the graph (like ros2 topic list)")
        p.add_argument("-t", "--show-types", action="store_true", help="append each topic's type")
        p.add_argument("-c", "--count-topics", action="store_true", help="print the number of topics at the end")
        p.add_argument("--include-hidden-topics", action="store_true")
        p = verb("info", topic_info, "a topic's type, publishers and subscribers (-v: nodes, QoS)")
        p.add_argument("topic")
        p.add_argument("-v", "--verbose", action="store_true", help="every endpoint with its node and QoS")
        p = verb("hz", topic_hz, "publishing rate, min/max/std of the period (every second)")
        p.add_argument("topic")
        p.add_argument("type", nargs="?", help="message type (default: the topic's)")
        p.add_argument("--window", "-w", type=_positive(int), default=10000, metavar="N",
                       help="periods the statistics are over (default 10000)")
        p.add_argument("--use-sim-time", action="store_true",
                       help="rate in sim time: from header.stamp when the type has one, else from /clock")
        p.add_argument("--duration", type=_positive(float), metavar="S", help="stop after S seconds (default: Ctrl-C)")
        p = verb("bw", topic_bw, "bandwidth used by a topic (every second)")
        p.add_argument("topic")
        p.add_argument("type", nargs="?")
        p.add_argument("--window", "-w", type=_positive(int), default=100, metavar="N",
                       help="messages the statistics are over (default 100)")
        p.add_argument("--duration", type=_positive(float), metavar="S", help="stop after S seconds (default: Ctrl-C)")
        p = verb("echo", topic_echo, "print messages as YAML documents (---), or CSV lines")
        p.add_argument("topic")
        p.add_argument("type", nargs="?", help="message type (default: the topic's; if given, must match)")
        p.add_argument("--once", action="store_true", help="print one message and exit")
        p.add_argument("--field", metavar="A.B", help="print only this field (list items by index: events.0.t)")
        p.add_argument("--csv", action="store_true", help="one comma-separated line of leaf values per message")
        p.add_argument("--full", action="store_true", help="print arrays whole")
        p.add_argument("--truncate-length", "-l", type=_positive(int), default=DEFAULT_TRUNCATE, metavar="N",
                       help=f"arrays longer than N: the first N items, then '...' (default {DEFAULT_TRUNCATE})")
        p = verb("pub", topic_pub, "publish a message given as YAML (1 Hz until Ctrl-C, or --once / -t N)")
        p.add_argument("topic")
        p.add_argument("type", help="message type, pkg/msg/Type or pkg/Type")
        p.add_argument("values", nargs="?", default="{}", help="YAML mapping of field: value ('now'/'auto' stamps)")
        p.add_argument("-r", "--rate", type=_positive(float), default=1.0, metavar="HZ", help="publishing rate (default 1)")
        p.add_argument("-1", "--once", action="store_true", help="publish once and exit")
        p.add_argument("-t", "--times", type=_positive(int), metavar="N", help="publish N times and exit")
        p.add_argument("-w", "--wait-matching-subscriptions", type=int, metavar="N",
                       help="wait for N matched subscriptions before publishing (default 1 with --once/-t, else 0)")
        p.add_argument("-p", "--print", dest="print_nth", type=int, default=1, metavar="N",
                       help="print every N-th published message (0: none)")
        p.add_argument("--keep-alive", type=_nonneg, default=0.1, metavar="S",
                       help="stay on the graph this long after the last message (default 0.1 s)")
        p.add_argument("--take-over", action="store_true",
                       help="a coil driver's command topic that another process commands: take the coil "
                            "over (<ns>/take_over; the driver then refuses the former commander)")
    elif cmd == "node":
        p = verb("list", node_list, "nodes on the graph")
        p.add_argument("-a", "--all", action="store_true", help="also hidden nodes (names starting with _)")
        p.add_argument("-c", "--count-nodes", action="store_true", help="only the number of nodes")
        p = verb("info", node_info, "a node's subscribers, publishers, services and actions")
        p.add_argument("node")
        p.add_argument("--include-hidden", action="store_true")
    elif cmd == "param":
        p = verb("list", param_list, "a node's parameter names")
        p.add_argument("node")
        p.add_argument("--filter", metavar="REGEX", help="only names matching")
        p.add_argument("--param-type", action="store_true", help="print each parameter's type")
        p = verb("get", param_get, "a parameter's value")
        p.add_argument("node")
        p.add_argument("name")
        p.add_argument("--hide-type", action="store_true", help="print the value alone")
        p = verb("set", param_set, "set a parameter (the node enforces its ranges; a refusal exits 1)")
        p.add_argument("node")
        p.add_argument("name")
        p.add_argument("value", help="YAML value: 0.5, true, text, [1, 2]")
        p = verb("dump", param_dump, "every parameter of a node as a params file (YAML)")
        p.add_argument("node")
        p = verb("describe", param_describe, "a parameter's type, description and range")
        p.add_argument("node")
        p.add_argument("name")
    elif cmd == "service":
        p = verb("list", service_list, "services on the graph")
        p.add_argument("-t", "--show-types", action="store_true")
        p.add_argument("-c", "--count-services", action="store_true")
        p.add_argument("--include-hidden-services", action="store_true")
        p = verb("type", service_type, "a service's type")
        p.add_argument("service")
        p = verb("call", service_call, "call a service with a request given as YAML; print the response as YAML")
        p.add_argument("service")
        p.add_argument("type", help="service type, pkg/srv/Type or pkg/Type")
        p.add_argument("values", nargs="?", default="{}", help="YAML mapping of request field: value")
    elif cmd == "lifecycle":
        p = verb("nodes", lifecycle_nodes, "nodes with lifecycle services")
        p = verb("get", lifecycle_get, "a lifecycle node's current state")
        p.add_argument("node")
        p = verb("list", lifecycle_list, "transitions available now (-a: every transition)")
        p.add_argument("node")
        p.add_argument("-a", "--all", action="store_true")
        p = verb("set", lifecycle_set, "trigger a transition by label or id (a refused transition exits 1)")
        p.add_argument("node")
        p.add_argument("transition")
    else:
        raise ValueError(cmd)
    return top


STREAMING = {("topic", "hz"), ("topic", "bw"), ("topic", "echo"), ("topic", "pub")}


def main(argv: list[str]) -> int:
    cmd = argv[0] if argv else "topic"
    prog = f"./capsule {cmd}"
    args = None
    try:
        parser = build_parser(cmd)
        args = parser.parse_args(argv[1:])
        prog = f"{prog} {args.verb}"
        if getattr(args, "once", False) and getattr(args, "times", None):
            raise BadInput("--once and --times exclude each other")
        ros = Ros(args.domain_id, use_sim_time=getattr(args, "use_sim_time", False))
        try:
            return int(args.func(ros, args) or 0)
        finally:
            ros.close()
    except BadInput as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    except Refused as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return exits.FAILED
    except KeyboardInterrupt:
        return exits.OK if args is not None and (cmd, args.verb) in STREAMING else exits.INTERRUPTED
    except BrokenPipeError:  # `topic echo ... | head`
        sys.stderr.close()
        return exits.OK
