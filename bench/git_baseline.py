"""The baseline kernel for same-run ratios, taken from git history instead of a copy in the tree.

`baseline_kernel()` writes the model's integrator as it was at BASELINE_COMMIT (before issue 14a:
capsule_model/capsule_model/_kernel.py and dynamics.py, byte for byte except that dynamics.py
imports contact and params from today's capsule_model, which the kernel's interface did not
change) into .cache/baseline_kernel-<commit>/baseline_kernel/, puts that folder first on
sys.path and imports it. The folder stays, so numba's on-disk cache of the old kernel survives
between runs. bench/integrator.py and bench/sim_node.py run it beside today's kernel.

    python bench/git_baseline.py          # the path of the materialised package
    python bench/git_baseline.py --node   # the simulator node with the baseline kernel (sim_node.py)
"""
from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASELINE_COMMIT = "50cc038"       # the kernel before issue 14a (08aa882 made it 1.5-3x faster)
FILES = ("_kernel.py", "dynamics.py")


def materialise(commit: str = BASELINE_COMMIT) -> Path:
    """The folder holding package `baseline_kernel` of `commit` (written once)."""
    base = ROOT / ".cache" / f"baseline_kernel-{commit}"
    pkg = base / "baseline_kernel"
    if not (pkg / "__init__.py").is_file():
        pkg.mkdir(parents=True, exist_ok=True)
        for name in FILES:
            text = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:capsule_model/capsule_model/{name}"],
                                  capture_output=True, text=True, check=True).stdout
            text = text.replace("from .contact import", "from capsule_model.contact import")
            text = text.replace("from .params import", "from capsule_model.params import")
            (pkg / name).write_text(text)
        (pkg / "__init__.py").write_text(
            f'"""capsule_model\'s integrator at {commit} (bench/git_baseline.py wrote this; do not edit)."""\n'
            "from .dynamics import advance, initial_state, simulate  # noqa: F401\n")
    return base


def baseline_kernel(commit: str = BASELINE_COMMIT):
    """The baseline package, imported (its `advance`, `simulate`, `initial_state`)."""
    path = str(materialise(commit))
    if path not in sys.path:
        sys.path.insert(0, path)
    return importlib.import_module("baseline_kernel")


def main(argv: list[str]) -> int:
    if argv[:1] == ["--node"]:
        from capsule_sim import sim_node, sim_runner
        sim_runner.advance = baseline_kernel().advance
        sys.argv = [sys.argv[0], *argv[1:]]
        return sim_node.main()
    print(materialise())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
