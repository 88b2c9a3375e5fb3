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


def negative_values_attached(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """argv with each option that takes one value joined to a negative number after it
    (`-t -3` -> `-t=-3`), so that the option's type refuses the value by name.

    argparse reads a token after an option as its value only if it does not look like an
    option: `-1e9`, `-inf` and `-.5` always look like one, and `-3` does too in a parser that has
    a numeric option of its own (`topic pub -1`): argparse then said "expected one argument",
    naming neither the value nor what is allowed."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            return out + argv[i:]
        act = parser._option_string_actions.get(tok)   # noqa: SLF001 - argparse's own table of its options
        if act is not None and act.nargs is None and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and number(argv[i + 1]) is not None:
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


class NegativeValues:
    """argparse mixin: a negative number after an option is its value (negative_values_attached)."""

    def parse_known_args(self, args=None, namespace=None):  # noqa: ANN001, ANN201 - argparse's signature
        argv = sys.argv[1:] if args is None else list(args)
        return super().parse_known_args(negative_values_attached(self, argv), namespace)  # type: ignore[misc]


class Parser(NegativeValues, argparse.ArgumentParser):
    """argparse with a refusal of one line (`prog: what was wrong (see prog --help)`), exit 2,
    and a negative number after an option taken as its value (NegativeValues)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)   # capsule_graph.exits.BAD_INPUT, which the pure base may not import
