"""`./capsule coil install PATH`: a lab's driver package into the suite's venv, and the record
that makes `make setup` put it back.

    ./capsule coil install PATH       pip install -e PATH into the venv; PATH recorded
    ./capsule coil uninstall PATH     pip uninstall, record removed
    ./capsule coil installed          the recorded packages and the drivers each provides

Why this way: the registry finds drivers by entry point (`capsule_coil.drivers`), which is where
Python looks for plugins of an installed distribution, so the package has to be installed into
the interpreter every part of the suite runs on (the venv: in process, the driver node, the
demo's children). Editable (`-e`), because a lab iterates on its driver and edits should take
effect at once, as the suite's own packages do under colcon's --symlink-install. Installed with
the suite's constraints (`-c tools/constraints.txt`: a lab's requirements cannot move a pinned
package) and without build isolation (the venv's pinned setuptools builds it; nothing fetched
to build). The command only records the path, in `coil_drivers.txt` at the repository root
(git-ignored, one absolute path a line; `CAPSULE_COIL_DRIVERS` names another file), and runs
tools/setup.sh, which does the pip install: so the one way a package gets installed is the
way `make setup` puts it back when the venv is new or its packages were reinstalled.

Exit codes: 0 done, 1 pip failed or the package declares no driver, 2 bad input (no such
directory, not a Python package).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from capsule_graph import exits

PREFIX = "coil"
HEADER = ("# Lab coil driver packages installed with `./capsule coil install PATH`; tools/setup.sh\n"
          "# re-installs each (pip install -e) into a new venv. One absolute path a line.\n")


def record_file() -> Path:
    env = os.environ.get("CAPSULE_COIL_DRIVERS")
    return Path(env) if env else _repo_root() / "coil_drivers.txt"


def _repo_root() -> Path:
    env = os.environ.get("CAPSULE_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:   # the symlinked source lives in the repository
        if (parent / "tools" / "setup.sh").is_file():
            return parent
    return Path.cwd()


def recorded() -> list[Path]:
    f = record_file()
    if not f.is_file():
        return []
    return [Path(ln.strip()) for ln in f.read_text().splitlines() if ln.strip() and not ln.startswith("#")]


def _write(paths: list[Path]) -> None:
    f = record_file()
    f.write_text(HEADER + "".join(f"{p}\n" for p in paths))


# A fresh interpreter reads the installed metadata (this process may have cached it).
_LIST = """
import json, sys
from importlib.metadata import entry_points
print(json.dumps({ep.name: [ep.value, ep.dist.name if ep.dist else ""]
                  for ep in entry_points(group="capsule_coil.drivers")}))
"""


def installed_entry_points() -> dict[str, list[str]]:
    """Driver entry-point name -> [module:Class, distribution], as a new process sees them."""
    out = subprocess.run([sys.executable, "-c", _LIST], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def _setup() -> subprocess.CompletedProcess:
    """tools/setup.sh: it installs what the record names (one way to install, the same after a
    `make distclean`)."""
    return subprocess.run([str(_repo_root() / "tools" / "setup.sh")], capture_output=True, text=True)


def _fail(msg: str, code: int) -> int:
    print(f"{PREFIX}: {msg}", file=sys.stderr, flush=True)
    return code


def _norm(name: str | None) -> str:
    return (name or "").lower().replace("_", "-").replace(".", "-")


def install(path_arg: str) -> int:
    path = Path(path_arg).expanduser().resolve()
    if not path.is_dir():
        return _fail(f"install {path_arg}: no such directory", exits.BAD_INPUT)
    if not ((path / "setup.py").is_file() or (path / "pyproject.toml").is_file()):
        return _fail(f"install {path_arg}: not a Python package (no setup.py or pyproject.toml)", exits.BAD_INPUT)
    dist = _dist_name(path)
    if dist is None:
        return _fail(f"install {path_arg}: cannot read the package's name (python setup.py --name failed)", exits.BAD_INPUT)
    others = [p for p in recorded() if p != path]
    _write(others + [path])
    r = _setup()
    if r.returncode != 0:
        _write(others)
        err = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip()]
        return _fail(f"install {path}: {err[-1] if err else f'tools/setup.sh exit {r.returncode}'}", exits.FAILED)
    mine = {n: v for n, v in installed_entry_points().items() if _norm(v[1]) == _norm(dist)}
    if not mine:
        _write(others)
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", dist], capture_output=True)
        return _fail(f"install {path}: {dist} declares no `capsule_coil.drivers` entry point, so no run would "
                     "find a driver in it (setup.py: entry_points={\"capsule_coil.drivers\": "
                     "[\"NAME = module:Class\"]}): uninstalled again", exits.FAILED)
    # the registry's own rules (loads, `name` equals the entry-point name): what a run will see
    check = subprocess.run([sys.executable, "-c", "from capsule_coil.registry import drivers; "
                            "print(' '.join(drivers()))"], capture_output=True, text=True)
    found = set(check.stdout.split())
    for name, (value, _) in sorted(mine.items()):
        state = "found by the registry" if name in found else f"NOT usable: {check.stderr.strip()}"
        print(f"{PREFIX}: driver {name} = {value} (distribution {dist}) from {path}: {state}", flush=True)
    print(f"{PREFIX}: recorded in {record_file()} (make setup re-installs it)", flush=True)
    return exits.OK if all(n in found for n in mine) else exits.FAILED


def uninstall(path_arg: str) -> int:
    path = Path(path_arg).expanduser().resolve()
    dists = {_norm(v[1]): v[1] for v in installed_entry_points().values() if v[1]}
    name = _dist_name(path) if path.is_dir() else path_arg
    if _norm(name) not in dists or _norm(name) == "capsule-coil":
        return _fail(f"uninstall {path_arg}: not an installed lab driver package (installed: "
                     f"{', '.join(sorted(v for k, v in dists.items() if k != 'capsule-coil')) or 'none'})", exits.BAD_INPUT)
    r = subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "--disable-pip-version-check", str(name)],
                       capture_output=True, text=True)
    _write([p for p in recorded() if p != path and not (p.is_dir() and _norm(_dist_name(p)) == _norm(name))])
    if r.returncode != 0:
        return _fail(f"uninstall {name}: pip failed: {r.stderr.strip()}", exits.FAILED)
    print(f"{PREFIX}: uninstalled {name}; removed from {record_file()}", flush=True)
    return exits.OK


def _dist_name(path: Path) -> str | None:
    """The distribution name of a package directory (its metadata, as pip would build it)."""
    r = subprocess.run([sys.executable, "setup.py", "--name"], cwd=path, capture_output=True, text=True) \
        if (path / "setup.py").is_file() else None
    if r is not None and r.returncode == 0 and r.stdout.strip():
        return r.stdout.strip().splitlines()[-1]
    py = path / "pyproject.toml"
    if py.is_file():
        import tomllib
        return tomllib.loads(py.read_text()).get("project", {}).get("name")
    return None


def show() -> int:
    eps = installed_entry_points()
    paths = recorded()
    if not paths:
        print(f"{PREFIX}: no lab driver package recorded in {record_file()}")
    for p in paths:
        name = _dist_name(p) if p.is_dir() else None
        drivers = sorted(n for n, v in eps.items() if name and _norm(v[1]) == _norm(name))
        print(f"{p}: {name or 'MISSING'}; drivers {', '.join(drivers) or 'none installed'}")
    return exits.OK


def main(argv: list[str]) -> int:
    verb, args = argv[0], argv[1:]
    if verb in ("install", "uninstall") and len(args) != 1:
        return _fail(f"usage: ./capsule coil {verb} PATH", exits.BAD_INPUT)
    if verb == "install":
        return install(args[0])
    if verb == "uninstall":
        return uninstall(args[0])
    return show()
