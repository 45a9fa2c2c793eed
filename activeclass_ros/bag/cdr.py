"""Fast, read-only decoding of CDR messages into records, generated from their ``ros2msg`` schema.

:meth:`~activeclass_ros.bag.reader.Bag.decode` gives rosbags objects (they re-encode, and
``dataclasses.replace`` works on them); a viewer that only reads fields needs none of that,
and rosbags' decoding was the largest part of converting a bag (``benchmarks/bench_view.py``).
:func:`record_decoder` compiles, once per type and definition, a function that turns the CDR
bytes (XCDR1, little endian: ``ros2 bag`` and rclpy's encoding) into :func:`~collections.namedtuple`
records with the message's field names -- nested messages records, sequences lists (``uint8``
and ``byte`` ones :class:`bytes`).  The schema is parsed by rosbags (``get_types_from_msg``);
alignment follows the CDR rule (each primitive at a multiple of its size from the start of the
payload, after the 4-byte encapsulation header).

A definition with a type this decoder does not handle (``wstring``, ``float128``) has no fast
decoder (:func:`record_decoder` returns None) and is decoded by rosbags.  Bytes that do not
decode raise :class:`CdrError`.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from functools import lru_cache
from typing import Any, Callable

#: ``struct`` code and size of every primitive ``ros2msg`` type this decoder reads.
PRIMITIVES = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "uint8": ("B", 1), "int8": ("b", 1),
    "uint16": ("H", 2), "int16": ("h", 2), "uint32": ("I", 4), "int32": ("i", 4),
    "uint64": ("Q", 8), "int64": ("q", 8), "float32": ("f", 4), "float64": ("d", 8),
}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags' Nodetype values


class CdrError(ValueError):
    """Bytes that are not a CDR message of the type (too short, a bad length, not UTF-8)."""


class _Unsupported(Exception):
    pass


@lru_cache(maxsize=64)
def record_decoder(type_name: str, definition: str) -> Callable[[bytes], Any] | None:
    """A function ``CDR bytes -> record`` for ``type_name`` as ``definition`` describes it, or None
    when the definition uses a type this module does not decode."""
    from rosbags.typesys.msg import get_types_from_msg

    types = {name: fields for name, (_, fields) in get_types_from_msg(definition, type_name).items()}
    try:
        source = _Generator(types).reader(type_name)
    except _Unsupported:
        return None
    namespace: dict[str, Any] = {"unpack_from": struct.unpack_from, "namedtuple": namedtuple, "CdrError": CdrError,
                                 "ERRORS": (struct.error, UnicodeDecodeError, IndexError, ValueError)}
    exec(compile(source, f"<cdr decoder of {type_name}>", "exec"), namespace)  # noqa: S102 - code we generate
    return namespace["read"]


def _function(type_name: str) -> str:
    return "decode_" + type_name.replace("/", "_")


class _Generator:
    """Python source of one decoding function per type (``decode_pkg_msg_Type(b, p) -> (record, p)``).

    A nested message field is decoded inline, and a run of primitive fields whose alignment is
    known from the first one's (``uint32 episode, uint32 step``; a ``Point``'s three ``float64``)
    is read by one ``unpack_from``.
    """

    def __init__(self, types: dict[str, list]):
        self.types = types
        self.done: set[str] = set()
        self.lines: list[str] = []
        self.serial = 0

    def _type(self, name: str) -> None:
        if name in self.done:
            return
        self.done.add(name)
        if name not in self.types:
            raise _Unsupported(name)
        for _, (kind, desc) in self.types[name]:  # the types it uses first (records and loop bodies)
            for nested in _nested_names(kind, desc):
                self._type(nested)
        self.lines.append(f"{_record(name)} = namedtuple({name.rsplit('/', 1)[-1]!r}, "
                          f"{[field for field, _ in self.types[name]]!r}, rename=True)")
        ops: list[tuple] = []
        result = self._message(name, ops)
        self.lines += [f"def {_function(name)}(b, p):", *_emit(ops, "    "), f"    return {result}, p"]

    def reader(self, root: str) -> str:
        """The entry point ``read(data) -> record`` (the root decoded inline, errors as CdrError)."""
        self._type(root)
        ops: list[tuple] = []
        result = self._message(root, ops)
        return "\n".join([
            *self.lines, "def read(b):", "    if b[0] != 0 or b[1] != 1:",
            "        raise CdrError(f'not little-endian CDR (encapsulation {bytes(b[:2]).hex()})')",
            "    try:", "        p = 4", *_emit(ops, "        "), f"        return {result}",
            "    except ERRORS as err:",
            f"        raise CdrError(f'not a {root} message ({{type(err).__name__}}: {{err}})') from None", ""])

    def _var(self) -> str:
        self.serial += 1
        return f"v{self.serial}"

    def _message(self, name: str, ops: list[tuple]) -> str:
        """Append the operations that decode message ``name`` inline; the variable of its record."""
        values = [self._field(kind, desc, ops) for _, (kind, desc) in self.types[name]]
        var = self._var()
        ops.append(("line", f"{var} = {_record(name)}({', '.join(values)})"))
        return var

    def _field(self, kind: int, desc, ops: list[tuple]) -> str:
        if kind == _NAME:
            return self._message(desc, ops)
        var = self._var()
        if kind == _BASE:
            type_name = desc[0]
            if type_name == "string":
                ops.append(("align", 4))
                ops.append(("line", f"n{var}, = unpack_from('<I', b, p)\n"
                                    f"if p + 4 + n{var} > len(b): raise ValueError('a string past the end')\n"
                                    f"{var} = b[p + 4:p + 3 + n{var}].decode() if n{var} else ''\n"
                                    f"p += 4 + n{var}"))
            elif type_name in PRIMITIVES:
                ops.append(("primitive", var, *PRIMITIVES[type_name]))
            else:
                raise _Unsupported(type_name)
            return var
        (item_kind, item_desc), count = desc
        if kind == _SEQUENCE:
            ops.append(("align", 4))
            ops.append(("line", f"n{var}, = unpack_from('<I', b, p)\np += 4"))
            count = f"n{var}"
        if item_kind == _BASE and item_desc[0] in PRIMITIVES:
            code, size = PRIMITIVES[item_desc[0]]
            ops.append(("align", size))
            if code == "B":
                ops.append(("line", f"{var} = b[p:p + {count}]\n"
                                    f"if len({var}) != {count}: raise ValueError('a sequence past the end')"))
            else:
                ops.append(("line", f"{var} = list(unpack_from('<%d{code}' % {count}, b, p))"))
            ops.append(("line", f"p += {count} * {size}"))
            return var
        body: list[tuple] = []
        item = self._field(item_kind, item_desc, body) if item_kind != _NAME else None
        if item_kind == _NAME:
            loop = [f"{var} = []", f"for _ in range({count}):", f"    i{var}, p = {_function(item_desc)}(b, p)",
                    f"    {var}.append(i{var})"]
        else:
            loop = [f"{var} = []", f"for _ in range({count}):", *_emit(body, "    "), f"    {var}.append({item})"]
        ops.append(("line", "\n".join(loop)))
        return var


def _emit(ops: list[tuple], indent: str) -> list[str]:
    """Source lines of ``ops``: runs of primitives with a known alignment read by one ``unpack_from``."""
    out: list[str] = []
    group: list[tuple[str, str, int]] = []   # (variable, struct code, size) of the run being read
    deferred: list[str] = []                 # record constructions waiting for the run

    def flush() -> None:
        if group:
            size = group[0][2]
            if size > 1:
                out.append(f"{indent}p += -(p - 4) % {size}")
            names = ", ".join(v for v, _, _ in group)
            total = sum(s for _, _, s in group)
            out.append(f"{indent}{names}, = unpack_from('<{''.join(c for _, c, _ in group)}', b, p)")
            out.append(f"{indent}p += {total}")
            group.clear()
        out.extend(deferred)
        deferred.clear()

    for op in ops:
        if op[0] == "primitive":
            _, var, code, size = op
            offset = sum(s for _, _, s in group)
            if group and size <= group[0][2] and offset % size == 0:
                group.append((var, code, size))
            else:
                flush()
                group.append((var, code, size))
        elif op[0] == "line" and " = R_" in op[1] and group:  # a record of values still being read
            deferred.append(indent + op[1])
        else:
            flush()
            if op[0] == "align":
                if op[1] > 1:
                    out.append(f"{indent}p += -(p - 4) % {op[1]}")
            else:
                out += [indent + line for line in op[1].split("\n")]
    flush()
    return out


def _record(type_name: str) -> str:
    return "R_" + _function(type_name)


def _nested_names(kind: int, desc) -> list[str]:
    if kind == _NAME:
        return [desc]
    if kind in (_ARRAY, _SEQUENCE):
        return _nested_names(*desc[0])
    return []
