"""The simulator node with the baseline kernel's advance() in its runner (bench/sim_node.py runs it
beside today's node, so that the fast-mode ratio is measured in the same run)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import baseline_kernel  # noqa: E402
from capsule_sim import sim_node, sim_runner  # noqa: E402

sim_runner.advance = baseline_kernel.advance

if __name__ == "__main__":
    sys.exit(sim_node.main())
