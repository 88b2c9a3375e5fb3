"""A run of the suite as data: which executables it starts (package, executable, the node's own
options, its `--ros-args -p` parameters), each one's role, and the account of the run kept from
their exits (`RunWatch`). The launch files (capsule_bringup/launch/, through launching.py) turn
this into launch actions; nothing here imports ROS or launch, so tests/test_bringup_plan.py
checks it without either.

The promises are the supervisor's (supervisor.py), in launch's terms: the recorder starts first
and every producer waits for it by name (`wait_for_recorder`, in the nodes); a required child's
exit ends the run; the recorder is stopped last (`--linger`: launch's shutdown signals every
process at once, so its first SIGINT only makes it record on, and a second SIGINT goes to it
once every producer has exited); and the run's failure names the child, how and when.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from capsule_graph.log import parse_summary

from .supervisor import describe_exit

RECORDER_NODE = "capsule_recorder"
# Wall time the recorder may record on after launch's shutdown SIGINT while producers still
# publish (assumption: above the simulator's and the driver node's drains, 10 s each by default)
LINGER = 30.0
# launch sends SIGTERM this long after its SIGINT (launch's own default, 5 s, is shorter than
# the drains above: the simulator and the driver node wait up to 10 s for their subscribers'
# acknowledgements, and a SIGTERM cuts that short)
DRAIN_STOP_TIMEOUT = 15.0
RECORDER_STOP_TIMEOUT = LINGER + 5.0

ROLES = ("recorder", "producer", "observer")
# what a run records: every topic the suite publishes (capsule_graph.topics.SUITE_TOPICS,
# `record --suite`), and the controller's and the simulator's parameters (the configuration
# `./capsule replay-controller` replays with)
RECORD_ARGS = ("--suite", "--node-params", "capsule_controller", "--node-params", "capsule_sim")


@dataclass(frozen=True)
class Child:
    """One process of a run.

    name: the launch process name, and the name the run's account uses.
    arguments: the node's own options (before `--ros-args`).
    parameters: `-p NAME:=VALUE` items (VALUE is YAML text, as rcl reads it), in order.
    role: recorder (stopped last), producer (required: its exit ends the run) or observer (may
        die without failing the run).
    ends_run: its exit with code 0 is the run's normal end (the simulator's `duration`).
    stop_timeout: seconds from launch's SIGINT to its SIGTERM.
    """

    name: str
    package: str
    executable: str
    arguments: tuple[str, ...] = ()
    parameters: tuple[tuple[str, str], ...] = ()
    role: str = "producer"
    ends_run: bool = False
    stop_timeout: float = 5.0

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"role {self.role!r}: one of {', '.join(ROLES)}")

    @property
    def ros_arguments(self) -> list[str]:
        return [x for k, v in self.parameters for x in ("-p", f"{k}:={v}")]

    def command(self) -> list[str]:
        """What a ROS user types for this child: `ros2 run PKG EXE ... --ros-args -p ...`."""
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
    """What `./capsule demo` offers, as launch arguments (demo.launch.py)."""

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
    linger: float = LINGER


def demo_children(o: DemoOptions, bag: str, duration: float,
                  state_topic: str = "capsule/state_batch") -> list[Child]:
    """The children of a demo run, in start order, as `./capsule demo` starts them
    (capsule_bringup/demo.py); `state_topic` is the one the controller follows (the simulator
    waits until the controller is on it)."""
    kids = [Child("recorder", "capsule_bag", "recorder",
                  ("-o", bag, *RECORD_ARGS, "--linger", f"{o.linger:g}"),
                  role="recorder", stop_timeout=o.linger + 5.0)]
    if o.view:   # an observer: BEST_EFFORT, never slows the run
        kids.append(Child("view", "capsule_view", "view",
                          ("--live", "--port", str(o.view_port),
                           *(("--fold-train", o.fold_train) if o.fold_train else ("--fold", o.fold))),
                          role="observer"))
    if o.external_coil:   # the simulator waits for the driver node on /coil/applied and /clock
        kids.append(Child("coil", "capsule_coil", "coil_node",
                          ("--namespace", "/coil", "--activate", "--wait-for-recorder", RECORDER_NODE),
                          (("driver", o.external_coil), ("use_sim_time", "true"), *o.coil_params),
                          stop_timeout=DRAIN_STOP_TIMEOUT))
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
                      stop_timeout=DRAIN_STOP_TIMEOUT))
    ctl_args = ("--wait-for-recorder", RECORDER_NODE,
                *(("--params", o.controller_params_file) if o.controller_params_file else ()))
    kids.append(Child("controller", "capsule_control", "controller_node", ctl_args, o.controller_params))
    return kids


@dataclass
class Exit:
    pid: int | None
    returncode: int
    t: float            # seconds after the run's start
    stopping: bool      # the run was already ending (launch's shutdown under way)


@dataclass
class RunWatch:
    """The account of a run, kept from its children's exits in the order launch reports them.

    `exited` says what the launch must do next: "shutdown" (a required child ended the run, or
    the simulator ran its duration), "stop_recorder" (every producer has exited: the recorder's
    second SIGINT), "finish" (every child has exited: judge the bag, say the outcome).
    """

    children: list[Child]
    t0: float
    exits: dict[str, Exit] = field(default_factory=dict)
    end: str | None = None          # why the run ended normally
    failures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    interrupted: bool = False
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
        pid = f" (pid {e.pid})" if e.pid is not None else ""
        return f"{name}{pid} {describe_exit(e.returncode)} {e.t:.1f} s after the start"

    def shutdown(self, reason: str, due_to_sigint: bool) -> None:
        """Launch's shutdown began (ours, or a Ctrl-C: then the run was interrupted)."""
        if self.end is None and not self.failures and due_to_sigint:
            self.interrupted = True
            self.failures.append(f"interrupted ({reason})")

    def exited(self, name: str, pid: int | None, returncode: int, now: float,
               stopping: bool) -> list[str]:
        c = self.child(name)
        self.exits[name] = Exit(pid, returncode, now - self.t0, stopping)
        actions = []
        ended = self.end is not None or bool(self.failures)
        if c.role == "observer":
            if returncode != 0 and not stopping:
                self.notes.append(f"observer {self.exit_text(name)}; the run goes on")
        elif not stopping and not ended:
            if c.ends_run and returncode == 0:
                self.end = f"{name} ran its duration ({self.exit_text(name)})"
            else:
                self.failures.append(self.exit_text(name))
            actions.append("shutdown")
        elif returncode != 0:
            self.failures.append(f"{self.exit_text(name)} when stopped")
        running = [k.name for k in self.children if k.name not in self.exits]
        producers = [k for k in running if self.child(k).role == "producer"]
        if not producers and any(self.child(k).role == "recorder" for k in running) and \
                (stopping or ended or "shutdown" in actions):
            actions.append("stop_recorder")
        if not running:
            actions.append("finish")
        return actions

    @property
    def failed(self) -> bool:
        return bool(self.failures)

    def verdict(self, bag_problems: list[str] | None = None) -> str:
        """The closing line: `run OK: ...` or `run FAILED: <first failure>; ...`."""
        problems = self.failures + list(bag_problems or [])
        if problems:
            return "run FAILED: " + "; ".join(problems)
        return f"run OK: {self.end or 'ended'}"
