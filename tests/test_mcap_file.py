"""covcli.mcap_file against mcap's own Writer: same messages, summary, metadata and attachments,
and every index and CRC where the MCAP specification puts it (checked here from the bytes)."""

from __future__ import annotations

import io
import json
import re
import struct
import zlib

import numpy as np
import zstandard
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from covcli.mcap_file import McapFile, fixed_numbers

MAGIC = b"\x89MCAP0\r\n"


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=30),
    st.integers(0, 9),
)
def test_fixed_numbers_are_json_numbers_of_one_width(values, decimals):
    rows = fixed_numbers(np.array(values), decimals)
    assert rows.shape[0] == len(values)
    shape = re.compile(r" *-?(0|[1-9][0-9]*)" + (rf"\.[0-9]{{{decimals}}}" if decimals else "") + "$")
    for row, v in zip(rows, values):
        text = bytes(row).decode("ascii")
        assert shape.fullmatch(text), text  # blanks, then a JSON number (no leading zero, no "-0")
        assert text.strip() != "-0" and not text.strip().startswith("-0.") or float(text) != 0.0
        assert abs(json.loads(text) - v) <= 0.5 * 10.0**-decimals + 1e-9 * max(1.0, abs(v))


def _write_both(singles, runs, chunk_size):
    """The same file by mcap's Writer (message by message) and by McapFile (runs as arrays)."""
    ref, ours = io.BytesIO(), io.BytesIO()
    w = Writer(ref, compression=CompressionType.ZSTD, chunk_size=chunk_size)
    w.start(profile="p", library="covcli test")
    f = McapFile(ours, profile="p", library="covcli test", chunk_size=chunk_size)
    for writer_schema, file_schema in ((w.register_schema, f.schema),):
        assert writer_schema(name="s", encoding="jsonschema", data=b"{}") == file_schema(
            "s", "jsonschema", b"{}"
        )
    for c in range(3):
        assert w.register_channel(topic=f"/t{c}", message_encoding="json", schema_id=1, metadata={"c": str(c)}) == \
            f.channel(f"/t{c}", "json", 1, {"c": str(c)})  # fmt: skip
    for channel, t, data in singles:
        w.add_message(channel, log_time=t, publish_time=t, data=data)
        f.message(channel, t, data)
    for channels, times, data in runs:
        for seq, (c, t, row) in enumerate(zip(channels, times, data)):
            w.add_message(int(c), log_time=int(t), publish_time=int(t), sequence=seq, data=bytes(row))
        f.messages(channels, times, np.arange(len(times)), data)
    for target in (w, None):
        if target is w:
            w.add_metadata("m", {"k": "v"})
            w.add_attachment(
                create_time=0, log_time=0, name="a.json", media_type="application/json", data=b"[1]"
            )
        else:
            f.metadata("m", {"k": "v"})
            f.attachment("a.json", "application/json", b"[1]")
    w.finish()
    f.finish()
    return ref.getvalue(), ours.getvalue()


def _messages(data: bytes):
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    return [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, ch, m in reader.iter_messages()]


def _check_layout(data: bytes) -> None:
    """Footer, summary offsets, chunk and message indexes and both CRCs, read from the bytes."""
    assert data[:8] == MAGIC and data[-8:] == MAGIC
    opcode, length, summary_start, summary_offset_start, summary_crc = struct.unpack(
        "<BQQQI", data[-8 - 29 : -8]
    )
    assert (opcode, length) == (0x02, 20)
    assert zlib.crc32(data[summary_start : len(data) - 8 - 4]) == summary_crc
    assert data[summary_start - 13] == 0x0F  # data end, then its CRC of everything before it
    (data_crc,) = struct.unpack("<I", data[summary_start - 4 : summary_start])
    assert zlib.crc32(data[: summary_start - 13]) == data_crc
    records = list(StreamReader(io.BytesIO(data), skip_magic=False).records)
    kinds = [type(r).__name__ for r in records]
    assert kinds.index("DataEnd") < kinds.index("Statistics")
    for r in records:
        if type(r).__name__ == "SummaryOffset":
            assert summary_start <= r.group_start <= summary_offset_start
            assert data[r.group_start] == r.group_opcode or r.group_length == 0
        if type(r).__name__ != "ChunkIndex":
            continue
        assert data[r.chunk_start_offset] == 0x06 and r.chunk_length > r.compressed_size
        chunk_records = zstandard.decompress(
            data[
                r.chunk_start_offset + r.chunk_length - r.compressed_size : r.chunk_start_offset
                + r.chunk_length
            ],
            max_output_size=r.uncompressed_size,
        )
        assert len(chunk_records) == r.uncompressed_size
        for channel, at in r.message_index_offsets.items():
            op, _, ch, size = struct.unpack("<BQHI", data[at : at + 15])
            assert (op, ch) == (0x07, channel)
            pairs = np.frombuffer(data[at + 15 : at + 15 + size], dtype="<u8").reshape(-1, 2)
            for log_time, offset in pairs.tolist():
                op, _, ch, _, t = struct.unpack("<BQHIQ", chunk_records[offset : offset + 23])
                assert (op, ch, t) == (0x05, channel, log_time)


@settings(max_examples=60, deadline=None)
@given(
    singles=st.lists(
        st.tuples(st.integers(1, 3), st.integers(0, 10**12), st.binary(min_size=0, max_size=40)), max_size=4
    ),
    runs=st.lists(st.tuples(st.integers(1, 300), st.integers(0, 60), st.integers(0, 2**31)), max_size=3),
    chunk_size=st.sampled_from([64, 1000, 1 << 20]),
)
def test_mcap_file_matches_mcap_writer(singles, runs, chunk_size):
    made = []
    for n, width, seed in runs:
        rng = np.random.default_rng(seed)
        times = np.sort(rng.integers(0, 10**12, n)).astype(np.uint64)
        made.append(
            (rng.integers(1, 4, n).astype(np.uint16), times, rng.integers(0, 256, (n, width), dtype=np.uint8))
        )
    ref, ours = _write_both(singles, made, chunk_size)
    assert _messages(ours) == _messages(ref)
    a, b = make_reader(io.BytesIO(ref)).get_summary(), make_reader(io.BytesIO(ours)).get_summary()
    for field in ("message_count", "channel_message_counts", "schema_count", "channel_count", "attachment_count",
                  "metadata_count"):  # fmt: skip
        assert getattr(a.statistics, field) == getattr(b.statistics, field), field
    if a.statistics.message_count:
        assert (a.statistics.message_start_time, a.statistics.message_end_time) == (
            b.statistics.message_start_time,
            b.statistics.message_end_time,
        )
    assert {c.topic: c.metadata for c in a.channels.values()} == {
        c.topic: c.metadata for c in b.channels.values()
    }
    for reader in (make_reader(io.BytesIO(ours)),):
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [("m", {"k": "v"})]
        assert [(x.name, x.data) for x in reader.iter_attachments()] == [("a.json", b"[1]")]
    _check_layout(ours)


def test_a_mission_file_written_in_slices_holds_the_same_messages(tmp_path, monkeypatch):
    """write_mcap formats and writes the poses in slices (to bound its memory): the messages read
    back are the same as from one slice, in time order, /tf before each pose."""
    import covcli.mcap_io as mcap_io
    from covcli.divide import divide
    from covcli.maps import load_map
    from covcli.movemap import movement_map
    from covcli.plan import plan
    from covcli.trajectory import trajectory

    from .conftest import ARENA

    mm = movement_map(load_map(ARENA), cell_size=0.5)
    p = plan(divide(mm, mm.start_sets["good"]), planner="greedy")
    traj = trajectory(p, max_turn_rate=90.0)

    def messages(path):
        with open(path, "rb") as f:
            return [(ch.topic, m.log_time, m.sequence, m.data.strip())
                    for _, ch, m in make_reader(f, validate_crcs=True).iter_messages()]  # fmt: skip

    mcap_io.write_mcap(tmp_path / "one.mcap", p, traj, {})
    monkeypatch.setattr(mcap_io, "POSES_PER_SLICE", 7)
    mcap_io.write_mcap(tmp_path / "sliced.mcap", p, traj, {})
    one, sliced = messages(tmp_path / "one.mcap"), messages(tmp_path / "sliced.mcap")
    assert len(one) == len(sliced) > 3 + 2 * 7
    # rows may be padded to another width per slice: the same JSON, not always the same bytes
    assert [(t, ns, s, json.loads(d)) for t, ns, s, d in one] == [
        (t, ns, s, json.loads(d)) for t, ns, s, d in sliced
    ]
    times = [ns for _, ns, _, _ in one]
    assert times == sorted(times)
    assert all(one[i][0] == "/tf" and one[i + 1][0].endswith("/pose") for i in range(3, len(one), 2))
