"""The launch files' shared glue: a run's children (plan.py) as launch_ros Node actions, with the
event handlers that keep the supervisor's promises where launch can, and the launch arguments
of demo.launch.py. Imported only by the launch files (it needs launch and launch_ros).

What launch itself cannot do, and how it is done here:
- stop the recorder last: launch's shutdown SIGINTs every process at once, so the recorder runs
  with `--linger` (its first SIGINT only makes it record on while producers publish) and gets a
  second SIGINT once every producer has exited (OnProcessExit);
- a run's failure as the exit status: launch exits 1 only when an action raises, so the closing
  handler raises with the verdict (`Caught exception in launch ...: run FAILED: controller
  (pid N) killed by SIGKILL ...`) after logging it; a run that passed ends with `run OK: ...`.
"""
from __future__ import annotations

import signal
import time

from launch import LaunchContext
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnProcessIO, OnShutdown
from launch.events import Shutdown
from launch.events.process import SignalProcess
from launch.events.process.process_exited import ProcessExited
from launch.logging import get_logger
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from . import plan

LOG = get_logger("capsule_bringup")

# demo.launch.py's arguments: name -> (default, description); `./capsule demo`'s options
DEMO_ARGUMENTS: dict[str, tuple[str, str]] = {
    "fold": ("case3", "fold preset (case2..case5, paper-fig2, preset@x_b)"),
    "fold_train": ("", "fold YAML file (`folds: [...]`, e.g. config/sim/fold_train.yaml); replaces fold"),
    "fast": ("false", "simulator fast mode (model time as fast as the recorder allows)"),
    "duration": ("0", "model time budget [s]; 0: 2.5 + 10 per fold"),
    "external_coil": ("", "coil driver DRIVER as its own lifecycle node (coil.driver external)"),
    "coil_params": ("", "driver node parameters, 'NAME:=VALUE NAME:=VALUE' (with external_coil)"),
    "sim_params": ("", "simulator parameters, 'NAME:=VALUE ...', e.g. 'capsule.mu:=0.25'"),
    "controller_params": ("", "controller parameters, 'NAME:=VALUE ...', e.g. 'fixed_cruise:=true'"),
    "controller_params_file": ("", "controller parameter file"),
    "output": ("", "bag directory (default bags/launch-<time>; relative: to the suite's tree)"),
    "view": ("false", "also start the live Foxglove view (an observer)"),
    "view_port": ("8765", "port of the view"),
    "linger": (f"{plan.LINGER:g}", "recorder: wall seconds it may record on after the shutdown "
               "while producers still publish"),
}


def declare(arguments: dict[str, tuple[str, str]]) -> list[DeclareLaunchArgument]:
    return [DeclareLaunchArgument(k, default_value=d, description=t) for k, (d, t) in arguments.items()]


def _flag(context: LaunchContext, name: str) -> bool:
    text = LaunchConfiguration(name).perform(context).strip().lower()
    if text not in ("true", "false", "1", "0", "yes", "no"):
        raise ValueError(f"{name}:={text}: expected true or false")
    return text in ("true", "1", "yes")


def demo_options(context: LaunchContext) -> plan.DemoOptions:
    """The launch arguments as DemoOptions; ValueError naming the argument that is wrong."""
    def get(name: str) -> str:
        return LaunchConfiguration(name).perform(context).strip()

    def number(name: str, kind=float):
        try:
            return kind(get(name))
        except ValueError:
            raise ValueError(f"{name}:={get(name)}: expected a number") from None

    return plan.DemoOptions(
        fold=get("fold"), fold_train=get("fold_train"), fast=_flag(context, "fast"),
        duration=number("duration"), external_coil=get("external_coil"),
        coil_params=tuple(plan.parse_items(get("coil_params"), "coil_params")),
        sim_params=tuple(plan.parse_items(get("sim_params"), "sim_params")),
        controller_params=tuple(plan.parse_items(get("controller_params"), "controller_params")),
        controller_params_file=get("controller_params_file"), view=_flag(context, "view"),
        view_port=number("view_port", int), linger=number("linger"))


def node_action(c: plan.Child) -> Node:
    if c.module:   # not a ROS executable (the demo's simulated amplifier): no launch argument asks for one
        raise ValueError(f"{c.name}: python -m {c.module} is not a ROS node for launch")
    return Node(package=c.package, executable=c.executable, exec_name=c.name,
                arguments=list(c.arguments), ros_arguments=c.ros_arguments or None,
                output="screen", sigterm_timeout=f"{c.stop_timeout:g}")


def supervised(children: list[plan.Child], finish) -> list:
    """The children as Node actions, in start order, with handlers that keep the run's account
    (plan.RunWatch): a required child's exit shuts the launch down, the recorder's second SIGINT
    goes out once every producer has exited, and `finish(watch)` runs when all have exited."""
    watch = plan.RunWatch(children, t0=time.monotonic())
    actions = {c.name: node_action(c) for c in children}

    def on_shutdown(event, context):
        watch.shutdown(event.reason, event.due_to_sigint)

    def on_exit(event: ProcessExited, context: LaunchContext):
        name = next(n for n, a in actions.items() if a is event.action)
        todo = watch.exited(name, event.pid, event.returncode, time.monotonic(),
                            stopping=context.is_shutdown)
        out = []
        if "shutdown" in todo:
            reason = watch.end or watch.cut
            (LOG.info if watch.end else LOG.error)(f"ending the run: {reason}")
            out.append(EmitEvent(event=Shutdown(reason=reason)))
        if "stop_recorder" in todo:
            rec = next(a for n, a in actions.items() if watch.child(n).role == "recorder")
            out.append(EmitEvent(event=SignalProcess(signal_number=signal.SIGINT,
                                                     process_matcher=lambda a: a is rec)))
        for note in watch.notes:
            LOG.warning(note)
        watch.notes.clear()
        if "finish" in todo:
            finish(watch)
        return out

    def on_stdout(name: str):
        return lambda event: watch.output(name, event.text.decode(errors="replace"))

    handlers = [RegisterEventHandler(OnShutdown(on_shutdown=on_shutdown))]
    handlers += [RegisterEventHandler(OnProcessExit(target_action=a, on_exit=on_exit)) for a in actions.values()]
    # the closing SUMMARY lines (capsule_graph.log.summary), what the run is judged by
    handlers += [RegisterEventHandler(OnProcessIO(target_action=a, on_stdout=on_stdout(n)))
                 for n, a in actions.items()]
    return handlers + list(actions.values())


def say_bag(res: dict, said: str, far_ends: list[float]) -> None:
    """What the run did, from its bag, logged as ./capsule demo says it."""
    if "x_c_final" in res:
        if res["crossed"]:
            LOG.info(f"CROSSED {len(far_ends)} fold(s): last crossed_at {res['crossed_at'][-1]:.3f} s (model), "
                     f"average speed {res['v_avg'] * 1e3:.2f} mm/s, boost used {res['boost_time_used']:.2f} s")
        else:
            LOG.info(f"NOT crossed (x_c reached {res['x_c_final'] * 1e3:.2f} mm; fold ends "
                     f"{far_ends[-1] * 1e3:.2f} mm); average speed {res['v_avg'] * 1e3:.2f} mm/s")
    LOG.info(said)
    LOG.info(f"bag {res['bag']}")


def demo_actions(context: LaunchContext) -> list:
    """OpaqueFunction body of demo.launch.py: check the arguments (a bad one is refused before
    anything starts, in one line), then the run's children under supervision."""
    from capsule_control.node import load_values, parse_args as control_args
    from capsule_control.params import state_topic

    from .runbag import fold_extents, read_bag

    import yaml

    try:
        o = demo_options(context)
        sim_values = {k: yaml.safe_load(v) for k, v in o.sim_params}
        extents = fold_extents(o.fold, o.fold_train or None, sim_values)
        if not extents:
            raise ValueError(f"{o.fold_train or o.fold!r} has no fold; the demo shows a capsule crossing "
                             "folds (fold:=case2..case5, preset@x_b, or fold_train:=FILE)")
        ctl = [*(["--params", o.controller_params_file] if o.controller_params_file else []),
               *(x for k, v in o.controller_params for x in ("-p", f"{k}:={v}"))]
        topic = state_topic(load_values(control_args(ctl)[0]))
    except Exception as exc:  # noqa: BLE001 - refuse before starting anything, in one line
        raise RuntimeError(f"demo.launch.py: refused: {exc}") from None
    far_ends = [fe for _, fe in extents]
    duration = o.duration or plan.default_duration(len(far_ends))
    bag = plan.new_bag_dir(LaunchConfiguration("output").perform(context).strip(), "launch")
    children = plan.demo_children(o, str(bag), duration, topic)
    LOG.info(f"recording to {bag}; {duration:g} s of model time ({'fast' if o.fast else 'real time'}), "
             f"folds end at {', '.join(f'{x * 1e3:.1f} mm' for x in far_ends)}")

    def finish(watch: plan.RunWatch) -> None:
        per_sample = sim_values.get("state_rate", 1.0) != 0
        res, check, said = read_bag(bag, extents, per_sample, bool(o.external_coil))
        say_bag(res, said, far_ends)
        outcome = watch.outcome(check, external_coil=bool(o.external_coil))
        verdict = watch.verdict(outcome)
        if outcome.sent and not any(p.startswith("the bag does not hold") for p in outcome.problems):
            LOG.info("the bag holds every message the run's nodes sent ("
                     + ", ".join(f"{t} {n}" for t, n in outcome.sent.items()) + ")")
        if not outcome.ok:
            LOG.error(verdict)
            raise RuntimeError(verdict)     # launch's exit status 1 (see the module docstring)
        LOG.info(verdict)

    return supervised(children, finish)


def demo_description_entities() -> list:
    return [*declare(DEMO_ARGUMENTS), OpaqueFunction(function=demo_actions)]
