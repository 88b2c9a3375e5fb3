"""A run of the suite as data: the one table of the processes it starts (`demo_children`: name,
package and executable, the node's own options, its `--ros-args -p` parameters, role, the line
that says it is ready, the node whose liveliness shows it alive), `./capsule demo`'s start order
(`demo_start`), and the account of a launched run kept from its children's exits (`RunWatch`,
judged like the demo's by judge.py). `./capsule demo` (demo.py, through the supervisor) and the
launch files (capsule_bringup/launch/, through launching.py) both start `demo_children`; nothing
here imports ROS or launch, so tests/test_bringup_plan.py checks it without either.

The promises are the supervisor's (supervisor.py), in launch's terms: the recorder starts first
and every producer waits for it by name (`wait_for_recorder`, in the nodes); a required child's
exit ends the run; the recorder is stopped last (`--linger`: launch's shutdown signals every
process at once, so its first SIGINT only makes it record on, and a second SIGINT goes to it
once every producer has exited); and the run's failure names the child, how and when.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from capsule_graph.log import parse_summary
from capsule_graph import topics as T
from capsule_params import repo_root

from .judge import BagCheck, Ended, Outcome, judge

RECORDER_NODE = "capsule_recorder"
# Wall time the recorder may record on after launch's shutdown SIGINT while producers still
# publish (assumption: above the simulator's and the driver node's drains, 10 s each by default)
LINGER = 30.0
# launch sends SIGTERM this long after its SIGINT (launch's own default, 5 s, is shorter than
# the drains above: the simulator, the driver node and the controller wait up to 10 s for their
# subscribers' acknowledgements, and a SIGTERM cuts that short)
DRAIN_STOP_TIMEOUT = 15.0
RECORDER_STOP_TIMEOUT = LINGER + 5.0

ROLES = ("recorder", "producer", "observer")
# what a run records: every topic the suite publishes (capsule_graph.topics.SUITE_TOPICS,
# `record --suite`), and the controller's and the simulator's parameters (the configuration
# `./capsule replay-controller` replays with)
RECORD_ARGS = ("--suite", "--node-params", "capsule_controller", "--node-params", "capsule_sim")


@dataclass(frozen=True)
class Child:
    """One process of a run: the one description `./capsule demo` (demo.py, through the
    supervisor) and the launch files (launching.py, as launch_ros Nodes) both start.

    name: how the run names it (the demo's outcome, its error texts, the launch's process name):
        the `./capsule` subcommand that runs the same executable.
    package, executable: the ROS executable (`ros2 run PACKAGE EXECUTABLE`); `module` instead:
        not a ROS node, `python -m MODULE` (the simulated amplifier).
    arguments: the node's own options (before `--ros-args`).
    parameters: `-p NAME:=VALUE` items (VALUE is YAML text, as rcl reads it), in order.
    role: recorder (stopped last), producer (required: its exit ends the run) or observer (may
        die without failing the run).
    ends_run: its exit with code 0 is the run's normal end (the simulator's `duration`).
    stop_timeout: seconds from launch's SIGINT to its SIGTERM.
    ready: a line it prints once it is up (the demo starts the next ones after it).
    done: a line it prints once its part of the run is over (the simulator: its duration
        reached; the controller: stale, it has taken every state).
    node: the node whose liveliness (`~/alive`, capsule_graph.liveliness) shows it is not frozen.
    """

    name: str
    package: str
    executable: str = ""
    arguments: tuple[str, ...] = ()
    parameters: tuple[tuple[str, str], ...] = ()
    role: str = "producer"
    ends_run: bool = False
    stop_timeout: float = 5.0
    ready: str = ""
    done: str = ""
    node: str = ""
    module: str = ""

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"role {self.role!r}: one of {', '.join(ROLES)}")

    @property
    def ros_arguments(self) -> list[str]:
        return [x for k, v in self.parameters for x in ("-p", f"{k}:={v}")]

    def command(self) -> list[str]:
        """What a ROS user types for this child: `ros2 run PKG EXE ... --ros-args -p ...`."""
        if self.module:
            return ["python3", "-m", self.module, *self.arguments]
        ros = ["--ros-args", *self.ros_arguments] if self.parameters else []
        return ["ros2", "run", self.package, self.executable, *self.arguments, *ros]


def default_duration(n_folds: int) -> float:
    """The demo's model-time budget [s]: 2.5 s of cruise to the first fold, 10 s per fold
    (assumption, from the demo: the controller crosses a Table-2 fold well within it)."""
    return 2.5 + 10.0 * max(1, n_folds)


def parse_items(text: str, what: str) -> list[tuple[str, str]]:
    """`NAME:=VALUE NAME2:=VALUE2` (a launch argument; items split at spaces, so a list value is
    written without them: `folds:=[case3@0.04,case2@0.09]`) -> [(NAME, VALUE), ...]; ValueError
    naming the item that is not NAME:=VALUE."""
    out = []
    for item in text.split():
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise ValueError(f"{what}: {item!r} is not NAME:=VALUE")
        out.append((name, value))
    return out


@dataclass(frozen=True)
class DemoOptions:
    """What `./capsule demo` offers, also as launch arguments (demo.launch.py)."""

    fold: str = "case3"
    fold_train: str = ""
    fast: bool = False
    duration: float = 0.0              # 0: default_duration(number of folds)
    external_coil: str = ""            # a driver name: run it as its own lifecycle node
    coil_params: tuple[tuple[str, str], ...] = ()
    sim_params: tuple[tuple[str, str], ...] = ()
    controller_params: tuple[tuple[str, str], ...] = ()
    controller_params_file: str = ""
    view: bool = False
    view_port: int = 8765
    linger: float = LINGER             # 0: no --linger (the demo stops its recorder last itself)
    amplifier_sim: bool = False        # the demo only: serial_coil's far end, a pty


def demo_children(o: DemoOptions, bag: str, duration: float,
                  state_topic: str = T.STATE_BATCH.relative) -> list[Child]:
    """The children of a demo run, `./capsule demo`'s and demo.launch.py's, in the launch's start
    order (`demo_start` gives the demo's); `state_topic` is the one the controller follows (the
    simulator waits until the controller is on it)."""
    linger = ("--linger", f"{o.linger:g}") if o.linger > 0 else ()
    kids = [Child("record", "capsule_bag", "recorder", ("-o", bag, *RECORD_ARGS, *linger),
                  role="recorder", stop_timeout=o.linger + 5.0, ready="READY", node="/" + RECORDER_NODE)]
    if o.view:   # an observer: BEST_EFFORT, never slows the run
        kids.append(Child("view", "capsule_view", "view",
                          ("--live", "--port", str(o.view_port),
                           *(("--fold-train", o.fold_train) if o.fold_train else ("--fold", o.fold))),
                          role="observer", ready="READY"))
    if o.external_coil:   # the simulator waits for the driver node on /coil/applied and /clock
        if o.amplifier_sim:   # the far end of serial_coil's line, up before the driver opens it
            kids.append(Child("amplifier", "capsule_coil", module="capsule_coil.amplifier_sim", ready="PORT "))
        kids.append(Child("coil", "capsule_coil", "coil_node",
                          ("--namespace", "/coil", "--activate", "--wait-for-recorder", RECORDER_NODE),
                          (("driver", o.external_coil), ("use_sim_time", "true"), *o.coil_params),
                          stop_timeout=DRAIN_STOP_TIMEOUT, ready="ready:", node="/coil/driver"))
    sim = [("fold", o.fold_train or o.fold), ("duration", f"{duration:g}"),
           # the recorder (every topic) and the controller on the state stream and the driver
           # status it follows
           ("required_subscribers", "2"), ("required_topics", f"[{state_topic}, coil/status]"),
           ("wait_for_recorder", RECORDER_NODE)]
    if o.fast:
        sim += [("fast", "true"), ("fast_max_lead", "0.01")]
    if o.external_coil:
        sim += [("coil.driver", "external")]
    kids.append(Child("sim", "capsule_sim", "sim_node", (), (*sim, *o.sim_params), ends_run=True,
                      stop_timeout=DRAIN_STOP_TIMEOUT, ready="waiting for the recorder",
                      done="of model time reached"))
    # 120 s for the recorder: the demo starts the controller before it (demo_start)
    ctl_args = ("--wait-for-recorder", RECORDER_NODE, "--recorder-timeout", "120",
                *(("--params", o.controller_params_file) if o.controller_params_file else ()))
    kids.append(Child("control", "capsule_control", "controller_node", ctl_args, o.controller_params,
                      stop_timeout=DRAIN_STOP_TIMEOUT, ready="controller ready", done="phase stale",
                      node="/capsule_controller"))
    return kids


def demo_start(kids: list[Child]) -> list[list[Child]]:
    """`./capsule demo`'s start order: groups started together, each child then waited for
    until it prints its `ready` line, before the next group (launch starts everything at once;
    every producer waits for the recorder by name either way).

    In-process coil: the producers first, the recorder last. Each producer waits for the
    recorder by name before its first message, so their start-up (imports, the kernel's cache,
    the map: 3-4 s for the simulator on 2 cores) passes while nothing can be recorded; started
    after the recorder, the controller's idle statuses were on record 1.5 s before the first
    state (bench/demo_startup.py).

    A driver node: the recorder, the driver node, then simulator and controller: with the
    recorder last the driver node's pieces for 1-2 chunks at the run's start came too late in 3
    of 12 fast demos run 4 at a time (0 of 12 this way; 0 of 8 with the recorder last but without
    --node-params: the recorder fetching the simulator's parameters at the run's first chunks
    stalls the pieces' delivery), 6 of 8 with the driver node started after the recorder. So an
    external-coil bag still begins with the driver's statuses for the simulator's start-up
    (bench/demo_startup.py: 4.8 s). The view, an observer, comes just before the recorder."""
    by = {c.name: c for c in kids}
    producers = [by[n] for n in ("sim", "control") if n in by]
    last = [[by[n]] for n in ("view", "record") if n in by]
    if "coil" not in by:
        return [producers, *last]
    return [*last, *([by[n]] for n in ("amplifier", "coil") if n in by), producers]


def new_bag_dir(output: str, prefix: str) -> Path:
    """The run's bag directory: `output` (relative: to the suite's tree, as ./capsule demo -o),
    or bags/PREFIX-<time>, reserved by mkdir so that two runs started in one second never share one."""
    if output:
        bag = Path(output)
        return bag if bag.is_absolute() else repo_root() / bag
    stem = repo_root() / "bags" / time.strftime(f"{prefix}-%Y%m%d-%H%M%S")
    stem.parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        bag = stem if k == 1 else stem.with_name(f"{stem.name}-{k}")
        try:
            bag.mkdir()
            return bag
        except FileExistsError:
            continue
    raise RuntimeError(f"no free bag directory {stem}-N")


@dataclass
class Exit:
    pid: int | None
    returncode: int
    t: float            # seconds after the run's start
    stopping: bool      # the run was already ending (launch's shutdown under way, or over)


@dataclass
class RunWatch:
    """The account of a launched run, kept from its children's exits in the order launch reports
    them, and judged by judge.judge like the demo's.

    `exited` says what the launch must do next: "shutdown" (a required child ended the run, or
    the simulator ran its duration), "stop_recorder" (every producer has exited: the recorder's
    second SIGINT), "finish" (every child has exited: judge the bag, say the outcome).
    """

    children: list[Child]
    t0: float
    exits: dict[str, Exit] = field(default_factory=dict)
    end: str | None = None          # why the run ended normally
    cut: str | None = None          # the required child whose exit cut the run short
    notes: list[str] = field(default_factory=list)
    interrupted: str | None = None  # what interrupted it (a Ctrl-C)
    summaries: dict[str, dict] = field(default_factory=dict)   # a child's closing SUMMARY line
    _partial: dict[str, str] = field(default_factory=dict)

    def output(self, name: str, text: str) -> None:
        """A piece of a child's stdout (pieces split lines anywhere): keeps its SUMMARY line."""
        lines = (self._partial.pop(name, "") + text).split("\n")
        self._partial[name] = lines.pop()
        for line in lines:
            fields = parse_summary(line)
            if fields is not None:
                self.summaries[name] = fields

    def child(self, name: str) -> Child:
        return next(c for c in self.children if c.name == name)

    def exit_text(self, name: str) -> str:
        e = self.exits[name]
        return Ended(name, returncode=e.returncode, t=e.t, pid=e.pid).text()

    @property
    def over(self) -> bool:
        return self.end is not None or self.cut is not None or self.interrupted is not None

    def shutdown(self, reason: str, due_to_sigint: bool) -> None:
        """Launch's shutdown began (ours, or a Ctrl-C: then the run was interrupted)."""
        if not self.over and due_to_sigint:
            self.interrupted = reason

    def exited(self, name: str, pid: int | None, returncode: int, now: float,
               stopping: bool) -> list[str]:
        c = self.child(name)
        over = self.over
        self.exits[name] = Exit(pid, returncode, now - self.t0, stopping or over)
        actions = []
        if c.role == "observer":
            if returncode != 0 and not stopping:
                self.notes.append(f"observer {self.exit_text(name)}; the run goes on")
        elif not stopping and not over:
            if c.ends_run and returncode == 0:
                self.end = f"{name} ran its duration ({self.exit_text(name)})"
            else:
                self.cut = self.exit_text(name)
            actions.append("shutdown")
        running = [k.name for k in self.children if k.name not in self.exits]
        producers = [k for k in running if self.child(k).role == "producer"]
        if not producers and any(self.child(k).role == "recorder" for k in running) and \
                (stopping or over or "shutdown" in actions):
            actions.append("stop_recorder")
        if not running:
            actions.append("finish")
        return actions

    def outcome(self, bag: BagCheck | None = None, external_coil: bool = False) -> Outcome:
        ends = [Ended(c.name, c.role, e.returncode, e.t, e.pid, asked=e.stopping, ends_run=c.ends_run)
                if (e := self.exits.get(c.name)) else Ended(c.name, c.role, ends_run=c.ends_run)
                for c in self.children]
        return judge(ends, self.summaries, bag, interrupted=self.interrupted, external_coil=external_coil)

    @property
    def failed(self) -> bool:
        return not self.outcome().ok

    def verdict(self, outcome: Outcome | None = None) -> str:
        """The closing line: `run OK: ...` or `run FAILED: <the cause>; <what followed>`."""
        o = self.outcome() if outcome is None else outcome
        return f"run OK: {self.end or 'ended'}" if o.ok else "run FAILED: " + "; ".join(o.problems)
