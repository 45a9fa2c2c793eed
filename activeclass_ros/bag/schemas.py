"""ROS 2 message definitions in the ``ros2msg`` schema encoding, as ``ros2 bag record`` writes them.

The schema of a type is its ``.msg`` file text followed, for every type it depends on
(recursively, each once), by a line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's
text.  The ``.msg`` files are read from the ``share/<package>/msg`` directories of the
installed interface packages (``$AMENT_PREFIX_PATH`` and this interpreter's prefix), so no
ROS graph and no rclpy are needed.
"""

from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from pathlib import Path

SEPARATOR = "=" * 80
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
#: The type token at the start of a field line: ``pkg/Type[]``, ``Type[3]``, ``string<=8``.
_FIELD_TYPE = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+\S")


class SchemaError(LookupError):
    """A message type whose ``.msg`` definition cannot be found or understood."""


def share_directories() -> list[Path]:
    """Where interface packages are installed: each ``$AMENT_PREFIX_PATH`` entry, then ``sys.prefix``."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in dict.fromkeys(prefixes)]


def split_type_name(type_name: str) -> tuple[str, str]:
    """``"pkg/msg/Type"`` or ``"pkg/Type"`` -> ``("pkg", "Type")``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise SchemaError(f"{type_name!r} is not a message type name (expected pkg/msg/Type)")


@lru_cache(maxsize=None)
def msg_file_text(package: str, name: str) -> str:
    """The text of ``share/<package>/msg/<name>.msg``."""
    for share in share_directories():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise SchemaError(f"no definition of {package}/msg/{name} in "
                      + ", ".join(str(s) for s in share_directories())
                      + " (is the interface package installed? see scripts/build_msgs.sh)")


def dependencies(text: str, package: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text as ``pkg/Type``, sorted, each once."""
    found = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        match = _FIELD_TYPE.match(line)
        if match is None or match.group(1) in PRIMITIVE_TYPES:  # constants are primitive too
            continue
        field_type = match.group(1)
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` (``pkg/msg/Type``)."""
    root = split_type_name(type_name)
    seen = {f"{root[0]}/{root[1]}"}

    def with_dependencies(package: str, name: str) -> str:
        text = msg_file_text(package, name)
        out = text
        for dep in dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{SEPARATOR}\nMSG: {dep}\n" + with_dependencies(*split_type_name(dep))
        return out

    return with_dependencies(*root)


@lru_cache(maxsize=64)
def type_hash(type_name: str, definition: str) -> str:
    """The RIHS01 type hash of a ``ros2msg`` definition (what rosidl writes in its type description);
    :func:`definition_problem` says first whether it can be computed."""
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, type_name))
    return store.hash_rihs01(type_name)


@lru_cache(maxsize=64)
def definition_problem(type_name: str, definition: str) -> str:
    """Why a ``ros2msg`` definition cannot be used to decode ``type_name`` ("" when it can): it does
    not parse, or it uses a type it does not define (a missing dependency)."""
    from rosbags.typesys.base import TypesysError

    try:
        type_hash(type_name, definition)  # walks every type the definition uses
    except KeyError as err:
        return f"its ros2msg schema uses {err.args[0]}, which it does not define"
    except (TypesysError, ValueError) as err:
        return f"its ros2msg schema does not parse ({err})"
    return ""
