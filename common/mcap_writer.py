"""A chunked MCAP writer for many small messages: the bytes ``mcap.writer.Writer`` writes,
at a fraction of its cost per message.

docs/decisions.md, Recording and replay ("The recorder packs MCAP message records
itself"). mcap's Writer builds each message record with a dataclass and a dozen
Python-level writes into a BytesIO (~4 µs a message on a quiet host), more than the
recorder's validation; here a message is one ``struct.pack`` of its 31-byte record
header, kept with its payload in a list until the chunk is closed, and the chunk's
message indexes are packed in one call per channel. Every other record (header, schemas,
channels, chunk, chunk index, statistics, metadata, summary offsets, footer) is written
by mcap's own record classes, in the order mcap's Writer writes them, so that for the
same calls and zstd level the file is byte for byte the one mcap's Writer makes (zstd
chunks, every index, repeated schemas and channels, statistics, summary offsets, CRCs on
chunks and the summary; ``tests/common/test_recording.py`` compares them).

Chunks close only at :meth:`ChunkedWriter.flush` (the caller decides on size and age);
like mcap's ``Writer(chunk_size=...)`` with a size it never reaches. One thread writes.
"""

from __future__ import annotations

import struct
import zlib
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

# zstd level 1, not mcap's 3: the same ratio on recorded sessions (1.9 and 2.2 on a demo
# and an experiment's recording) at 1.5x the speed (~380 vs 250 MB/s: 2.2 vs 3.4 µs per
# slave/state); docs/decisions.md, Recording and replay
ZSTD_LEVEL = 1
_MESSAGE = struct.Struct("<BQHIQQ").pack  # opcode, record length, channel, sequence, log_time, publish_time
_MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # [bytes] a message record before its data
_MESSAGE_OP = int(Opcode.MESSAGE)
_INDEX_OP = int(Opcode.MESSAGE_INDEX)


def _record(rec: McapRecord) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


class ChunkedWriter:
    """Writes an MCAP file to ``stream`` (a new, empty binary stream): :meth:`add_message`,
    :meth:`flush` to close a chunk, :meth:`finish` for the summary. Not thread-safe."""

    def __init__(
        self, stream: IO[bytes], *, profile: str = "", library: str = "", zstd_level: int = ZSTD_LEVEL
    ) -> None:
        self._stream = stream
        self._pos = 0  # [bytes] written to the stream (its tell() for a new file)
        self._zstd = zstandard.ZstdCompressor(level=zstd_level)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}  # messages per channel, in order of each one's first message
        self.message_count = 0
        self._start = 0  # [ns] first and last log_time of the file
        self._end = 0
        # the open chunk: records (each message as header + data), their size, and per
        # channel the flat index [log_time, offset, log_time, offset, ...]
        self._parts: list[bytes] = []
        self.pending_bytes = 0  # [bytes] uncompressed size of the open chunk
        self.pending = 0  # messages in the open chunk
        self._index: dict[int, list[int]] = {}
        self._write(MCAP0_MAGIC + _record(Header(profile, library)))

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)

    def _to_chunk(self, data: bytes) -> None:
        self._parts.append(data)
        self.pending_bytes += len(data)

    # -- records ----------------------------------------------------------------------
    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._to_chunk(_record(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels.append(channel)
        self._to_chunk(_record(channel))
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        """One message into the open chunk (``sequence`` < 2**32; times >= 0 [ns])."""
        offset = self.pending_bytes
        ix = self._index.get(channel_id)
        if ix is None:
            ix = self._index[channel_id] = []
        ix += (log_time, offset)
        self._parts += (_MESSAGE(_MESSAGE_OP, 22 + len(data), channel_id, sequence, log_time, publish_time), data)
        self.pending_bytes = offset + _MESSAGE_HEAD + len(data)
        self.pending += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record, written at once (before the open chunk, as mcap's Writer does)."""
        rec = _record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(rec), name=name))
        self._write(rec)

    # -- chunks -----------------------------------------------------------------------
    def _close_chunk(self) -> None:
        if not self.pending:  # schemas and channels alone wait for the next message, as in mcap
            return
        data = b"".join(self._parts)
        compressed = self._zstd.compress(data)
        index = self._index
        start = min(min(ix[0::2]) for ix in index.values())
        end = max(max(ix[0::2]) for ix in index.values())
        chunk = _record(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(data),
                uncompressed_size=len(data),
            )
        )
        chunk_start = self._pos
        self._write(chunk)
        offsets: dict[int, int] = {}
        indexes = []
        at = self._pos
        for cid, ix in index.items():
            offsets[cid] = at
            n = len(ix)
            rec = struct.pack(f"<BQHI{n}Q", _INDEX_OP, 6 + 8 * n, cid, 8 * n, *ix)
            indexes.append(rec)
            at += len(rec)
            self._counts[cid] = self._counts.get(cid, 0) + n // 2
        self._write(b"".join(indexes))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk),
                message_index_offsets=offsets,
                message_index_length=at - chunk_start - len(chunk),
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._start = start if not self.message_count else min(self._start, start)
        self._end = max(self._end, end)
        self.message_count += self.pending
        self._parts, self._index, self.pending_bytes, self.pending = [], {}, 0, 0

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, data end, summary and footer; the stream is left open."""
        self._close_chunk()
        self._write(_record(DataEnd(0)))
        summary_start = self._pos
        groups: list[tuple[Opcode, list[McapRecord]]] = [
            (Opcode.SCHEMA, list(self._schemas)),
            (Opcode.CHANNEL, list(self._channels)),
            (
                Opcode.STATISTICS,
                [
                    Statistics(
                        attachment_count=0,
                        channel_count=len(self._channels),
                        channel_message_counts=self._counts,
                        chunk_count=len(self._chunk_indexes),
                        message_count=self.message_count,
                        message_end_time=self._end,
                        message_start_time=self._start,
                        metadata_count=len(self._metadata_indexes),
                        schema_count=len(self._schemas),
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, list(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, list(self._metadata_indexes)),
        ]
        summary = RecordBuilder()
        offsets = []
        for opcode, records in groups:
            group_start = summary.count
            for rec in records:
                rec.write(summary)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + group_start,
                    group_length=summary.count - group_start,
                )
            )
        offsets_start = summary_start + summary.count
        for off in offsets:
            off.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start), zlib.crc32(data))
        footer = _record(Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc))
        self._write(data + footer + MCAP0_MAGIC)
        self._stream.flush()
