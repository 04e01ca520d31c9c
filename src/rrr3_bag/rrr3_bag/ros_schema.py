"""ROS 2 message schemas as rosbag2 stores them, read from the installed interface files.

No rclpy: the files are found through AMENT_PREFIX_PATH, as ament_index does.

``ros2msg_schema(type)`` reproduces rosbag2_cpp's LocalMessageDefinitionSource (Jazzy) for
``.msg`` types: the type's ``.msg`` text verbatim, then for each dependency not yet written,
depth first, ``"\\n" + "=" * 80 + "\\nMSG: <name>\\n" + <its .msg text>``. A definition's
dependencies are the non-primitive field types found by rosbag2's line regex, named as written
(``std_msgs/Header``) or, if written without a package, prefixed with the definition's own
package (``Point`` in geometry_msgs/Pose is ``geometry_msgs/Point``), visited in sorted order
(rosbag2 keeps them in a ``std::set``). ``type_hash(type)`` is the REP-2011 ``RIHS01_...`` hash
that rosidl wrote to ``share/<pkg>/msg/<Type>.json``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

DELIMITER = "=" * 80 + "\n"
SCHEMA_ENCODING = "ros2msg"
# rosbag2_cpp's PACKAGE_TYPENAME_REGEX and MSG_FIELD_TYPE_REGEX, same semantics in Python's re.
_TYPE_NAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = frozenset(
    {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
     "int32", "uint32", "int64", "uint64", "string"}
)
# Definitions nested deeper than this are a cycle or a broken install (rosbag2 uses 50).
MAX_DEPTH = 50


class SchemaError(ValueError):
    """A message type name or its interface files are not usable."""


class InterfaceNotFoundError(SchemaError):
    """The package or its ``msg/<Type>.msg`` / ``.json`` is not installed on AMENT_PREFIX_PATH."""


def split_type_name(type_name: str) -> tuple[str, str]:
    """``("sensor_msgs", "JointState")`` for ``sensor_msgs/msg/JointState`` or ``sensor_msgs/JointState``."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise SchemaError(
            f"message type {type_name!r} is not of the form 'package/msg/Type' or 'package/Type'"
        )
    return match.group(1), match.group(2)


def full_type_name(type_name: str) -> str:
    """Canonical ``package/msg/Type``."""
    package, name = split_type_name(type_name)
    return f"{package}/msg/{name}"


def ament_prefixes() -> tuple[Path, ...]:
    """The prefixes of $AMENT_PREFIX_PATH, in search order."""
    return tuple(Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p)


def package_share(package: str, prefixes: Sequence[Path]) -> Path:
    """``<prefix>/share/<package>`` of the first prefix whose ament index lists the package."""
    for prefix in prefixes:
        if (prefix / "share/ament_index/resource_index/packages" / package).is_file():
            return prefix / "share" / package
    searched = os.pathsep.join(map(str, prefixes)) or "(AMENT_PREFIX_PATH is empty)"
    raise InterfaceNotFoundError(f"package {package!r} not found on AMENT_PREFIX_PATH: {searched}")


def interface_file(type_name: str, suffix: str, prefixes: Sequence[Path]) -> Path:
    """``share/<pkg>/msg/<Type><suffix>`` of the installed package."""
    package, name = split_type_name(type_name)
    path = package_share(package, prefixes) / "msg" / f"{name}{suffix}"
    if not path.is_file():
        raise InterfaceNotFoundError(f"no {suffix} file for {type_name!r}: {path} does not exist")
    return path


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, as rosbag2 names and orders them."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@lru_cache(maxsize=256)
def _ros2msg_schema(type_name: str, prefixes: tuple[Path, ...]) -> str:
    seen: set[str] = set()

    def text_with_deps(name: str, depth: int) -> str:
        if depth > MAX_DEPTH:
            raise SchemaError(f"definition of {type_name!r} nests deeper than {MAX_DEPTH} levels")
        text = interface_file(name, ".msg", prefixes).read_text(encoding="utf-8")
        out = text
        for dep in msg_dependencies(text, split_type_name(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + text_with_deps(dep, depth + 1)
        return out

    return text_with_deps(type_name, 1)


def ros2msg_schema(type_name: str, prefixes: Sequence[Path] | None = None) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` exactly as rosbag2 records it."""
    return _ros2msg_schema(type_name, tuple(ament_prefixes() if prefixes is None else prefixes))


def type_hash(type_name: str, prefixes: Sequence[Path] | None = None) -> str:
    """The ``RIHS01_<sha256>`` type hash rosidl generated for ``type_name``."""
    search = tuple(ament_prefixes() if prefixes is None else prefixes)
    path = interface_file(type_name, ".json", search)
    wanted = full_type_name(type_name)
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        return next(h["hash_string"] for h in hashes if h["type_name"] == wanted)
    except (ValueError, KeyError, TypeError, StopIteration) as exc:
        raise SchemaError(f"{path} holds no type hash for {wanted!r}") from exc
