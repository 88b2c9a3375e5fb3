"""`./capsule view`: the run in Foxglove.

    ./capsule view --live [--port 8765]        bridge the running suite (scene, plots, topics)
    ./capsule view BAG [--rate 1] [--paused]   a recorded run, with Foxglove's playback control

Open Foxglove (or Lichtblick): Open connection -> Foxglove WebSocket -> ws://127.0.0.1:PORT,
then import the layout config/foxglove/capsule.json. Exit codes: 0 stopped by SIGINT/SIGTERM,
2 bad input (missing or unreadable bag, port in use, bad fold spec).
"""
from __future__ import annotations

from capsule_graph import exits, topics as T
from capsule_graph.args import split as split_ros_args
from capsule_graph.log import NodeLog, summary
from capsule_graph.signals import on_signals

import argparse
import sys
import threading
import time
from pathlib import Path
from capsule_params.cli import Parser

PREFIX = "view"


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="capsule view", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", nargs="?", help="a recorded run (.mcap file or bag directory)")
    p.add_argument("--live", action="store_true", help="bridge the running suite instead of a bag")
    p.add_argument("--port", type=int, default=8765,
                   help="WebSocket port on 127.0.0.1 (default 8765; 0: any free port)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fold", metavar="SPEC",
                   help="fold(s) to draw: preset (case2..case5, paper-fig2), preset@x_b, "
                        "x_b=..,h=..,w=..,E=.., or a YAML file (default: the bag's capsule_parameters "
                        "record, live: the simulator's parameters)")
    g.add_argument("--fold-train", metavar="FILE", help="fold YAML file (`folds: [...]`)")
    p.add_argument("--scene-rate", type=float, default=60.0,
                   help="scene updates per second of wall time (live: and of model time), at most (default 60)")
    p.add_argument("--plot-rate", type=float, default=500.0,
                   help="plot samples per second of model time from the batches (default 500)")
    p.add_argument("--rate", type=float, default=1.0, help="bag: playback speed (default 1)")
    p.add_argument("--paused", action="store_true",
                   help="bag: wait for the app's play button (default: play at the first subscription)")
    p.add_argument("--loop", action="store_true", help="bag: start over at the end")
    p.add_argument("--sim-node", default="/capsule_sim", help="live: the simulator node's name")
    return p


def _fail(msg: str) -> int:
    print(f"{PREFIX}: {msg}", file=sys.stderr, flush=True)
    return exits.BAD_INPUT


def _geometry_from_args(a):
    from .folds import FoldSpecError, load_file, shapes
    from .server import Geometry
    try:
        if a.fold_train:
            return Geometry(load_file(a.fold_train), source=a.fold_train)
        if a.fold:
            return Geometry(shapes([a.fold]), source=f"--fold {a.fold}")
    except FoldSpecError as exc:
        raise SystemExit(_fail(str(exc))) from None
    return None


def _wait_for_signal(stop: threading.Event) -> None:
    # stop.set() off the signal's interruption of the main thread, which may hold the Event's
    # lock (in stop.wait below): see capsule_graph.signals
    on_signals(lambda _signum: stop.set())
    while not stop.wait(0.2):
        pass


def _address(port: int) -> str:
    return f"ws://127.0.0.1:{port}"


def _hint(port: int) -> str:
    return (f"{PREFIX}: open Foxglove (app.foxglove.dev, the desktop app or Lichtblick): Open connection "
            f"-> Foxglove WebSocket -> {_address(port)}; layout: import config/foxglove/capsule.json")


def bag_main(a) -> int:
    from capsule_bag import load
    from capsule_bag.reader import BagError

    from . import folds as fm
    from .server import BagPlayer, Geometry, PortInUse

    path = Path(a.bag)
    if not path.exists():
        return _fail(f"{a.bag}: no such bag (file or directory)")
    try:
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            run = load(path, topics=[T.STATE_BATCH.name, T.CONTROLLER_STATUS.name])
        for w in caught:
            print(f"{PREFIX}: warning: {w.message}", file=sys.stderr)
    except BagError as exc:
        return _fail(f"{a.bag}: {exc}")
    geom = _geometry_from_args(a)
    if geom is None:
        found = fm.from_bag_metadata(run.metadata)
        if found is not None:
            geom = Geometry(found[0], found[1], "the bag's capsule_parameters")
        else:
            geom = Geometry(source="none")
            print(f"{PREFIX}: {a.bag} has no capsule_parameters record of capsule_sim: wall drawn "
                  f"flat (pass --fold NAME or --fold-train FILE to draw the run's folds)", file=sys.stderr)
    try:
        player = BagPlayer(run, geom, port=a.port, scene_rate=a.scene_rate, plot_rate=a.plot_rate,
                           rate=a.rate, paused=a.paused, loop=a.loop)
    except PortInUse as exc:
        return _fail(f"{exc}: another view or bridge runs there; pick another with --port")
    except ValueError as exc:
        return _fail(f"{a.bag}: {exc}")
    print(f"{PREFIX}: {path} ({(player.end_ns - player.start_ns) * 1e-9:.3f} s of model time, "
          f"{len(player.ts)} samples; folds: {', '.join(f.label for f in geom.folds) or 'none'} "
          f"from {geom.source})", flush=True)
    print(_hint(player.port), flush=True)
    print(f"{PREFIX}: READY {_address(player.port)}", flush=True)
    t = threading.Thread(target=player.run, name="view-player", daemon=True)
    t.start()
    stop = threading.Event()
    try:
        _wait_for_signal(stop)
    finally:
        player.stop(t)
    return exits.OK


LOG = NodeLog("capsule_view")   # the live bridge logs through rclpy (console, /rosout)


def live_main(a) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from .server import LiveBridge, PortInUse

    geom = _geometry_from_args(a)
    rclpy.init(args=[sys.argv[0], *a.ros_args], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    bridge = None
    stop = threading.Event()
    try:
        try:
            bridge = LiveBridge(geom, port=a.port, scene_rate=a.scene_rate, plot_rate=a.plot_rate,
                                sim_node=a.sim_node,
                                log=lambda s: LOG.info(s))
        except PortInUse as exc:
            return _fail(f"{exc}: another view or bridge runs there; pick another with --port")
        LOG.bind(bridge.node)
        ex = SingleThreadedExecutor()
        ex.add_node(bridge.node)

        def spin() -> None:
            try:
                last = 0.0
                while not stop.is_set():
                    ex.spin_once(timeout_sec=0.05)
                    now = time.monotonic()
                    if now - last >= 0.2:
                        bridge.subscribe_published()
                        last = now
            except (ExternalShutdownException, rclpy.executors.ShutdownException):
                pass
        th = threading.Thread(target=spin, name="view-spin", daemon=True)
        th.start()
        bridge.start()
        LOG.info(f"live bridge of the suite (ROS_DOMAIN_ID from the environment), "
                 f"scene <= {a.scene_rate:g} Hz, plots {a.plot_rate:g} Hz of model time")
        print(_hint(bridge.port), flush=True)
        print(f"{PREFIX}: READY {_address(bridge.port)}", flush=True)
        _wait_for_signal(stop)
        stop.set()
        th.join(timeout=2)
        n = bridge.ch.counts
        LOG.info(f"stopped; sent {n.get('/view/scene', 0)} scenes, "
                 f"{n.get('/view/state', 0)} plot samples from {bridge.batches} batches")
        summary("capsule_view", exit_code=exits.OK, scenes=n.get("/view/scene", 0), plot_samples=n.get("/view/state", 0))
        return exits.OK
    finally:
        stop.set()
        if bridge is not None:
            bridge.stop()
            bridge.node.destroy_node()
            bridge.param_node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str]) -> int:
    own, ros_args = split_ros_args(argv[1:])
    a = _parser().parse_args(own)
    a.ros_args = ros_args
    if a.live and a.bag:
        return _fail("give either BAG or --live, not both")
    if not a.live and not a.bag:
        return _fail("give a BAG to replay or --live to bridge the running suite (see --help)")
    if not 0 <= a.port <= 65535:
        return _fail(f"--port {a.port}: expected 0..65535")
    for name in ("scene_rate", "plot_rate", "rate"):
        if not getattr(a, name) > 0:
            return _fail(f"--{name.replace('_', '-')} must be > 0")
    if a.scene_rate > 60:
        return _fail("--scene-rate is at most 60 (display rate)")
    try:
        return live_main(a) if a.live else bag_main(a)
    except SystemExit as exc:
        return int(exc.code or 0)


def entry() -> int:
    """The `view` executable (`ros2 run capsule_view view --live --port 8765 --ros-args ...`)."""
    try:
        return main(["view", *sys.argv[1:]])
    except KeyboardInterrupt:
        return exits.OK


if __name__ == "__main__":
    sys.exit(main(["view", *sys.argv[1:]]))
