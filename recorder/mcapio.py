"""Sequential scanning of MCAP files, tolerant of the truncated ends a crash leaves.

Why not only ``mcap.reader``? Its seeking reader needs the summary at the end of the file, which a
killed recorder never writes; its non-seeking reader in log-time order buffers everything and then
discards it all on the final ``EndOfFile`` (see /work/shared/MEASURED.md); and its stream reader builds
a Python object per message and per message-index entry, and does not say where the intact part ends.
This module walks the record framing (opcode, length, body) itself, which is what both reading a
truncated session and recovering one need:

* it stops at the first record that runs past the end of the file or has an impossible opcode, and
  reports the offset, so ``recover`` can say how many bytes at the end were garbage;
* it decompresses each chunk, checks its CRC and hands out its messages as plain tuples, one list per
  chunk, so a reader can decode a topic's messages in bulk (numpy) instead of one by one;
* records other than messages are parsed with mcap's own record classes, so their layout is the
  library's, not a second copy of the spec.

Nothing here knows about followme topics; this is MCAP only.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO, Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Metadata, Schema

from recorder.errors import CorruptSessionError, NotMcapError, TruncatedSessionError

try:
    import lz4.frame as lz4_frame  # type: ignore[import-untyped]  # optional, as in mcap itself
except ImportError:  # pragma: no cover - lz4 is present wherever mcap's extras are
    lz4_frame = None

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size  # 22
_OP_MESSAGE = int(Opcode.MESSAGE)  # a plain int: comparing with an IntEnum member is slower in a hot loop
_FOOTER_SIZE = 9 + 20
_SKIPPED = frozenset(
    {
        Opcode.MESSAGE_INDEX,
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT_INDEX,
        Opcode.METADATA_INDEX,
        Opcode.STATISTICS,
        Opcode.SUMMARY_OFFSET,
    }
)

MessageTuple = tuple[int, int, int, int, bytes]
"""``(channel_id, sequence, log_time, publish_time, data)`` of one MCAP message record."""


@dataclass(slots=True)
class MessageBatch:
    """The messages of one chunk (or one unchunked message record), in file order."""

    messages: list[MessageTuple]


Groups = dict[int, tuple[list[int], list[bytes]]]
"""channel id → (log times, message data), in file order within each channel."""


@dataclass(slots=True)
class ChannelGroups:
    """The messages of one chunk grouped by channel: what a columnar reader wants, without a tuple per
    message (the reader extends its per-topic lists with each group in one C-level call)."""

    groups: Groups


ScanItem = Header | Schema | Channel | Metadata | Attachment | MessageBatch | ChannelGroups


@dataclass(slots=True)
class ScanState:
    """How far a scan got. Filled in as the scan runs; final once the iterator is exhausted."""

    file_size: int
    end_offset: int = 0
    """Offset just past the last record that was used (the data section's end for an intact file)."""
    complete: bool = False
    """The data section ended properly (a DataEnd or Footer record was reached)."""
    reason: str = ""
    """Why the scan stopped early; empty when ``complete``."""
    skipped_chunks: list[tuple[int, str]] = field(default_factory=list)
    """``(offset, cause)`` of chunks left out because their content was damaged."""

    @property
    def garbage_bytes(self) -> int:
        """Bytes after the intact part that could not be used (0 for an intact file)."""
        return 0 if self.complete else self.file_size - self.end_offset


def check_magic(path: str | os.PathLike[str], stream: IO[bytes]) -> None:
    """Raise :class:`NotMcapError` or :class:`TruncatedSessionError` unless ``stream`` starts with MCAP."""
    head = stream.read(len(MAGIC))
    if not head:
        raise NotMcapError(path, "the file is empty (0 bytes); nothing was ever written to it")
    if head != MAGIC:
        if MAGIC.startswith(head):
            raise TruncatedSessionError(path, f"the file ends after {len(head)} bytes, inside the MCAP magic")
        raise NotMcapError(path, f"not an MCAP file: it starts with {head!r}, not the MCAP magic {MAGIC!r}")


def has_footer(stream: IO[bytes]) -> bool:
    """True when the file ends with a Footer record and the closing magic (it was closed properly)."""
    size = stream.seek(0, io.SEEK_END)
    if size < 2 * len(MAGIC) + _FOOTER_SIZE:
        return False
    stream.seek(size - len(MAGIC) - _FOOTER_SIZE)
    tail = stream.read(len(MAGIC) + _FOOTER_SIZE)
    opcode, length = _RECORD_HEAD.unpack_from(tail, 0)
    return tail.endswith(MAGIC) and opcode == Opcode.FOOTER and length == 20


def parse_record(cls: Any, body: bytes) -> Any:
    """Parse one record body with mcap's record class ``cls`` (``Schema``, ``Channel``, ...)."""
    return cls.read(ReadDataStream(io.BytesIO(body)))


def decompress_chunk(chunk: Chunk) -> bytes:
    """The uncompressed records of ``chunk``, CRC-checked. Raises ``ValueError`` on any damage."""
    if chunk.compression == "zstd":
        data: bytes = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == "lz4":
        if lz4_frame is None:
            raise ValueError("the chunk is lz4-compressed and the lz4 package is not installed")
        data = lz4_frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk inflates to {len(data)} bytes, its header says {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _overrun(data: bytes, pos: int) -> ValueError:
    """The error for a chunk record at ``pos`` that does not fit in the chunk."""
    if pos + 9 > len(data):
        return ValueError(f"chunk ends inside a record header at chunk offset {pos}")
    opcode, length = _RECORD_HEAD.unpack_from(data, pos)
    if opcode == Opcode.MESSAGE and length < _MESSAGE_HEAD_SIZE:
        return ValueError(f"message record at chunk offset {pos} is only {length} bytes")
    return ValueError(
        f"record at chunk offset {pos} runs {pos + 9 + length - len(data)} bytes past the chunk"
    )


def _definition(opcode: int, data: bytes, body: int, end: int, defs: list[ScanItem]) -> None:
    if opcode == Opcode.SCHEMA:
        defs.append(parse_record(Schema, data[body:end]))
    elif opcode == Opcode.CHANNEL:
        defs.append(parse_record(Channel, data[body:end]))


# The two loops below are the hot path of reading (one iteration per message), so the record framing
# is inlined in each rather than factored into a helper: a Python call per message costs ~30 % here.


def split_chunk(data: bytes, defs: list[ScanItem]) -> list[MessageTuple]:
    """Split uncompressed chunk records into messages; schema and channel records go to ``defs``."""
    messages: list[MessageTuple] = []
    append = messages.append
    unpack_record, unpack_message = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    pos, size = 0, len(data)
    while pos < size:
        if pos + 9 > size:
            raise _overrun(data, pos)
        opcode, length = unpack_record(data, pos)
        body = pos + 9
        end = body + length
        if end > size or (opcode == _OP_MESSAGE and length < _MESSAGE_HEAD_SIZE):
            raise _overrun(data, pos)
        if opcode == _OP_MESSAGE:
            channel_id, sequence, log_time, publish_time = unpack_message(data, body)
            append((channel_id, sequence, log_time, publish_time, data[body + _MESSAGE_HEAD_SIZE : end]))
        else:
            _definition(opcode, data, body, end, defs)
        pos = end
    return messages


def group_chunk(data: bytes, defs: list[ScanItem]) -> Groups:
    """Like :func:`split_chunk`, but messages grouped by channel (log times and data only)."""
    groups: Groups = {}
    get = groups.get
    unpack_record, unpack_message = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    pos, size = 0, len(data)
    while pos < size:
        if pos + 9 > size:
            raise _overrun(data, pos)
        opcode, length = unpack_record(data, pos)
        body = pos + 9
        end = body + length
        if end > size or (opcode == _OP_MESSAGE and length < _MESSAGE_HEAD_SIZE):
            raise _overrun(data, pos)
        if opcode == _OP_MESSAGE:
            channel_id, _, log_time, _ = unpack_message(data, body)
            lists = get(channel_id)
            if lists is None:
                lists = groups[channel_id] = ([], [])
            lists[0].append(log_time)
            lists[1].append(data[body + _MESSAGE_HEAD_SIZE : end])
        else:
            _definition(opcode, data, body, end, defs)
        pos = end
    return groups


class McapScanner:
    """Iterate over an MCAP file's records in file order, stopping cleanly where the file is damaged.

    Yields mcap ``Header``, ``Schema``, ``Channel``, ``Metadata`` and ``Attachment`` records and one
    :class:`MessageBatch` per chunk. A chunk's schema and channel records are yielded before its
    messages. Index and summary records are skipped. After the iteration :attr:`state` says whether
    the data section was complete and, if not, where and why the scan stopped.

    ``strict``: raise :class:`CorruptSessionError` on a damaged chunk instead of skipping it.
    ``attachments``: parse attachment records (their data can be large); otherwise they are skipped.
    ``grouped``: yield :class:`ChannelGroups` instead of :class:`MessageBatch` (for columnar readers).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        strict: bool = True,
        attachments: bool = True,
        grouped: bool = False,
    ) -> None:
        self.path = os.fspath(path)
        self.strict = strict
        self.attachments = attachments
        self.grouped = grouped
        self.state = ScanState(file_size=os.path.getsize(self.path))

    def __iter__(self) -> Iterator[ScanItem]:
        with open(self.path, "rb") as stream:
            check_magic(self.path, stream)
            yield from self._records(stream)

    def _records(self, stream: IO[bytes]) -> Iterator[ScanItem]:
        state = self.state
        pos = state.end_offset = len(MAGIC)
        size = state.file_size
        while True:
            head = stream.read(9)
            if len(head) < 9:
                state.reason = (
                    f"the file ends at byte {size}, {len(head)} bytes into a record header"
                    if head
                    else f"the file ends at byte {size} without a Footer record"
                )
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode == 0:
                state.reason = f"invalid opcode 0x00 at byte {pos} (zero-filled or overwritten data)"
                return
            end = pos + 9 + length
            if end > size:
                name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else f"0x{opcode:02x}"
                state.reason = f"{name} record at byte {pos} is cut off: it needs {end - size} bytes more"
                return
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                state.end_offset, state.complete = end, True
                return
            if opcode in _SKIPPED or (opcode == Opcode.ATTACHMENT and not self.attachments):
                stream.seek(length, io.SEEK_CUR)
            else:
                body = stream.read(length)
                yield from self._items(opcode, body, pos)
            pos = state.end_offset = end

    def _items(self, opcode: int, body: bytes, pos: int) -> Iterator[ScanItem]:
        if opcode == Opcode.CHUNK:
            defs: list[ScanItem] = []
            batch: MessageBatch | ChannelGroups
            try:
                data = decompress_chunk(parse_record(Chunk, body))
                batch = (
                    ChannelGroups(group_chunk(data, defs))
                    if self.grouped
                    else MessageBatch(split_chunk(data, defs))
                )
            except Exception as exc:  # any damage inside one chunk: zstd, lz4, CRC, framing
                if self.strict:
                    raise CorruptSessionError(self.path, f"chunk at byte {pos} is damaged: {exc}") from exc
                self.state.skipped_chunks.append((pos, str(exc)))
                return
            yield from defs
            yield batch
        elif opcode == Opcode.MESSAGE:
            if len(body) < _MESSAGE_HEAD_SIZE:
                if self.strict:
                    raise CorruptSessionError(
                        self.path, f"message record at byte {pos} is only {len(body)} bytes"
                    )
                return
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
            data = body[_MESSAGE_HEAD_SIZE:]
            if self.grouped:
                yield ChannelGroups({channel_id: ([log_time], [data])})
            else:
                yield MessageBatch([(channel_id, sequence, log_time, publish_time, data)])
        elif opcode == Opcode.HEADER:
            yield parse_record(Header, body)
        elif opcode == Opcode.SCHEMA:
            yield parse_record(Schema, body)
        elif opcode == Opcode.CHANNEL:
            yield parse_record(Channel, body)
        elif opcode == Opcode.METADATA:
            yield parse_record(Metadata, body)
        elif opcode == Opcode.ATTACHMENT:
            yield parse_record(Attachment, body)
        # any other opcode (reserved or private, >= 0x80) is skipped, as the MCAP spec asks


__all__ = [
    "MAGIC",
    "ChannelGroups",
    "Groups",
    "McapScanner",
    "MessageBatch",
    "MessageTuple",
    "ScanItem",
    "ScanState",
    "check_magic",
    "decompress_chunk",
    "group_chunk",
    "has_footer",
    "parse_record",
    "split_chunk",
]
