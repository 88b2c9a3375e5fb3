"""The crossing map as data: what the controller reads (no model import here).

A map file (YAML, written by `./capsule crossing-map`, see mapgen.py) holds
- `flat`: robust flat-substrate speeds over an (A, f) grid: for every grid point the lowest
  and highest V_avg over the friction coefficients and initial states tried (the cruise is
  the point whose lowest speed is best, the back-off the one whose highest speed is most
  negative);
- `crossing`: crossing excitations, each evaluated in closed loop (this controller, the coil
  driver and the model) from the states the capsule is in when it stalls at each fold case:
  success rate, attempts and crossing time per case, at the drive phase (`start_phase`) at
  which the kick starts best: the map scans the phase, since a stalled capsule's response to a
  big kick stroke goes forward or back with it. The controller tries them best first.

A probability map (`crossing_probability.csv` of `./capsule sweep crossing-probability
--closed-loop`, controller parameter `probability_map`) replaces the crossing entries: each
excitation (A, f, kick phase) with its crossing probability under a prior and the Wilson 95 %
interval; the controller then takes the entry with the highest lower bound first.
"""
from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from capsule_params import load_data

# What a map is computed from, as repo-relative paths (directories: every *.py in them): the
# model, the coil driver and the simulator's loop that the closed loop steps, the controller's
# logic and parameter table, the map generator and its grids, the fold presets and the train.
# A change to any of these bytes (a comment too: the hash cannot tell) makes a map stale.
MAP_INPUTS = (
    "capsule_model/capsule_model",
    "capsule_coil/capsule_coil/contract.py",
    "capsule_coil/capsule_coil/drivers/sim.py",
    "capsule_sim/capsule_sim/sim_runner.py",
    "capsule_sim/capsule_sim/sim_config.py",
    "capsule_control/capsule_control/logic.py",
    "capsule_control/capsule_control/params.py",
    "capsule_control/capsule_control/crossing_map.py",
    "capsule_analysis/capsule_analysis/closed_loop.py",
    "capsule_analysis/capsule_analysis/mapgen.py",
    "config/folds.yaml",
    "config/fold_train_mixed.yaml",
)


def inputs_hash(root: str | Path) -> str | None:
    """sha256 over the MAP_INPUTS under `root` (path and bytes of each file, in sorted order);
    None when one is missing (an installed copy without the source tree cannot tell)."""
    root = Path(root)
    files: list[Path] = []
    for rel in MAP_INPUTS:
        p = root / rel
        if p.is_dir():
            files += sorted(p.glob("*.py"))
        elif p.is_file():
            files.append(p)
        else:
            return None
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def staleness(cmap: "CrossingMap", root: str | Path) -> str:
    """"" if the map's recorded inputs hash is today's; else one line saying why it may be stale."""
    recorded = cmap.meta.get("inputs_sha256")
    now = inputs_hash(root)
    if now is None:
        return "crossing map freshness unknown: its inputs (model, controller logic) are not under " + str(root)
    if not recorded:
        return "crossing map carries no inputs hash: it may be stale (regenerate: ./capsule crossing-map)"
    if recorded != now:
        return (f"crossing map is stale: made from inputs {str(recorded)[:12]}, the model/controller/"
                f"parameters are now {now[:12]} (regenerate: ./capsule crossing-map, ~2.5 min on 2 cores)")
    return ""


@dataclass(frozen=True)
class FlatPoint:
    amplitude: float      # [N]
    frequency: float      # [Hz]
    v_min: float          # lowest V_avg over the variants tried [m/s]
    v_max: float          # highest [m/s]


@dataclass(frozen=True)
class CrossingEntry:
    amplitude: float              # kick amplitude A [N]
    frequency: float              # kick frequency f [Hz]
    success: float                # fraction of (case, stall state) runs crossed, worst case
    mean_time: float              # mean crossing time from engagement over successes [s]
    per_case: dict[str, dict[str, Any]] = field(default_factory=dict)
    start_phase: float = -1.0     # drive phase the kick starts at [rad]; < 0: the controller's kick_phase
    first_kick: float = 0.0       # fraction crossed at the first kick, at start_phase
    phase_scan: list[list[float]] = field(default_factory=list)  # [phase, first-kick fraction] rows
    # from a probability map: crossing probability under its prior, Wilson 95 % interval, runs
    probability: float = math.nan
    probability_low: float = math.nan
    probability_high: float = math.nan
    samples: int = 0

    @property
    def key(self) -> tuple[float, float]:
        return (self.amplitude, self.frequency)


@dataclass
class CrossingMap:
    flat: list[FlatPoint]
    crossing: list[CrossingEntry]
    meta: dict[str, Any] = field(default_factory=dict)

    # --- choices ---------------------------------------------------------------------
    def cruise(self, a_max: float, f_min: float, f_max: float) -> FlatPoint | None:
        """Best robust forward speed with A <= a_max and f in the band."""
        ok = [p for p in self.flat if p.amplitude <= a_max + 1e-12 and f_min <= p.frequency <= f_max
              and p.v_min > 0]
        return max(ok, key=lambda p: (p.v_min, -p.amplitude)) if ok else None

    def cruise_start_phase(self, point: FlatPoint) -> float:
        """Drive phase [rad] to start that cruise at, if the map scanned it (else -1)."""
        c = self.meta.get("cruise") or {}
        if c.get("amplitude") == point.amplitude and c.get("frequency") == point.frequency:
            return float(c.get("start_phase", -1.0))
        return -1.0

    def back_off(self, a_max: float, f_min: float, f_max: float) -> FlatPoint | None:
        """Most robust backward motion with A <= a_max and f in the band."""
        ok = [p for p in self.flat if p.amplitude <= a_max + 1e-12 and f_min <= p.frequency <= f_max
              and p.v_max < 0]
        return min(ok, key=lambda p: (p.v_max, p.amplitude)) if ok else None

    def candidates(self, a_max: float, f_min: float, f_max: float) -> list[CrossingEntry]:
        """Crossing entries usable within the limits, best first (success, then time, then
        lower amplitude)."""
        ok = [e for e in self.crossing if e.amplitude <= a_max + 1e-12 and f_min <= e.frequency <= f_max
              and e.success > 0]
        return sorted(ok, key=lambda e: (-lower_bound(e), -e.success, -e.first_kick, e.mean_time, e.amplitude))

    def with_probabilities(self, entries: list[CrossingEntry], source: str = "") -> "CrossingMap":
        """This map (cruise, back-off) with `entries` (load_probability_map) as its crossing entries."""
        return CrossingMap(self.flat, list(entries), {**self.meta, "probability_map": source})

    # --- files -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "meta": self.meta,
            "flat": [[p.amplitude, p.frequency, p.v_min, p.v_max] for p in self.flat],
            "crossing": [{"amplitude": e.amplitude, "frequency": e.frequency, "success": e.success,
                          "mean_time": e.mean_time, "start_phase": e.start_phase, "first_kick": e.first_kick,
                          "phase_scan": e.phase_scan, "per_case": e.per_case} for e in self.crossing],
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> "CrossingMap":
        flat = [FlatPoint(*map(float, row)) for row in d.get("flat", [])]
        crossing = [CrossingEntry(float(e["amplitude"]), float(e["frequency"]), float(e["success"]),
                                  float(e["mean_time"]), dict(e.get("per_case", {})),
                                  float(e.get("start_phase", -1.0)), float(e.get("first_kick", 0.0)),
                                  [list(map(float, r)) for r in e.get("phase_scan", [])])
                    for e in d.get("crossing", [])]
        return CrossingMap(flat, crossing, dict(d.get("meta", {})))

    def save(self, path: str | Path, header: str = "") -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_suffix(p.suffix + ".tmp")
        with open(tmp, "w") as fh:
            if header:
                fh.write("".join(f"# {line}\n" for line in header.splitlines()))
            yaml.safe_dump(self.to_dict(), fh, sort_keys=False, default_flow_style=None, width=110)
        tmp.replace(p)

    @staticmethod
    def load(path: str | Path) -> "CrossingMap":
        p = Path(path)
        try:
            data = load_data(p.read_text())
        except OSError as exc:
            raise ValueError(f"cannot read crossing map {p}: {exc.strerror}") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"crossing map {p} is not valid YAML: {exc}") from None
        if not isinstance(data, dict) or "flat" not in data or "crossing" not in data:
            raise ValueError(f"crossing map {p}: expected keys 'flat' and 'crossing' "
                             f"(regenerate: ./capsule crossing-map)")
        try:
            return CrossingMap.from_dict(data)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"crossing map {p}: malformed entry ({exc})") from None


def lower_bound(e: CrossingEntry) -> float:
    """The entry's lower bound of crossing probability; -1 for an entry of a deterministic map
    (those then keep their order: success, first-kick rate, time)."""
    return -1.0 if math.isnan(e.probability_low) else e.probability_low


PROBABILITY_COLUMNS = ("amplitude_N", "frequency_Hz", "phase_rad", "n", "crossed", "p", "p_low", "p_high",
                       "t_cross_median_s")


def load_probability_map(path: str | Path) -> list[CrossingEntry]:
    """Crossing entries from a crossing_probability.csv (./capsule sweep crossing-probability):
    success = first_kick = p, mean_time = the median crossing time, start_phase = the kick phase
    (empty: the controller's kick_phase). ValueError naming the file on a bad one."""
    p = Path(path)
    try:
        with open(p, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ValueError(f"cannot read probability map {p}: {exc.strerror}") from None
    if not rows or any(c not in rows[0] for c in PROBABILITY_COLUMNS):
        raise ValueError(f"probability map {p}: expected a crossing_probability.csv with columns "
                         f"{', '.join(PROBABILITY_COLUMNS)}")
    out = []
    for k, r in enumerate(rows, start=2):
        try:
            n = int(r["n"])
            if n < 1:
                continue          # no run finished there: no answer
            prob = float(r["p"])
            out.append(CrossingEntry(float(r["amplitude_N"]), float(r["frequency_Hz"]), prob,
                                     float(r["t_cross_median_s"]) if r["t_cross_median_s"] else math.inf, {},
                                     float(r["phase_rad"]) if r["phase_rad"] else -1.0, prob, [],
                                     prob, float(r["p_low"]), float(r["p_high"]), n))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"probability map {p}, line {k}: {exc}") from None
    return out
