"""Message definitions as rosbag2 stores them: the `ros2msg` schema text and the RIHS01 type hash.

rosbag2 (rosbag2_cpp's LocalMessageDefinitionSource) builds a schema from the installed `.msg`
files: the root definition's text, then, depth first and each type once, every dependency after a
line of 80 `=` and `MSG: pkg/Type`; a definition's dependencies are visited in sorted order. The
field types are found with the same regular expression rosbag2 uses, so the text is byte-identical.

The installed files live in `<prefix>/share/<pkg>/msg/` for each prefix of `AMENT_PREFIX_PATH`
and the interpreter's own prefix (the PyPI wheels install there and set no `AMENT_PREFIX_PATH`).
No rclpy here.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from pbn_interfaces_py.errors import PbnError

DELIMITER = "=" * 80 + "\n"
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"})


class DefinitionNotFound(PbnError):
    """No installed .msg file for a type."""


def share_prefixes() -> list[Path]:
    """Where installed interface packages are looked for, in order."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for p in (sys.prefix, sys.base_prefix):
        if Path(p) not in prefixes:
            prefixes.append(Path(p))
    return prefixes


def split_type(type_name: str) -> tuple[str, str, str]:
    """('pkg', 'msg', 'Type') of 'pkg/msg/Type' or 'pkg/Type'."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise DefinitionNotFound(f"type name '{type_name}' is not of the form pkg/msg/Type")


def _find(type_name: str, ext: str) -> Path:
    pkg, ns, name = split_type(type_name)
    for prefix in share_prefixes():
        f = prefix / "share" / pkg / ns / f"{name}{ext}"
        if f.is_file():
            return f
    raise DefinitionNotFound(
        f"no {name}{ext} for '{type_name}' under share/{pkg}/{ns}/ of "
        + ", ".join(str(p) for p in share_prefixes())
        + "; install the package that defines it or add its prefix to AMENT_PREFIX_PATH")


@functools.lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """The installed .msg file of a type, verbatim."""
    return _find(type_name, ".msg").read_text()


def dependencies(text: str, package: str) -> list[str]:
    """Field types of a .msg text that are not primitives, as sorted 'pkg/Type' names."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def full_text(type_name: str) -> str:
    """The complete `ros2msg` definition of a type ('pkg/msg/Type'), as rosbag2 writes it."""
    seen: set[str] = set()

    def visit(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFound(f"definition of '{type_name}' nests too deep")
        pkg, ns, typ = split_type(name)
        text = msg_text(f"{pkg}/{ns}/{typ}")
        out = text
        for dep in dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + visit(dep, depth - 1)
        return out

    return visit(type_name, 50)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of a type, from its installed type-description JSON ('' if absent)."""
    try:
        f = _find(type_name, ".json")
    except DefinitionNotFound:
        return ""
    for entry in json.loads(f.read_text()).get("type_hashes", []):
        if entry.get("type_name") == type_name:
            return entry.get("hash_string", "")
    return ""
