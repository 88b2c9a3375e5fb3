"""The crossing map records a hash of what it was computed from (model, coil driver and loop,
controller logic and parameters, map generator, fold presets); the controller and
`./capsule control --check` recompute it and say "stale" when it differs."""
from __future__ import annotations

import hashlib
import re
import shutil
import subprocess

import yaml

from capsule_control.crossing_map import MAP_INPUTS, CrossingMap, inputs_hash, staleness
from rosproc import REPO_ROOT, project_env

MAP = REPO_ROOT / "config" / "crossing_map.yaml"


def copy_inputs(dst):
    for rel in MAP_INPUTS:
        src = REPO_ROOT / rel
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            (dst / rel).mkdir(parents=True, exist_ok=True)
            for f in src.glob("*.py"):
                shutil.copy(f, dst / rel / f.name)
        else:
            shutil.copy(src, dst / rel)


def test_hash_is_sha256_of_the_listed_files_and_follows_one_byte(tmp_path):
    copy_inputs(tmp_path)
    h0 = inputs_hash(tmp_path)
    assert h0 == inputs_hash(REPO_ROOT) and re.fullmatch(r"[0-9a-f]{64}", h0)
    # independent recomputation: sorted relative paths, each "path\0bytes\0"
    files = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    ref = hashlib.sha256(b"".join(f.relative_to(tmp_path).as_posix().encode() + b"\0" + f.read_bytes() + b"\0"
                                  for f in files)).hexdigest()
    assert h0 == ref
    logic = tmp_path / "capsule_control/capsule_control/logic.py"
    logic.write_bytes(logic.read_bytes() + b"\n")
    assert inputs_hash(tmp_path) != h0
    (tmp_path / "config/folds.yaml").unlink()
    assert inputs_hash(tmp_path) is None


def test_staleness_says_current_stale_missing_or_unknown(tmp_path):
    copy_inputs(tmp_path)
    cmap = CrossingMap([], [], {"inputs_sha256": inputs_hash(tmp_path)})
    assert staleness(cmap, tmp_path) == ""
    model = tmp_path / "capsule_model/capsule_model/dynamics.py"
    model.write_text(model.read_text() + "# changed\n")
    assert "stale" in staleness(cmap, tmp_path)
    assert "no inputs hash" in staleness(CrossingMap([], [], {}), tmp_path)
    assert "unknown" in staleness(cmap, tmp_path / "elsewhere")


def test_repo_map_records_an_inputs_hash():
    meta = yaml.safe_load(MAP.read_text())["meta"]
    assert re.fullmatch(r"[0-9a-f]{64}", meta["inputs_sha256"])
    assert meta["inputs"] == list(MAP_INPUTS)


def test_control_check_reports_a_stale_map(tmp_path):
    data = yaml.safe_load(MAP.read_text())
    data["meta"]["inputs_sha256"] = "0" * 64
    stale = tmp_path / "stale_map.yaml"
    stale.write_text(yaml.safe_dump(data))
    res = subprocess.run(["./capsule", "control", "--check", "-p", f"crossing_map:={stale}"], cwd=REPO_ROOT,
                         env=project_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "crossing map is stale: made from inputs 000000000000" in res.stdout


def test_mapgen_on_the_sweeps_executor_reproduces_the_maps_cruise_scan_row():
    """mapgen's jobs run on capsule_analysis.executor (the sweeps' pool); phase 0 of the cruise
    scan, recomputed there over the friction factors, gives the row the map file holds."""
    from capsule_analysis import mapgen
    from capsule_analysis.executor import open_executor
    scan = yaml.safe_load(MAP.read_text())["meta"]["cruise"]
    A, f = scan["amplitude"], scan["frequency"]
    with open_executor(None, 2) as ex:
        res = list(ex.map(mapgen._cruise_start, [(A, f, 0.0, k) for k in mapgen.MU_FACTORS]))
    row = [0.0, round(min(r[2] for r in res), 6), round(min(r[3] for r in res), 6)]
    assert row == scan["scan"][0]
