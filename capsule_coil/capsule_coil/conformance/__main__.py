"""`python -m capsule_coil.conformance`: the command (cli.py)."""
import sys

from .cli import main

sys.exit(main())
