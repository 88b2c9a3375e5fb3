"""Command-line input checked before anything starts (issue 23): an option's value is a `Spec`
of the one parameter system (finite, in range, with its unit), numbers are read as YAML 1.2
reads them (`1e9` and `1.0e9` are numbers, as in every ROS YAML file rcl parses), and a refusal
is one line and exit 2 (`Parser`), never a usage block or a traceback.

PyYAML implements YAML 1.1, where `1e9` and `1.0e9` are strings (a float needs a dot and a
signed exponent): `load_yaml` adds YAML 1.2's float form, so `{duration: 1e9}` is a number
wherever the suite reads YAML from a user (messages, parameters, -p values).
"""
from __future__ import annotations

import argparse
import re
import sys
from typing import Any, Callable, NoReturn

from . import ParameterError, Spec, check

# YAML 1.2 core schema floats (https://yaml.org/spec/1.2.2/#10214-floating-point): what YAML 1.1
# resolves (1.5, 1.0e+9) and what it leaves a string (1e9, 1.0e9, 1E-3)
_FLOAT12 = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")
_INT12 = re.compile(r"^[-+]?[0-9]+$")


def _loader():
    import yaml

    class Loader(yaml.SafeLoader):
        """SafeLoader that also resolves YAML 1.2 floats."""

    Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(
        r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)[eE][-+]?[0-9]+)$"), list("-+0123456789."))
    return Loader


_LOADER = None


def load_yaml(text: str) -> Any:
    """yaml.safe_load, with YAML 1.2 numbers (`1e9` is 1e9, not "1e9")."""
    import yaml
    global _LOADER
    if _LOADER is None:
        _LOADER = _loader()
    return yaml.load(text, Loader=_LOADER)  # noqa: S506 - a SafeLoader subclass


def number(text: str) -> float | None:
    """The number `text` means in YAML 1.2 (also .inf, .nan and Python's inf/nan spellings, so
    that they can be named in a refusal), or None."""
    t = text.strip()
    if _FLOAT12.match(t) or _INT12.match(t):
        return float(t)
    low = t.lower().lstrip("+-")
    if low in (".inf", "inf", "infinity", ".nan", "nan"):
        return float(t.replace(".", "")) if low != "infinity" else float(t)
    return None


def option(spec: Spec, flag: str) -> Callable[[str], Any]:
    """An argparse `type` for `flag` checked against `spec` (a Spec of capsule_params): the
    refusal names the flag, the value and what is allowed (`allowed (0, 3600] s`)."""
    def parse(text: str) -> Any:
        v = number(text)
        try:
            return check(spec, flag, v if v is not None else text)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: allowed {exc.allowed}") from None
    parse.__name__ = flag.lstrip("-")   # argparse names the type in its messages
    return parse


class Parser(argparse.ArgumentParser):
    """argparse with a refusal of one line (`prog: what was wrong (see prog --help)`), exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)   # capsule_graph.exits.BAD_INPUT, which the pure base may not import
