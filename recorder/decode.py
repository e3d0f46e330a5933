"""Bulk decoding of CDR messages into numpy columns, with rosbags as the reference and the fallback.

Decoding a 90,000-tick session message by message with rosbags' ``deserialize_cdr`` costs several
seconds (~150k messages/s for ~700k messages). But every followme topic except the events has a fixed
size: its only variable part is the header's ``frame_id``, which is the same on every message of a
topic. So the bytes of all messages of a topic can be viewed as one numpy structured array whose field
offsets follow the CDR rules (each primitive aligned to its own size, counted from the end of the
4-byte encapsulation header; a string is a uint32 length, the bytes and a NUL).

The layout is computed from the type's definition in the rosbags typestore and the first message's
string contents, and then *checked* against every message: same length, little-endian CDR, identical
bytes in every string. Any mismatch (another writer, a different frame per message) falls back to
rosbags per message. The tests compare both paths on real files, field by field.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

_PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("u1", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "uint8": ("u1", 1),
    "int8": ("i1", 1),
    "uint16": ("<u2", 2),
    "int16": ("<i2", 2),
    "uint32": ("<u4", 4),
    "int32": ("<i4", 4),
    "uint64": ("<u8", 8),
    "int64": ("<i8", 8),
    "float32": ("<f4", 4),
    "float64": ("<f8", 8),
}
_CDR_LE = b"\x00\x01"


@dataclass(frozen=True, slots=True)
class FixedLayout:
    """Where each primitive field lives in every message of a topic (offsets include the 4-byte header)."""

    size: int
    fields: dict[str, tuple[int, str]]
    """dotted field path → (offset, numpy dtype string)"""
    strings: dict[str, tuple[int, bytes]]
    """dotted string path → (offset of its length prefix, the exact bytes from the prefix to the NUL)"""

    def dtype(self) -> np.dtype[Any]:
        names = list(self.fields)
        return np.dtype(
            {
                "names": names,
                "formats": [self.fields[n][1] for n in names],
                "offsets": [self.fields[n][0] for n in names],
                "itemsize": self.size,
            }
        )


def fixed_layout(store: Typestore, msgtype: str, sample: bytes) -> FixedLayout | None:
    """The layout of ``msgtype`` whose strings hold what ``sample`` holds; ``None`` if not fixed-size.

    Sequences and arrays make a type variable-size here (none of the per-tick topics has one).
    """
    if len(sample) < 4 or sample[:2] != _CDR_LE:
        return None
    fields: dict[str, tuple[int, str]] = {}
    strings: dict[str, tuple[int, bytes]] = {}

    def walk(typename: str, prefix: str, pos: int) -> int | None:
        for name, desc in store.fielddefs[typename][1]:
            path = f"{prefix}{name}"
            kind, arg = cast("tuple[int, Any]", desc)
            if kind == Nodetype.NAME:
                end = walk(arg, f"{path}.", pos)
                if end is None:
                    return None
                pos = end
            elif kind == Nodetype.BASE and arg[0] == "string":
                pos += -pos % 4
                if 4 + pos + 4 > len(sample):
                    return None
                (length,) = struct.unpack_from("<I", sample, 4 + pos)
                end = pos + 4 + length
                if 4 + end > len(sample):
                    return None
                strings[path] = (4 + pos, sample[4 + pos : 4 + end])
                pos = end
            elif kind == Nodetype.BASE and arg[0] in _PRIMITIVES:
                dtype, width = _PRIMITIVES[arg[0]]
                pos += -pos % width
                fields[path] = (4 + pos, dtype)
                pos += width
            else:
                return None
        return pos

    end = walk(msgtype, "", 0)
    if end is None or 4 + end != len(sample):
        return None
    return FixedLayout(4 + end, fields, strings)


def _numpy_columns(
    layout: FixedLayout, datas: Sequence[bytes], wanted: Mapping[str, str]
) -> dict[str, npt.NDArray[Any]] | None:
    """Decode via the layout, or ``None`` when any message does not match it exactly."""
    size = layout.size
    if set(map(len, datas)) != {size}:
        return None
    raw = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), size)
    if not (raw[:, :2] == np.frombuffer(_CDR_LE, np.uint8)).all():
        return None
    for offset, expected in layout.strings.values():
        if not (raw[:, offset : offset + len(expected)] == np.frombuffer(expected, np.uint8)).all():
            return None
    records = raw.reshape(-1).view(layout.dtype())
    return {column: np.array(records[path]) for column, path in wanted.items()}


def _rosbags_columns(
    store: Typestore, msgtype: str, datas: Sequence[bytes], wanted: Mapping[str, str]
) -> dict[str, npt.NDArray[Any]]:
    getters: dict[str, Callable[[Any], Any]] = {
        column: operator.attrgetter(path) for column, path in wanted.items()
    }
    values: dict[str, list[Any]] = {column: [] for column in wanted}
    deserialize = store.deserialize_cdr
    for data in datas:
        msg = deserialize(data, msgtype)
        for column, get in getters.items():
            values[column].append(get(msg))
    return {column: _array(vals) for column, vals in values.items()}


def _array(values: list[Any]) -> npt.NDArray[Any]:
    # strings as objects: a fixed-width numpy string dtype would truncate longer strings appended later
    if values and isinstance(values[0], str):
        return np.array(values, dtype=object)
    return np.array(values)


def decode_columns(
    store: Typestore,
    msgtype: str,
    datas: Sequence[bytes],
    wanted: Mapping[str, str],
    *,
    use_numpy: bool = True,
) -> dict[str, npt.NDArray[Any]]:
    """Decode messages of ``msgtype`` into one array per ``wanted`` column (column → dotted field path).

    Uses the numpy layout when every message matches it, rosbags otherwise (``use_numpy=False``
    forces rosbags; the tests use it as the reference). Bools come back as ``uint8`` from numpy and
    ``bool`` from rosbags; callers cast.
    """
    if not datas:
        return {column: np.empty(0) for column in wanted}
    if use_numpy:
        layout = fixed_layout(store, msgtype, datas[0])
        if layout is not None and all(path in layout.fields for path in wanted.values()):
            columns = _numpy_columns(layout, datas, wanted)
            if columns is not None:
                return columns
    return _rosbags_columns(store, msgtype, datas, wanted)


__all__ = ["FixedLayout", "decode_columns", "fixed_layout"]
