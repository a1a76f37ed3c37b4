"""Finding a recording's records: from its summary when the file is complete, else by walking
it and keeping every complete, intact chunk (a writer killed before closing).
"""

from __future__ import annotations

import heapq
import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Final

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from capture.recording.format import FOOTER_RECORD_SIZE, MCAP_MAGIC, METADATA_NAME, RECORD_PREFIX

# What reading a damaged file can raise from mcap, struct, lz4, numpy or the OS.
READ_ERRORS: Final = (
    McapError,
    struct.error,
    ValueError,
    RuntimeError,
    EOFError,
    KeyError,
    OSError,
    UnicodeDecodeError,
)


@dataclass(frozen=True)
class ChunkRef:
    offset: int  # of the chunk record's opcode byte
    start_ns: int
    end_ns: int
    channel_ids: frozenset[int]


@dataclass
class FileIndex:
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    counts: dict[int, int] | None
    metadata: dict[str, str]
    chunks: list[ChunkRef] | None  # set only for a truncated file, read without its summary


def is_complete(f: IO[bytes], size: int) -> bool:
    """Whether the file ends the way a finished MCAP file ends (footer, then magic)."""
    if size < 2 * len(MCAP_MAGIC) + FOOTER_RECORD_SIZE:
        return False
    f.seek(size - len(MCAP_MAGIC) - FOOTER_RECORD_SIZE)
    tail = f.read(FOOTER_RECORD_SIZE + len(MCAP_MAGIC))
    return tail[0] == Opcode.FOOTER and tail[-len(MCAP_MAGIC) :] == MCAP_MAGIC


def index_from_summary(f: IO[bytes]) -> FileIndex | None:
    reader = make_reader(f)
    summary = reader.get_summary()
    if summary is None:
        return None
    metadata: dict[str, str] = {}
    for record in reader.iter_metadata():
        if record.name == METADATA_NAME:
            metadata = dict(record.metadata)
    stats = summary.statistics
    counts = None if stats is None else dict(stats.channel_message_counts)
    return FileIndex(dict(summary.schemas), dict(summary.channels), counts, metadata, None)


def scan(f: IO[bytes], size: int) -> tuple[FileIndex, str]:
    """Walk a file without its summary, keeping every complete and intact chunk."""
    index = FileIndex({}, {}, {}, {}, [])
    pos = len(MCAP_MAGIC)
    stop = "it ends inside a record"
    while pos + RECORD_PREFIX.size <= size:
        f.seek(pos)
        opcode, length = RECORD_PREFIX.unpack(f.read(RECORD_PREFIX.size))
        end = pos + RECORD_PREFIX.size + length
        if end > size:
            break
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            stop = "its index is missing or damaged"
            break
        if opcode in (Opcode.CHUNK, Opcode.METADATA, Opcode.SCHEMA, Opcode.CHANNEL):
            try:
                _scan_record(index, opcode, f.read(length), pos)
            except READ_ERRORS:
                stop = f"a damaged record at byte {pos}"
                break
        pos = end
    return index, stop


def _scan_record(index: FileIndex, opcode: int, body: bytes, pos: int) -> None:
    assert index.counts is not None and index.chunks is not None
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.METADATA:
        record = Metadata.read(stream)
        if record.name == METADATA_NAME:
            index.metadata = dict(record.metadata)
        return
    if opcode == Opcode.SCHEMA:
        schema = Schema.read(stream)
        index.schemas[schema.id] = schema
        return
    if opcode == Opcode.CHANNEL:
        channel = Channel.read(stream)
        index.channels[channel.id] = channel
        return
    chunk = Chunk.read(stream)
    records = breakup_chunk(chunk, validate_crc=True)
    ids = set()
    for r in records:
        if isinstance(r, Schema):
            index.schemas[r.id] = r
        elif isinstance(r, Channel):
            index.channels[r.id] = r
        elif isinstance(r, Message):
            index.counts[r.channel_id] = index.counts.get(r.channel_id, 0) + 1
            ids.add(r.channel_id)
    if ids:
        index.chunks.append(
            ChunkRef(pos, chunk.message_start_time, chunk.message_end_time, frozenset(ids))
        )


def scanned_messages(
    f: IO[bytes], chunks: list[ChunkRef], channel_ids: set[int]
) -> Iterator[Message]:
    """Messages of the given channels from scanned chunks, merged in log-time order."""
    todo = sorted(
        (c for c in chunks if c.channel_ids & channel_ids), key=lambda c: (c.start_ns, c.offset)
    )
    heap: list[tuple[int, int, int, Message]] = []
    next_chunk = 0
    while next_chunk < len(todo) or heap:
        if next_chunk < len(todo) and (not heap or todo[next_chunk].start_ns <= heap[0][0]):
            ref = todo[next_chunk]
            next_chunk += 1
            f.seek(ref.offset + RECORD_PREFIX.size)
            chunk = Chunk.read(ReadDataStream(f))
            for i, r in enumerate(breakup_chunk(chunk)):
                if isinstance(r, Message) and r.channel_id in channel_ids:
                    heapq.heappush(heap, (r.log_time, ref.offset, i, r))
        else:
            yield heapq.heappop(heap)[3]
