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
    return _field_types_of(msg_text(type_name), normalize(type_name).split("/")[0])


def _field_types_of(text: str, pkg: str) -> list[str]:
    found = set()
    for raw in text.splitlines():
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
    return _with_dependencies(msg_text(top), top.split("/")[0], top)


@lru_cache(maxsize=None)
def service_schema_texts(type_name: str) -> tuple[str, str]:
    """ros2msg schema texts of a service's request and response (`pkg/srv/Type`), each the
    part of the .srv file before or after its `---` line with its dependencies, as
    foxglove_bridge advertises a service."""
    pkg, kind, name = type_name.split("/") if type_name.count("/") == 2 else ("", "", type_name)
    if kind != "srv":
        raise SchemaError(f"not a service type name: {type_name!r} (want pkg/srv/Type)")
    for prefix in _prefixes():
        path = prefix / "share" / pkg / "srv" / f"{name}.srv"
        if path.is_file():
            text = path.read_text()
            break
    else:
        raise SchemaError(f"no definition of {type_name} under AMENT_PREFIX_PATH ({pkg}/srv/{name}.srv)")
    lines = text.splitlines()
    cut = [i for i, line in enumerate(lines) if line.strip() == "---"]
    if len(cut) != 1:
        raise SchemaError(f"{path}: a service needs exactly one '---' line, found {len(cut)}")
    request, response = "\n".join(lines[:cut[0]]) + "\n", "\n".join(lines[cut[0] + 1:]) + "\n"
    return (_with_dependencies(request, pkg, f"{pkg}/srv/{name}_Request"),
            _with_dependencies(response, pkg, f"{pkg}/srv/{name}_Response"))


def _with_dependencies(text: str, pkg: str, top: str) -> str:
    parts = [text.rstrip("\n")]
    seen = {top}

    def visit(deps: list[str]) -> None:
        for dep in deps:
            if dep in seen:
                continue
            seen.add(dep)
            pkg, _, name = dep.split("/")
            parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{msg_text(dep).rstrip(chr(10))}")
            visit(field_types(dep))

    visit(_field_types_of(text, pkg))
    return "\n".join(parts) + "\n"
