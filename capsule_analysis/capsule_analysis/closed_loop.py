"""The controller in closed loop with the model and the coil driver, without ROS.

The simulator's own loop body (capsule_sim.sim_runner.SimRunner: the model's `advance` and the
simulated coil driver with its limits, slews, boost budget and watchdog) is stepped one chunk
at a time; the controller sees the 1 kHz samples of each chunk and the driver's status, and its
command reaches the driver at the next chunk boundary, as over ROS at best. The offline
crossing maps and the unit tests use this; the ROS tests check the same behaviour end to end.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from capsule_coil.contract import send
from capsule_control.crossing_map import CrossingMap
from capsule_control.logic import Command, ControllerConfig, CrossingEvent, DriverInfo, FoldCrossingController
from capsule_model.analysis import crossed


@dataclass
class RunResult:
    t: np.ndarray                 # 1 kHz samples
    x_c: np.ndarray
    phase: np.ndarray             # controller phase at each sample
    amplitude: np.ndarray         # applied A
    events: list[CrossingEvent]
    fold_far_ends: list[float]    # true far ends of the folds (the harness knows them)
    boost_time: float
    messages: list[tuple[float, str]] = field(default_factory=list)

    def crossing_times(self) -> list[float | None]:
        """Model time at which x_c first passed each fold's far end (None: never)."""
        return [crossed(self.t, self.x_c, fe) for fe in self.fold_far_ends]

    @property
    def crossed_all(self) -> bool:
        return all(t is not None for t in self.crossing_times())

    @property
    def v_avg(self) -> float:
        return float((self.x_c[-1] - self.x_c[0]) / (self.t[-1] - self.t[0])) if len(self.t) > 1 else 0.0


def sim_config(fold: str | None = "case3", folds: list[str] | None = None,
               overrides: Mapping[str, Any] | None = None):
    from capsule_sim.sim_config import build_config
    ov: dict[str, Any] = {"fold": fold or "none"}
    if folds:
        ov["folds"] = list(folds)
    ov.update(overrides or {})
    return build_config(ov)


def run(cmap: CrossingMap, duration: float, fold: str | None = "case3", folds: list[str] | None = None,
        sim: Mapping[str, Any] | None = None, controller: Mapping[str, Any] | None = None,
        fixed: Command | None = None, until_past: float | None = None, runner=None,
        start_at: float = 0.0, late: float = 0.0, seed: int = 0, ctrl=None, on_chunk=None) -> RunResult:
    """Run `duration` s of model time. `fixed`: no controller, that command re-sent (the
    'controller replaced by its own cruise' check). `until_past`: stop early once x_c is
    this far past the last fold's far end [m]. `runner`: an existing SimRunner to continue.
    `start_at`: hold the controller off (A = 0) until this model time. `late`: probability
    that a command misses the next chunk boundary and takes effect one chunk later (over ROS
    in real time the command races the simulator's next chunk), drawn with `seed`. `ctrl`: a
    controller to run instead of a FoldCrossingController made from `controller` (an object with
    its interface: on_driver_status, on_state, phase, message, events, boost_time_used; the
    trial's strategies). `on_chunk(chunk, ctrl)`: called after every chunk (the trial's metrics
    and bags); a true return value ends the run there."""
    from capsule_sim.sim_runner import SimRunner

    if runner is None:
        runner = SimRunner(sim_config(fold, folds, sim))
    cfg = ControllerConfig.from_mapping(controller)
    if ctrl is None:
        ctrl = FoldCrossingController(cfg, cmap)
    far_ends = sorted(f.far_end for f in runner.config.folds) if hasattr(runner.config, "folds") else []
    drv = runner.driver
    period = cfg.command_period
    t_end = runner.t + duration
    ts, xs, ph, amp, msgs = [], [], [], [], []
    last_cmd: Command | None = None
    t_last_cmd = -math.inf
    stride = max(1, int(round(1e-3 / runner.dt)))
    rng = np.random.default_rng(seed)
    held: Command | None = None   # a late command, applied at the next boundary
    while runner.t < t_end - 1e-12:
        ch = runner.step()
        if held is not None:   # it missed the boundary before this chunk
            send(drv, held)
            held = None
        seg = ch.seg
        ctrl.on_driver_status(DriverInfo.from_status(drv.status()))
        cmd = None
        for i in range(0, len(seg.t), stride):
            t = float(seg.t[i])
            if t < start_at:
                continue
            cmd = fixed if fixed is not None else ctrl.on_state(t, float(seg.x_c[i]), float(seg.v_c[i]))
            ts.append(t)
            xs.append(float(seg.x_c[i]))
            ph.append(int(ctrl.phase))
            amp.append(float(seg.amplitude[i]))
        if cmd is not None and (cmd != last_cmd or runner.t - t_last_cmd >= period - 1e-9):
            if late > 0.0 and rng.random() < late:
                held = cmd
            else:
                send(drv, cmd)
            last_cmd, t_last_cmd = cmd, runner.t
        # no command this chunk: the driver's watchdog decides
        if not msgs or msgs[-1][1] != ctrl.message:
            msgs.append((runner.t, ctrl.message))
        # the stop reads the same 1 kHz samples the result holds (the chunk's end state can be
        # past the line while its last 1 kHz sample is not)
        if until_past is not None and far_ends and xs and xs[-1] > far_ends[-1] + until_past:
            break
        if on_chunk is not None and on_chunk(ch, ctrl):
            break
    return RunResult(np.array(ts), np.array(xs), np.array(ph, dtype=np.int8), np.array(amp),
                     ctrl.events, far_ends, ctrl.boost_time_used, msgs)
