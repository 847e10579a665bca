"""Issue 14: `roadcalc repair` keeps exactly the complete messages of a cut MCAP.

The shipped bags are cut at many offsets (inside the magic, the header, a chunk's header, mid
record, at exact record ends, between chunks, in the summary); the repaired bag must hold exactly
the messages an independent decode finds complete: from the intact file's summary (chunk indexes
and message indexes, mcap's SeekingReader), a message is complete when its chunk lies wholly
before the cut, or when its chunk is uncompressed, the chunk's header is before the cut and the
message record ends before the cut.
"""
from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros.cli import main
from roadcalc_ros.io.bags import PARTIAL_KEY, BagError, read_drive, read_topic_arrays

HDR = 9                           # opcode + uint64 length


def index_of(mcap: Path):
    """Every message of an intact MCAP: (record start, record end, chunk start, chunk end,
    records start of the chunk, topic, log time, data) from the summary's indexes."""
    from mcap.reader import make_reader

    data = mcap.read_bytes()
    with open(mcap, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.id: c.topic for c in summary.channels.values()}
    out = []
    for ci in summary.chunk_indexes:
        assert ci.compression == ""
        cs = ci.chunk_start_offset
        (clen,) = struct.unpack_from("<I", data, cs + HDR + 28)
        rec0 = cs + HDR + 28 + 4 + clen + 8              # first record inside the chunk
        for cid, off in ci.message_index_offsets.items():
            mi = _mi(data, off)
            for log_time, rel in mi:
                p = rec0 + rel
                (length,) = struct.unpack_from("<Q", data, p + 1)
                end = p + HDR + length
                payload = data[p + HDR + 22:end]
                out.append((p, end, cs, cs + ci.chunk_length, rec0, topics[cid], log_time, payload))
    out.sort()
    return data, out


def _mi(data: bytes, off: int):
    """Entries (log time, offset) of the MessageIndex record at ``off`` (independent parse)."""
    assert data[off] == 0x07
    (n,) = struct.unpack_from("<I", data, off + HDR + 2)
    return [struct.unpack_from("<QQ", data, off + HDR + 6 + 16 * i) for i in range(n // 16)]


def expected_at(index, cut: int):
    return [(topic, t, payload) for p, end, cs, ce, rec0, topic, t, payload in index
            if ce <= cut or (rec0 <= cut and end <= cut)]


def repaired_messages(bag: Path):
    """(topic, log time, data) of the repaired bag's MCAP in file order."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    (f,) = bag.glob("*.mcap")
    topics, out = {}, []
    with open(f, "rb") as fh:
        for r in StreamReader(fh, validate_crcs=True).records:
            if isinstance(r, Channel):
                topics[r.id] = r.topic
            elif isinstance(r, Message):
                out.append((topics[r.channel_id], r.log_time, bytes(r.data)))
    return out


def cut_bag(src: Path, dst: Path, cut: int, data: bytes) -> Path:
    dst.mkdir(parents=True)
    shutil.copy(src / "metadata.yaml", dst / "metadata.yaml")
    (dst / f"{dst.name}.mcap").write_bytes(data[:cut])
    return dst


def offsets(index, size: int):
    """Cut offsets of every class named in the module docstring."""
    first = index[0]
    cs, ce = first[2], first[3]
    ends = sorted({e for _p, e, *_ in index if e < ce})
    chunk_ends = sorted({r[3] for r in index})
    starts = sorted({r[2] for r in index})
    cuts = {"magic": [3, 8], "header": [20, cs], "chunk header": [cs + 5, cs + HDR + 20, first[4] - 1],
            "mid record": [ends[10] - 7, ends[len(ends) // 2] + 30],
            "record end": [ends[0], ends[len(ends) // 3], ends[-1]],
            "between chunks": [chunk_ends[0]] + ([starts[1], starts[1] + 200_000] if len(starts) > 1 else []),
            "summary": [chunk_ends[-1] + 3000, size - 5]}
    return cuts


@pytest.mark.parametrize("which", ["synthetic", "ref"])
def test_repair_keeps_exactly_the_complete_messages(which, synthetic_bag, ref_bag, tmp_path):
    src = synthetic_bag if which == "synthetic" else ref_bag
    mcap = src / f"{src.name}.mcap"                  # the loads (a sensors file may sit beside it)
    data, index = index_of(mcap)
    assert len(index) == sum(1 for _ in index) and len(index) > 1000
    cases = offsets(index, len(data))
    if which == "ref":   # the first chunks and the end: full repairs of the 32 MB bag are slow
        cases["summary"] = cases["summary"][1:]
    ran = 0
    for cls, cuts in cases.items():
        for cut in cuts:
            bag = cut_bag(src, tmp_path / f"cut_{cut}", cut, data)
            with pytest.raises(BagError, match="roadcalc repair") if cut < len(data) else _nullcontext():
                read_drive(bag, require_wrench=False)                  # says repair exists
            expected = expected_at(index, cut)
            out = tmp_path / f"rep_{cut}"
            status = main(["repair", str(bag), "-o", str(out)])
            if not expected:
                assert status == 2 and not out.exists(), (cls, cut)
                continue
            assert status == 0, (cls, cut)
            got = repaired_messages(out)
            assert len(got) == len(expected), (cls, cut, len(got), len(expected))
            assert got == expected, (cls, cut)
            meta = (out / "metadata.yaml").read_text()
            assert PARTIAL_KEY in meta and "repaired by roadcalc repair" in meta
            # counts rewritten: the repaired bag reads back whole, per topic
            topics = {t for t, _, _ in got}
            for topic in sorted(topics)[:2]:
                t, _ = read_topic_arrays(out, topic)
                assert len(t) == sum(1 for x in got if x[0] == topic)
            ran += 1
            shutil.rmtree(bag)
            shutil.rmtree(out)
    assert ran >= 6


def test_repair_of_a_bag_without_metadata_keeps_everything(synthetic_bag, tmp_path, capsys):
    bag = tmp_path / "nometa"
    shutil.copytree(synthetic_bag, bag)
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="roadcalc repair"):
        read_drive(bag)
    assert main(["repair", str(bag)]) == 0
    out = tmp_path / "nometa_repaired"
    a, b = read_drive(synthetic_bag), read_drive(out)
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    for w in a.wrench:
        np.testing.assert_array_equal(a.wrench[w], b.wrench[w])
    assert "metadata.yaml was missing" in b.partial


def test_repair_drops_a_chunk_with_a_wrong_crc(ref_bag, tmp_path):
    mcap = ref_bag / f"{ref_bag.name}.mcap"
    data, index = index_of(mcap)
    starts = sorted({r[2] for r in index})
    cut = starts[3]                                   # three complete chunks
    bad = bytearray(data[:cut])
    second = [r for r in index if r[2] == starts[1]]
    bad[second[5][0] + HDR + 30] ^= 0x40              # one bit in a message of chunk 2
    bag = tmp_path / "bad"
    bag.mkdir()
    (bag / "bad.mcap").write_bytes(bytes(bad))
    out = tmp_path / "out"
    assert main(["repair", str(bag), "-o", str(out)]) == 0
    got = repaired_messages(out)
    # a channel record precedes its first message: topics that began in the dropped chunk lose
    # their channel, so their later messages are dropped too (reported)
    first_chunk = {}
    for r in index:
        first_chunk.setdefault(r[5], r[2])
    keep = [(t, lt, pl) for _p, _e, cs, ce, _r0, t, lt, pl in index
            if ce <= cut and cs != starts[1] and first_chunk[t] != starts[1]]
    assert len(keep) < sum(1 for r in index if r[3] <= cut and r[2] != starts[1])
    assert got == keep
    meta = (out / "metadata.yaml").read_text()
    assert "dropped (McapError: CRC mismatch" in meta and "channel record was lost" in meta


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False
