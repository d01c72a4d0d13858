"""An MCAP file written whole, its long runs of same-width messages built as numpy records.

mcap's own ``Writer`` handles one message at a time in Python, about 5.5 us a message, and a
mission file holds tens of thousands of poses and transforms: that was most of the trajectory
stage's time. A mission file is known whole before it is written, and its pose messages can all
be given one width (JSON allows blanks between tokens), so here the Message and Message Index
records of a run of messages are numpy arrays turned into bytes at once. Every other record
(header, schemas, channels, single messages, chunks, metadata, attachments, statistics, the
indexes, summary offsets, footer) is serialised by mcap's own record classes.

The layout is the one the MCAP specification gives and mcap's ``Writer`` writes: magic, header,
schemas and channels, chunks (zstd) each followed by its message indexes, metadata and
attachments, data end (CRC of everything before it); then the summary (schemas, channels,
statistics, chunk, attachment and metadata indexes), the summary offsets, the footer (CRC of the
summary) and the magic again. tests/test_mcap_file.py reads files back with mcap's reader and
compares them with the same messages written by mcap's ``Writer``.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import numpy as np

from covcli._arrays import unique

#: Uncompressed bytes of messages per chunk (mcap's Writer default).
CHUNK_SIZE = 1024 * 1024

_BLANK = ord(" ")
_MAGIC = b"\x89MCAP0\r\n"


def fixed_numbers(values: np.ndarray, decimals: int) -> np.ndarray:
    """JSON numbers, one row of ASCII bytes each, all of one width: ``values`` rounded to
    ``decimals`` places (no point when 0), right-aligned with blanks before them (leading zeros
    are not allowed in JSON, blanks between tokens are)."""
    scaled = np.round(np.asarray(values, dtype=np.float64) * 10.0**decimals)
    if not np.all(np.isfinite(scaled)) or np.any(np.abs(scaled) >= 2.0**62):
        raise ValueError("a number too large (or not finite) for a fixed-width JSON field")
    digits_value = np.abs(scaled).astype(np.int64)
    negative = (scaled < 0) & (digits_value > 0)  # -0.0 is written 0.0
    biggest = int(digits_value.max()) if len(digits_value) else 0
    n_digits = max(len(str(biggest)), decimals + 1)  # at least one digit before the point
    width = n_digits + (1 if decimals else 0) + 1  # the point, the sign
    out = np.full((len(digits_value), width), _BLANK, dtype=np.uint8)
    rest = digits_value.copy()
    # digits from the right; a column left of the units digit shows only while digits remain
    col = width - 1
    for place in range(n_digits):
        if decimals and place == decimals:
            out[:, col] = ord(".")
            col -= 1
        digit = (rest % 10).astype(np.uint8) + ord("0")
        shown = (rest > 0) | (place <= decimals)
        out[:, col] = np.where(shown, digit, _BLANK)
        rest //= 10
        col -= 1
    # the sign goes just left of the first digit shown
    first = np.argmax(out != _BLANK, axis=1)
    rows = np.flatnonzero(negative)
    out[rows, first[rows] - 1] = ord("-")
    return out


def text_rows(parts: list, rows: int) -> np.ndarray:
    """Rows of bytes made of ``parts`` side by side: ``bytes`` (the same in every row) or uint8
    arrays with one row per message."""
    columns = []
    for part in parts:
        if isinstance(part, bytes):
            columns.append(np.broadcast_to(np.frombuffer(part, dtype=np.uint8), (rows, len(part))))
        else:
            columns.append(part)
    return np.ascontiguousarray(np.concatenate(columns, axis=1))


def pad_rows(rows: np.ndarray, width: int) -> np.ndarray:
    """``rows`` with blanks appended up to ``width`` bytes."""
    if rows.shape[1] == width:
        return rows
    out = np.full((rows.shape[0], width), _BLANK, dtype=np.uint8)
    out[:, : rows.shape[1]] = rows
    return out


class McapFile:
    """Writes one MCAP file to a seekable binary stream; call :meth:`finish` at the end.

    Schemas and channels are written before any message; :meth:`message` adds one message,
    :meth:`messages` a run of same-width ones in the order given (which should be time order)."""

    def __init__(self, stream: BinaryIO, profile: str = "", library: str = "", chunk_size: int = CHUNK_SIZE):
        from mcap.records import Header

        self._stream = stream
        self._chunk_size = chunk_size
        self._pos = 0
        self._crc = 0
        self._schemas: list = []
        self._channels: list = []
        self._chunk_indexes: list = []
        self._metadata_indexes: list = []
        self._attachment_indexes: list = []
        self._counts: dict[int, int] = {}
        self._times: list[int] = []  # first and last log time seen
        self._pending: list = []  # single messages not yet in a chunk
        self._emit(_MAGIC)
        self._emit(_record(Header(profile=profile, library=library)))

    # --------------------------------------------------------------- writing bytes and records
    def _emit(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)
        self._crc = zlib.crc32(data, self._crc)

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        from mcap.records import Schema

        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._emit(_record(schema))
        return schema.id

    def channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        from mcap.records import Channel

        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))  # fmt: skip
        self._channels.append(channel)
        self._counts[channel.id] = 0
        self._emit(_record(channel))
        return channel.id

    def message(self, channel: int, log_time: int, data: bytes, sequence: int = 0) -> None:
        from mcap.records import Message

        self._pending.append(Message(channel_id=channel, log_time=log_time, publish_time=log_time,
                                     sequence=sequence, data=data))  # fmt: skip

    def _flush_pending(self) -> None:
        if not self._pending:
            return
        body, index, offset = [], {}, 0
        for m in self._pending:
            index.setdefault(m.channel_id, []).append((m.log_time, offset))
            data = _record(m)
            body.append(data)
            offset += len(data)
            self._counts[m.channel_id] += 1
        times = [m.log_time for m in self._pending]
        self._pending = []
        self._chunk(b"".join(body), min(times), max(times),
                    {ch: np.array(pairs, dtype=np.uint64) for ch, pairs in index.items()})  # fmt: skip

    def messages(
        self, channels: np.ndarray, log_times: np.ndarray, sequences: np.ndarray, data: np.ndarray
    ) -> None:
        """A run of messages: row i of ``data`` (uint8, one width) on ``channels[i]`` at
        ``log_times[i]`` (ns, also the publish time)."""
        self._flush_pending()
        n, width = data.shape
        if n == 0:
            return
        record = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                           ("log_time", "<u8"), ("publish_time", "<u8"), ("data", "u1", (width,))])  # fmt: skip
        rows = np.empty(n, dtype=record)
        rows["opcode"] = _opcode("MESSAGE")
        rows["length"] = record.itemsize - 9  # everything after the opcode and the length
        rows["channel"] = channels
        rows["sequence"] = sequences
        rows["log_time"] = log_times
        rows["publish_time"] = log_times
        rows["data"] = data
        for channel in unique(channels).tolist():
            self._counts[int(channel)] += int(np.count_nonzero(channels == channel))
        per_chunk = max(1, self._chunk_size // record.itemsize)
        for start in range(0, n, per_chunk):
            part = rows[start : start + per_chunk]
            offsets = np.arange(len(part), dtype=np.uint64) * np.uint64(record.itemsize)
            index = {}
            for channel in unique(part["channel"]).tolist():
                mine = part["channel"] == channel
                index[int(channel)] = np.stack([part["log_time"][mine], offsets[mine]], axis=1)
            times = part["log_time"]
            self._chunk(part.tobytes(), int(times.min()), int(times.max()), index)

    def _chunk(self, body: bytes, start: int, end: int, index: dict[int, np.ndarray]) -> None:
        import zstandard
        from mcap.records import Chunk, ChunkIndex

        self._times.extend((start, end))
        packed = zstandard.compress(body)
        chunk_start = self._pos
        self._emit(_record(Chunk(compression="zstd", data=packed, message_start_time=start, message_end_time=end,
                                 uncompressed_crc=zlib.crc32(body), uncompressed_size=len(body))))  # fmt: skip
        chunk_length = self._pos - chunk_start
        index_start = self._pos
        offsets = {}
        for channel, pairs in sorted(index.items()):
            offsets[channel] = self._pos
            pairs = np.ascontiguousarray(pairs, dtype="<u8")
            size = pairs.nbytes
            self._emit(
                struct.pack("<BQHI", _opcode("MESSAGE_INDEX"), 2 + 4 + size, channel, size) + pairs.tobytes()
            )
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=self._pos - index_start,
            compression="zstd", compressed_size=len(packed), uncompressed_size=len(body),
        ))  # fmt: skip

    def metadata(self, name: str, values: dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex

        self._flush_pending()
        start = self._pos
        self._emit(_record(Metadata(name=name, metadata=dict(values))))
        self._metadata_indexes.append(MetadataIndex(offset=start, length=self._pos - start, name=name))

    def attachment(
        self, name: str, media_type: str, data: bytes, log_time: int = 0, create_time: int = 0
    ) -> None:
        from mcap.records import Attachment, AttachmentIndex

        self._flush_pending()
        start = self._pos
        self._emit(_record(Attachment(create_time=create_time, log_time=log_time, name=name,
                                      media_type=media_type, data=data)))  # fmt: skip
        self._attachment_indexes.append(AttachmentIndex(
            offset=start, length=self._pos - start, log_time=log_time, create_time=create_time,
            data_size=len(data), name=name, media_type=media_type,
        ))  # fmt: skip

    def finish(self) -> None:
        """Data end, summary, summary offsets, footer and the closing magic."""
        from mcap.records import DataEnd, Statistics, SummaryOffset

        self._flush_pending()
        self._emit(_record(DataEnd(data_section_crc=self._crc)))
        summary_start = self._pos
        statistics = Statistics(
            message_count=sum(self._counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=min(self._times, default=0), message_end_time=max(self._times, default=0),
            channel_message_counts={c: n for c, n in self._counts.items() if n},
        )  # fmt: skip
        groups = [("SCHEMA", self._schemas), ("CHANNEL", self._channels), ("STATISTICS", [statistics]),
                  ("CHUNK_INDEX", self._chunk_indexes), ("ATTACHMENT_INDEX", self._attachment_indexes),
                  ("METADATA_INDEX", self._metadata_indexes)]  # fmt: skip
        summary, offsets = [], []
        at = summary_start
        for opcode, records in groups:
            data = b"".join(_record(r) for r in records)
            offsets.append(
                SummaryOffset(group_opcode=_opcode(opcode), group_start=at, group_length=len(data))
            )
            summary.append(data)
            at += len(data)
        summary_offset_start = at
        summary.append(b"".join(_record(o) for o in offsets))
        footer_head = struct.pack("<BQQQ", _opcode("FOOTER"), 8 + 8 + 4, summary_start, summary_offset_start)
        body = b"".join(summary)
        crc = zlib.crc32(footer_head, zlib.crc32(body))
        self._stream.write(body + footer_head + struct.pack("<I", crc) + _MAGIC)


def _record(record) -> bytes:
    from mcap.data_stream import RecordBuilder

    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _opcode(name: str) -> int:
    from mcap.opcode import Opcode

    return int(getattr(Opcode, name))
