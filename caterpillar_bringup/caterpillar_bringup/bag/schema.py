"""ros2msg schema text of a message type, as rosbag2 writes it into MCAP.

The text is the type's .msg file verbatim, then for each dependency (visited
depth-first, each type's field types in sorted order, each type once) a line of
80 '=', a line `MSG: pkg/Type` and that type's .msg text. The .msg files come
from the ament index (`<prefix>/share/<pkg>/msg/<Type>.msg`).
"""

from __future__ import annotations

import os
import re
from functools import lru_cache
from pathlib import Path

from .errors import SchemaError

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80
_FIELD = re.compile(r"^\s*([A-Za-z][\w/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+([A-Za-z]\w*)(\s*=)?")


def _prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def normalize(type_name: str) -> str:
    """`pkg/msg/Type` or `pkg/Type` -> `pkg/msg/Type`."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3:
        return type_name
    raise SchemaError(f"not a message type name: {type_name!r}")


@lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """The .msg text of `pkg/msg/Type` from the ament index."""
    pkg, kind, name = normalize(type_name).split("/")
    for prefix in _prefixes():
        path = prefix / "share" / pkg / kind / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise SchemaError(f"no definition of {type_name} under AMENT_PREFIX_PATH ({pkg}/{kind}/{name}.msg)")


def field_types(type_name: str) -> list[str]:
    """The non-primitive field types of a message, as `pkg/msg/Type`, in sorted order."""
    pkg = normalize(type_name).split("/")[0]
    found = set()
    for raw in msg_text(type_name).splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD.match(line)
        if not m or m.group(3):  # not a field, or a constant
            continue
        base = m.group(1)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        found.add(normalize(base if "/" in base else f"{pkg}/{base}"))
    return sorted(found)


@lru_cache(maxsize=None)
def schema_text(type_name: str) -> str:
    """The full ros2msg schema text of a type with its dependencies."""
    top = normalize(type_name)
    parts = [msg_text(top).rstrip("\n")]
    seen = {top}

    def visit(t: str) -> None:
        for dep in field_types(t):
            if dep in seen:
                continue
            seen.add(dep)
            pkg, _, name = dep.split("/")
            parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{msg_text(dep).rstrip(chr(10))}")
            visit(dep)

    visit(top)
    return "\n".join(parts) + "\n"
