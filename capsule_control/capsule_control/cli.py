"""`./capsule control`: the fold-crossing controller node alone (--params FILE, -p NAME:=VALUE, --check)."""
from __future__ import annotations


def main(argv: list[str]) -> int:
    from .node import main as node_main

    return node_main(argv[1:])
