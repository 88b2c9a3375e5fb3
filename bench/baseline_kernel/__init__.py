"""Frozen copy of the model's integrator as it was before issue 14a (commit 50cc038:
capsule_model/capsule_model/_kernel.py and dynamics.py, byte for byte except that dynamics.py
imports contact/params from capsule_model). bench/integrator.py and bench/sim_node.py run it beside
today's kernel so that every speed-up is printed as a ratio measured in the same run.
Not used by the suite; do not edit (it is the baseline)."""
from .dynamics import advance, initial_state, simulate  # noqa: F401
