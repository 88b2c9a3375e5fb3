"""The simulator's settings: one table of parameters (name, default, range, meaning) and the
pure functions that turn a flat {name: value} mapping into a validated `SimConfig` (model,
folds, coil driver, run settings). No ROS here: the node declares the table as ROS parameters
with descriptors and passes their values to `build_config`; unit tests call it directly.

Every refusal is a `capsule_params.ParameterError` naming the parameter, the value and the
allowed range.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from capsule_coil.contract import LIMIT_PARAMETERS, CoilDriverBase, CoilLimits
from capsule_coil.registry import drivers, make_driver, parameter_table, setting_name
from capsule_model import CapsuleParams, FoldFit, Model
from capsule_model.params import CAPSULE_PARAMETERS
from capsule_model.presets import FOLD_NAMES, fold_from_spec, repo_root
from capsule_graph import topics
from capsule_params import ParameterError, Spec, check


EXTERNAL = "external"   # coil.driver: the driver runs as its own node (capsule_coil.node)

# what `required_topics` may name: every topic the simulator publishes (a recorder of the whole
# run needs all of them matched before the first message)
REQUIRABLE_TOPICS = tuple(t.relative for t in (topics.STATE, topics.STATE_BATCH, topics.EVENTS,
                                                 topics.COIL_STATUS, topics.CLOCK))

RUN: dict[str, Spec] = {
    "real_time_factor": Spec(1.0, 1e-3, 1e3, "", "model seconds per wall second in real-time mode", dynamic=True),
    "fast": Spec(False, meaning="true: as fast as the lossless subscribers allow (no pacing)"),
    "duration": Spec(0.0, 0.0, 1e7, "s", "model time to run, then exit cleanly; 0: until stopped"),
    "fast_max_lead": Spec(0.1, 0.0, 3600.0, "s", "fast mode: stay within this model time of the newest "
                          "/coil/command stamp while a client commands on sim time; 0: off"),
    "fast_lead_timeout": Spec(5.0, 0.0, 3600.0, "s", "fast mode: stop waiting for a commanding client "
                              "whose command and /controller/status stamps have not advanced for this wall time"),
    "start_paused": Spec(False, meaning="start paused (use /sim/step or /sim/pause false)"),
    "required_subscribers": Spec(0, 0, 1000, "", "wait until every lossless topic has this many subscribers"),
    "required_topics": Spec([t.relative for t in (topics.STATE, topics.STATE_BATCH, topics.EVENTS)],
                            meaning="the topics required_subscribers applies to (any of capsule/state, "
                                    "capsule/state_batch, capsule/events, coil/status, clock)",
                            choices=REQUIRABLE_TOPICS),
    "subscriber_timeout": Spec(0.0, 0.0, 3600.0, "s", "give up waiting for subscribers after this wall time; 0: never"),
    "wait_for_recorder": Spec("", meaning="recorder node name (e.g. capsule_recorder): publish nothing until it "
                              "is matched on every topic the simulator publishes; empty: do not wait"),
    "chunk": Spec(0.01, 1e-4, 1.0, "s", "model time integrated per step in real-time mode (one state batch "
                  "per chunk; commands take effect at chunk boundaries)"),
    "fast_chunk": Spec(0.05, 1e-4, 1.0, "s", "chunk in fast mode (a lossless subscriber costs ~1 ms per "
                       "message here: 10 ms chunks cap fast mode near 10x)"),
    "sample_period": Spec(1e-4, 1e-6, 1e-4, "s", "integrator output sample spacing (>= 10 kHz)"),
    "state_rate": Spec(1000.0, 0.0, 1e6, "Hz", "per-sample /capsule/state rate in model time; 0: off"),
    "clock_rate": Spec(100.0, 1.0, 1e6, "Hz", "/clock rate in model time"),
    "status_rate": Spec(50.0, 1.0, 1e4, "Hz", "/coil/status rate in model time"),
    "drain_timeout": Spec(10.0, 0.0, 3600.0, "s", "at exit, wall time allowed for lossless subscribers to catch up"),
    "publish_timeout": Spec(1.0, 0.01, 3600.0, "s", "wall time a lossless publish may stay blocked by a "
                            "subscriber that does not acknowledge (dead or stuck); then the simulator stops "
                            "waiting for it, and ends the run as failed if the topic is in required_topics"),
    "exclusive": Spec(True, meaning="refuse to run beside a second publisher of capsule/state, "
                                    "capsule/state_batch or capsule/events on the domain (two runs mixing)"),
    "x_c0": Spec(0.0, -100.0, 100.0, "m", "initial capsule position"),
    "v_c0": Spec(0.0, -10.0, 10.0, "m/s", "initial capsule velocity"),
    "x_r0": Spec(0.0, -0.05, 0.05, "m", "initial relative displacement x_m - x_c"),
    "v_r0": Spec(0.0, -10.0, 10.0, "m/s", "initial relative velocity"),
    "rtol": Spec(1e-10, 1e-14, 1e-3, "", "integrator relative tolerance"),
    "max_step": Spec(2e-3, 0.0, 1.0, "s", "integrator maximum step", lo_open=True),
    "fold": Spec("none", meaning=f"fold preset: {', '.join(FOLD_NAMES)}, preset@x_b (moved), or a YAML file"),
    "fold_stiffness_scale": Spec(1.0, 0.0, 100.0, "", "multiplies the tissue (fold) stiffness of every fold; "
                                 "!= 1 refits the Table-2 presets from the fold geometry (~5-10 s per fold)",
                                 lo_open=True),
    "folds": Spec([""], meaning="more folds of a train: entries like 'case3@0.05' or 'x_b=0.05,h=1.6e-3,w=1.665e-3,E=25e3'"),
    "coil.driver": Spec("sim", meaning=f"coil driver implementation: {', '.join(drivers())}, or external "
                        "(integrate /coil/applied of a driver node in another process)"),
    "coil.auto_activate": Spec(True, meaning="configure and activate the coil driver at start"),
}
CAPSULE: dict[str, Spec] = {f"capsule.{name}": spec for name, spec in CAPSULE_PARAMETERS.items()}
COIL: dict[str, Spec] = parameter_table()   # one table with the driver node's
PARAMETERS: dict[str, Spec] = {**RUN, **CAPSULE, **COIL}


@dataclass(frozen=True)
class SimConfig:
    """Everything the node needs, validated."""

    values: dict[str, Any]
    model: Model
    folds: list[FoldFit]
    limits: CoilLimits
    driver_name: str
    driver_settings: dict[str, float]
    state_every: int   # publish every Nth integrator sample as /capsule/state (0: off)
    clock_every: int

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    @property
    def chunk(self) -> float:
        """The chunk in use: fast_chunk in fast mode, chunk otherwise."""
        return self.values["fast_chunk"] if self.values["fast"] else self.values["chunk"]

    @property
    def external(self) -> bool:
        """coil.driver external: the excitation is what a driver node publishes on /coil/applied."""
        return self.driver_name == EXTERNAL

    def make_driver(self) -> CoilDriverBase:
        """The in-process driver (external: an ideal one that is never commanded, so its output is
        zero; the node integrates the external pieces instead)."""
        return make_driver("sim" if self.external else self.driver_name, self.limits, self.driver_settings)


def check_value(name: str, value: Any) -> Any:
    """value coerced to the parameter's type (int -> float allowed), else ParameterError."""
    spec = PARAMETERS.get(name)
    if spec is None:
        raise ParameterError(name, value, "a parameter of the simulator (unknown name)")
    return check(spec, name, value)


def _multiple(name: str, value: float, base: float, base_name: str) -> int:
    n = round(value / base)
    if n < 1 or abs(n * base - value) > 1e-9 * value:
        raise ParameterError(name, value, f"a whole multiple of {base_name} = {base:g} s")
    return n


def _every(name: str, rate: float, dt: float) -> int:
    if rate == 0.0:
        return 0
    n = round(1.0 / (rate * dt))
    if n < 1 or abs(n * rate * dt - 1.0) > 1e-9:
        raise ParameterError(name, rate, f"a rate whose period is a whole number of sample_period = {dt:g} s "
                                      f"(at most {1.0 / dt:g} Hz)")
    return n


def parse_fold_entry(entry: str, name: str = "folds") -> Any:
    """'case3', 'case3@0.05' (preset moved so its centre is at x_b = 0.05 m), a YAML file, or
    'x_b=0.05,h=1.6e-3,w=1.665e-3,E=25e3' (custom geometry) -> a spec for fold_from_spec."""
    s = entry.strip()
    if "=" in s:
        spec: dict[str, float] = {}
        for part in s.split(","):
            key, sep, val = part.partition("=")
            key = key.strip()
            if not sep or key not in ("x_b", "h", "w", "E"):
                raise ParameterError(name, entry, "key=value pairs of x_b [m], h [m], w [m], E [Pa]")
            try:
                spec[key] = float(val)
            except ValueError:
                raise ParameterError(f"{name}.{key}", val, "a number") from None
        if not {"h", "w", "E"} <= set(spec):
            raise ParameterError(name, entry, "h, w and E (and optionally x_b) of a custom fold")
        return spec
    if "@" in s:
        preset, _, x = s.partition("@")
        try:
            return {"preset": preset.strip(), "x_b": float(x)}
        except ValueError:
            raise ParameterError(name, entry, "preset@x_b with x_b a number [m]") from None
    return s


def load_fold_file(path: str, name: str = "fold") -> list[Any]:
    """A YAML file with `folds: [spec, ...]` (preset names, {preset, x_b}, {x_b, h, w, E} or
    explicit F_b parameters g_b, l_b, m_b, g_l, beta, eta)."""
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = repo_root() / p
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterError(name, path, f"a readable YAML fold file ({exc})") from None
    folds = data.get("folds") if isinstance(data, dict) else None
    if not isinstance(folds, list):
        raise ParameterError(name, path, "a YAML file with a list `folds: [...]`")
    return folds


def build_folds(values: Mapping[str, Any], cp: CapsuleParams) -> list[FoldFit]:
    specs: list[tuple[str, Any]] = []
    for name, entries in (("fold", [values["fold"]]), ("folds", values["folds"])):
        for e in entries:
            if e.endswith((".yaml", ".yml")):
                specs += [(name, s) for s in load_fold_file(e, name)]
            elif e.strip():
                specs.append((name, parse_fold_entry(e, name)))
    out = []
    for name, spec in specs:
        try:
            f = fold_from_spec(spec, cp, stiffness_scale=values["fold_stiffness_scale"])
        except ParameterError as exc:   # a fold file's own names: say which entry they are in
            if not exc.name.startswith(("fold", "folds")):
                raise ParameterError(f"{name}: {exc.name}", exc.value, exc.allowed) from None
            raise
        if f is not None:
            out.append(f)
    return out


def build_config(overrides: Mapping[str, Any] | None = None) -> SimConfig:
    """Validate `overrides` on top of the defaults and build the model, folds and driver."""
    values = {name: spec.default for name, spec in PARAMETERS.items()}
    for name, v in (overrides or {}).items():
        values[name] = check_value(name, v)
    try:
        cp = CapsuleParams(**{n.split(".", 1)[1]: values[n] for n in CAPSULE})
        folds = build_folds(values, cp)
        model = Model.build(cp, folds, rtol=values["rtol"], max_step=values["max_step"])
    except ParameterError as exc:   # CapsuleParams names its fields without the capsule. prefix
        if exc.name in PARAMETERS or exc.name.startswith("fold"):
            raise
        raise ParameterError(f"capsule.{exc.name}", exc.value, exc.allowed) from None
    driver_name = values["coil.driver"]
    if driver_name not in drivers() and driver_name != EXTERNAL:
        raise ParameterError("coil.driver", driver_name, f"one of {', '.join(drivers())}, {EXTERNAL}")
    limits = CoilLimits(**{k: values[f"coil.{k}"] for k in LIMIT_PARAMETERS})
    own = getattr(drivers()[driver_name], "PARAMETERS", {}) if driver_name != EXTERNAL else {}
    settings = {k: values[setting_name(driver_name, k)] for k in own}
    if driver_name != EXTERNAL:
        make_driver(driver_name, limits, settings)  # refuse now rather than at start
    dt = values["sample_period"]
    for name in ("chunk", "fast_chunk"):
        _multiple(name, values[name], dt, "sample_period")
        _multiple(name, values[name], limits.tick, "coil.tick")
    return SimConfig(values=values, model=model, folds=folds, limits=limits, driver_name=driver_name,
                     driver_settings=settings, state_every=_every("state_rate", values["state_rate"], dt),
                     clock_every=_every("clock_rate", values["clock_rate"], dt))


def defaults_yaml() -> str:
    """config/sim/default.yaml: every parameter with its default, meaning and range
    (`python -m capsule_sim.sim_config > config/sim/default.yaml` regenerates it)."""
    import json

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return json.dumps(v)
        if isinstance(v, float):
            r = repr(v)
            return r.replace("e", ".0e") if "e" in r and "." not in r.split("e")[0] else r
        return str(v)

    lines = ["# Simulator parameters: every parameter with its default (paper Table 1 for capsule.*).",
             "# ROS parameter YAML: ./capsule sim --params config/sim/default.yaml, or",
             "# python -m capsule_sim.sim_node --ros-args --params-file config/sim/default.yaml",
             "# Ranges are enforced at start-up; a value outside them stops the node with a message",
             "# naming the parameter, the value and the range. Later files override earlier ones.",
             "# Generated by `python -m capsule_sim.sim_config`.",
             "capsule_sim:", "  ros__parameters:"]
    for title, table in (("run", RUN), ("capsule (paper Table 1, SI)", CAPSULE), ("coil driver", COIL)):
        lines.append(f"    # --- {title}")
        for n, s in table.items():
            rng = f"; {s.allowed}" if s.lo is not None else ""
            lines.append(f"    {n}: {fmt(s.default)}".ljust(44) + f"  # {s.meaning}{rng}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(defaults_yaml(), end="")
