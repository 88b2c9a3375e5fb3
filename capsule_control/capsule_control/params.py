"""The controller's parameters: one table of names, defaults, ranges and meanings, and the
loader that validates a parameter file before anything starts.

The ROS node declares every entry of `PARAMETERS` with a descriptor carrying its range; the
pure logic (`ControllerConfig`) is built from the same validated values, so the node, the
offline closed loop and the tests share one definition.

Default limits, chosen from the paper's regimes (Sections 3-4) and the simulated driver:
- continuous amplitude 0.20 N: at 35 Hz forward motion below about 0.18 N is stopped by every
  fold, and the fold-stopped forward regimes of Figs. 3-8 lie at or below 0.2 N;
- peak (boost) amplitude 0.25 N, used only while the driver's boost budget lasts: the paper's
  crossing excitations lie at 0.19-0.22 N and above (Figs. 10-12);
- frequency band 10-80 Hz (the driver's) for crossing kicks, but cruise only in 35-55 Hz, the
  regimes of the paper's Figs. 3-8. Below 35 Hz the model has faster robust flat-substrate
  points (0.20 N at 28 Hz: 42 mm/s), but their big strokes run over every Table-2 fold from
  rest: cruising there would make fold crossing moot, and the paper's crossing problem is
  the one at 35-55 Hz, where forward motion is stopped by the folds.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import yaml
from capsule_params import ParameterError, repo_root, split_node_parameters
from capsule_params import Spec as ParamSpec
from capsule_params import check as check_value

NODE_NAME = "capsule_controller"




def Spec(default: Any, lo: float | None, hi: float | None, unit: str, meaning: str) -> ParamSpec:  # noqa: N802
    """A controller parameter: every one may change while the node runs (the set callback checks
    it); text ones may not be empty."""
    return ParamSpec(default, lo, hi, unit, meaning, dynamic=True, nonempty=isinstance(default, str))


# name -> Spec. Times are model time [s] unless said otherwise.
PARAMETERS: dict[str, ParamSpec] = {
    "crossing_map": Spec("config/crossing_map.yaml", None, None, "",
                         "crossing map file (relative to the repo root or absolute)"),
    "probability_map": Spec("none", None, None, "",
                            "crossing_probability.csv of ./capsule sweep crossing-probability --closed-loop: its "
                            "entries replace the map's kicks, tried by the highest lower bound of crossing "
                            "probability first; none: no probability map"),
    "amplitude_limit": Spec(0.20, 0.0, 10.0, "N",
                            "continuous amplitude the controller allows itself (min with the driver's)"),
    "peak_amplitude_limit": Spec(0.25, 0.0, 10.0, "N",
                                 "boost amplitude the controller allows itself (min with the driver's)"),
    "frequency_min": Spec(10.0, 0.1, 2000.0, "Hz", "lowest frequency the controller commands"),
    "frequency_max": Spec(80.0, 0.1, 2000.0, "Hz", "highest frequency the controller commands"),
    "cruise_frequency_min": Spec(35.0, 0.1, 2000.0, "Hz",
                                 "cruise band, low end: the paper's regimes are 35-55 Hz"),
    "cruise_frequency_max": Spec(55.0, 0.1, 2000.0, "Hz", "cruise band, high end"),
    "fixed_cruise": Spec(False, None, None, "",
                         "true: only cruise, never engage (the 'no fold-crossing logic' baseline)"),
    "cruise_phase_sync": Spec(True, None, None, "",
                              "start the map's cruise at the drive phase its scan found best from rest"),
    "cruise_amplitude": Spec(0.0, 0.0, 10.0, "N", "cruise A; 0: best robust flat speed from the map"),
    "cruise_frequency": Spec(0.0, 0.0, 2000.0, "Hz", "cruise f; 0: from the map"),
    "warmup_time": Spec(0.3, 0.0, 60.0, "s", "cruise time before stall detection starts"),
    "stall_window": Spec(0.4, 0.02, 60.0, "s", "window over which progress is measured"),
    "stall_speed": Spec(0.0025, 0.0, 1.0, "m/s",
                        "progress rate below which the capsule is engaged with a fold"),
    "min_progress": Spec(0.002, 0.0, 0.1, "m",
                         "forward advance since cruise began before a stall counts as a fold "
                         "(backward drift from rest is not a fold)"),
    "reverse_distance": Spec(0.004, 0.0, 0.1, "m",
                             "lost over a stall window while cruising: rest at A = 0 for settle_time, "
                             "then cruise again from rest (0: off; never in fixed_cruise)"),
    "near_distance": Spec(0.005, 0.0, 0.1, "m",
                          "a new kick only within this distance behind the fold (stall point)"),
    "clear_distance": Spec(0.03, 0.0005, 0.2, "m",
                           "advance past the stall point that means the fold is crossed: the whole "
                           "capsule past the obstacle, >= L + 2R + 2 w_max (15 + 11 + 3.3 mm)"),
    "kick_phase": Spec(4.9, -1.0, 6.283185307179586, "rad",
                       "drive phase at which a kick starts (the driver synchronises its burst to it) for a "
                       "map entry without its own start_phase (the map's phase scan sets one per entry); "
                       "-1: no synchronisation"),
    "kick_phase_spread": Spec(1.0, 0.0, 6.283185307179586, "rad",
                              "later attempts step through kick_phase +- spread/2 by golden-ratio steps"),
    "kick_tail": Spec(0.05, 0.0, 1.0, "s", "after a kick burst, time for the driver's ramp to zero"),
    "kick_time": Spec(0.08, 0.01, 10.0, "s", "crossing excitation time per attempt"),
    "settle_time": Spec(0.3, 0.0, 10.0, "s", "time at zero amplitude before each kick (plus the phase step)"),
    "reset_timeout": Spec(1.0, 0.05, 60.0, "s", "longest cruise between two attempts"),
    "prep_timeout": Spec(0.3, 0.01, 10.0, "s", "longest wait for the driver to reach A = 0 before a kick"),
    "attempts_per_candidate": Spec(3, 1, 100, "", "failed attempts before the next map entry"),
    "give_up_time": Spec(11.0, 0.1, 600.0, "s", "time engaged with one fold before giving up"),
    "back_off_time": Spec(1.0, 0.0, 60.0, "s", "backward excitation after giving up"),
    "boost_reserve": Spec(0.1, 0.0, 60.0, "s", "boost budget kept unused"),
    "crossed_hold_time": Spec(0.2, 0.0, 10.0, "s", "time the status shows 'crossed' before cruise"),
    "v_avg_window": Spec(1.0, 0.01, 600.0, "s", "window of the reported average velocity"),
    "command_period": Spec(0.02, 0.001, 0.25, "s",
                           "steady re-send period of /coil/command (model time), well inside the "
                           "driver's 0.5 s watchdog"),
    "status_period": Spec(0.05, 0.001, 10.0, "s", "/controller/status period (model time)"),
    "stale_timeout": Spec(0.25, 0.01, 60.0, "s (wall)",
                          "no state for this long: stop commanding and report it"),
    "ramp_time": Spec(0.0, 0.0, 10.0, "s", "ramp_time of each command (0: the driver's slew)"),
    "state_input": Spec("state_batch", None, None, "",
                        "the state stream the logic follows: state_batch (/capsule/state_batch, one message per "
                        "10 ms chunk, sampled at state_rate: a fraction of the CPU) or state (every per-sample "
                        "/capsule/state message)"),
    "state_rate": Spec(1000.0, 1.0, 1e6, "Hz",
                       "with state_input state_batch: the batch samples the logic takes (the same as the "
                       "simulator's state_rate: the logic sees the samples /capsule/state carries)"),
}

STATE_INPUTS = ("state_batch", "state")

# the /capsule/state_batch samples (whole integrator steps) the logic takes: shared by the node
# and capsule_control.replay


def state_stride(rate: float, dt: float) -> int:
    """Every how many integrator samples of spacing dt the logic takes one at `rate` [Hz];
    ValueError unless 1/rate is a whole number of samples (as the simulator's state_rate)."""
    n = round(1.0 / (rate * dt))
    if n < 1 or abs(n * rate * dt - 1.0) > 1e-9:
        raise ValueError(f"state_rate = {rate:g} Hz is not a whole number of the batch's sample period "
                         f"dt = {dt:g} s (at most {1.0 / dt:g} Hz)")
    return n


def state_topic(values: Mapping[str, Any]) -> str:
    """The state topic the controller subscribes to (the simulator waits for it)."""
    return "capsule/state_batch" if values["state_input"] == "state_batch" else "capsule/state"


def check(name: str, value: Any) -> Any:
    """The value converted to the parameter's type, or ParameterError naming name and range."""
    if name not in PARAMETERS:
        raise ParameterError(name, value, f"one of {', '.join(sorted(PARAMETERS))}")
    return check_value(PARAMETERS[name], name, value)


def defaults() -> dict[str, Any]:
    return {n: s.default for n, s in PARAMETERS.items()}


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults overridden by `values`, each checked; cross-checks between parameters."""
    out = defaults()
    for name, value in values.items():
        out[name] = check(name, value)
    if out["frequency_max"] <= out["frequency_min"]:
        raise ParameterError("frequency_max", out["frequency_max"],
                         f"(frequency_min = {out['frequency_min']:g}, 2000] Hz")
    if out["peak_amplitude_limit"] < out["amplitude_limit"]:
        raise ParameterError("peak_amplitude_limit", out["peak_amplitude_limit"],
                         f"[amplitude_limit = {out['amplitude_limit']:g}, 10] N")
    if out["cruise_frequency_max"] <= out["cruise_frequency_min"]:
        raise ParameterError("cruise_frequency_max", out["cruise_frequency_max"],
                         f"(cruise_frequency_min = {out['cruise_frequency_min']:g}, 2000] Hz")
    if out["state_input"] not in STATE_INPUTS:
        raise ParameterError("state_input", out["state_input"], " or ".join(STATE_INPUTS))
    if (out["cruise_amplitude"] > 0) != (out["cruise_frequency"] > 0):
        raise ParameterError("cruise_frequency" if out["cruise_amplitude"] > 0 else "cruise_amplitude", 0.0,
                         "both cruise_amplitude and cruise_frequency set (> 0), or both 0 (from the map)")
    return out


def load_file(path: str | Path) -> dict[str, Any]:
    """Read and validate a parameter file. Accepts the ROS layout
    (`capsule_controller: {ros__parameters: {...}}`, also `/**:`) or a plain mapping; rclpy's own
    node parameters in it (use_sim_time, ...: a `param dump` holds them) are checked and left out
    (read_file has them). Raises ParameterError (bad value) or ValueError (unreadable file)."""
    return validate(split_node_parameters(read_file(path))[0])


def read_file(path: str | Path) -> dict[str, Any]:
    """The parameters of a parameter file (see load_file), not validated. ValueError if the
    file cannot be read or has no section for this node."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read parameter file {p}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"parameter file {p} is not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"parameter file {p}: expected a mapping at the top level")
    for key in (NODE_NAME, f"/{NODE_NAME}", "/**"):
        if isinstance(data.get(key), dict) and "ros__parameters" in data[key]:
            data = data[key]["ros__parameters"] or {}
            break
    else:
        if any(isinstance(v, dict) and "ros__parameters" in v for v in data.values()):
            raise ValueError(f"parameter file {p}: no section for node {NODE_NAME!r} "
                             f"(found {', '.join(map(str, data))})")
    return dict(data)




def resolve(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else repo_root() / p
