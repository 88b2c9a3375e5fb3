"""Message definitions as rosbag2 stores them: a `.msg` text with its dependency blocks.

rosbag2's MCAP plugin writes, for a type, the `.msg` file followed, for each dependency found
depth first (sorted, each once), by a line of 80 '=', a line `MSG: pkg/Type` and that type's
`.msg` text. This module rebuilds exactly that text from the `.msg` files installed under the
ament prefixes, without importing rclpy, so that readers (rosbags, Foxglove, ros2 bag) decode
our files as they decode rosbag2's.
"""
from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from capsule_params import repo_root

SEPARATOR = "=" * 80

# Same patterns as rosbag2_storage_mcap's message_definition_cache.cpp, so that the dependency
# list (and hence the schema text) is byte-identical to what rosbag2 writes.
_TYPENAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                        "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})



REPO_ROOT = repo_root()


class DefinitionNotFound(LookupError):
    """No `.msg` file for a type under any known prefix."""


def split_type(name: str) -> tuple[str, str, str]:
    """`pkg/msg/Type` or `pkg/Type` -> (pkg, 'msg', Type)."""
    m = _TYPENAME.match(name)
    if not m:
        raise DefinitionNotFound(f"type name not understood: {name!r}")
    return m.group(1), (m.group(2) or "msg/").rstrip("/"), m.group(3)


def search_prefixes() -> list[Path]:
    """Where to look for `share/<pkg>/msg/*.msg`: AMENT_PREFIX_PATH, this interpreter's prefix
    (the ROS wheels install there), the repo's colcon install."""
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            out.append(Path(p))
    out += [Path(sys.prefix), REPO_ROOT / "ros2_ws" / "install"]
    return out


@lru_cache(maxsize=None)
def msg_text(name: str) -> str:
    """The `.msg` text of `pkg/msg/Type` (or `pkg/Type`), as installed."""
    pkg, ns, typ = split_type(name)
    tried = []
    for prefix in search_prefixes():
        f = prefix / "share" / pkg / ns / f"{typ}.msg"
        tried.append(str(f))
        if f.is_file():
            return f.read_text()
    # Working from the source tree before the workspace is built: the interface package's own
    # directory in the repo (same text that colcon would install).
    f = REPO_ROOT / pkg / ns / f"{typ}.msg"
    if f.is_file():
        return f.read_text()
    raise DefinitionNotFound(f"no .msg for {name} (looked in {', '.join(tried)})")


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a `.msg` text, as written (`pkg/Type`), sorted."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


@lru_cache(maxsize=None)
def full_text(name: str) -> str:
    """Schema text for an MCAP `ros2msg` schema of type `name` (rosbag2's layout)."""
    seen: set[str] = set()

    def append(n: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFound(f"recursion too deep resolving {name}")
        text = msg_text(n)
        pkg = split_type(n)[0]
        out = text
        for dep in dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{SEPARATOR}\nMSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(name, 50)


def parse_full_text(name: str, text: str) -> dict[str, str]:
    """Split a schema text back into {`pkg/msg/Type`: .msg text} (root under `name`)."""
    out: dict[str, str] = {}
    blocks = re.split(r"\n?" + SEPARATOR + r"\n", text)
    out[normalize(name)] = blocks[0]
    for block in blocks[1:]:
        head, _, body = block.partition("\n")
        if head.startswith("MSG: "):
            out[normalize(head[5:].strip())] = body
    return out


def normalize(name: str) -> str:
    """`pkg/Type` -> `pkg/msg/Type`."""
    pkg, ns, typ = split_type(name)
    return f"{pkg}/{ns}/{typ}"


@lru_cache(maxsize=1)
def _mode_labels() -> dict[int, str]:
    # the bag imports no model, so its Table 3 labels come from the message's own constants
    # (`analyze` and the view read them here)
    # (MODE_CK1_VCP_CB=9 -> "Ck1-Vcp-Cb"); tests/test_one_definition.py holds the model's to them
    text = msg_text("capsule_msgs/msg/CapsuleState")
    return {int(v): "-".join(w.capitalize() for w in name.split("_"))
            for name, v in re.findall(r"^\s*uint8\s+MODE_(\w+)\s*=\s*(\d+)", text, re.M)}


def mode_label(m: int) -> str:
    """Table 3 label of a mode index (6*sigma + 2*delta + theta), as CapsuleState.msg names it."""
    return _mode_labels().get(int(m), f"?{int(m)}")
