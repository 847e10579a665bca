"""Whole batches of fixed-layout messages into a :class:`~roadcalc_ros.io.bags.BagWriter`.

A long drive has millions of messages (10 minutes at 2 kHz: 4.8 M wrenches, 1.2 M joint states,
1.2 M IMU samples); rosbags' writer costs a few microseconds of Python per message. Here a
message type whose CDR layout does not change from message to message (constant strings and
sequence lengths, only numbers vary: WrenchStamped, Imu, JointState with constant names) is

1. encoded with numpy from a template the typestore serialised, after finding the byte offset
   of every varying float64 by serialising probes (:func:`encode_rows`); the first and last
   messages are checked byte for byte against the typestore;
2. written as MCAP Message records built with numpy directly into rosbags' open chunk
   (:func:`write_rows`), with the same chunking (a chunk is closed after the record that passes
   1 MiB), the same message index and the same counters as rosbags' ``write``: the file is
   byte-identical to writing each message through rosbags (tested).

The chunk's bookkeeping is rosbags' own (``storage.chunk``): nothing here keeps a second copy.
Closing a chunk writes one message-index entry per message, which rosbags does in Python (two
``int.to_bytes`` per message, the larger cost for millions of messages); :func:`fast_index`
gives a writer's storage a ``close_chunk`` that writes the same bytes with numpy (the CRC of
:class:`~roadcalc_ros.io.bags._CrcMcapWriter` is kept: it stays first in the method order).
"""
from __future__ import annotations

import sys
from typing import Callable

import numpy as np

from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk

__all__ = ["encode_rows", "fast_index", "write_rows", "write_messages"]

_NS = 1_000_000_000
_CHUNK_BYTES = 2**20        # rosbags closes a chunk after the record that passes this
_RECORD_HEAD = 1 + 8 + 2 + 4 + 8 + 8   # opcode, length, channel id, sequence, log, publish time


def _u64(*values: int) -> bytes:
    return np.array(values, dtype="<u8").tobytes()


class _NumpyIndexClose(McapWriter):
    """McapWriter.close_chunk with the message index built by numpy (same bytes)."""

    def close_chunk(self) -> None:
        import struct
        from collections import defaultdict
        from io import BytesIO
        chunk = self.chunk
        size = chunk.bio.tell()
        compressed = self.compressor(chunk.bio.getvalue())
        comp = self.compression.encode()
        rec = (_u64(chunk.message_start_time, chunk.message_end_time, size) + struct.pack("<I", 0)
               + struct.pack("<I", len(comp)) + comp + _u64(len(compressed)))
        chunk_start = self.bio.tell()
        self.bio.write(b"\x06" + _u64(len(rec) + len(compressed)) + rec)
        self.bio.write(compressed)
        chunk_end = self.bio.tell()
        offsets = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            index = b"".join(_index_runs(msgs))
            body = struct.pack("<HI", cid, len(index)) + index
            self.bio.write(b"\x07" + _u64(len(body)) + body)
        out = _u64(chunk.message_start_time, chunk.message_end_time, chunk_start, chunk_end - chunk_start)
        out += struct.pack("<I", len(offsets) * 10)
        for cid, offset in offsets:
            out += struct.pack("<H", cid) + _u64(offset)
        out += _u64(self.bio.tell() - chunk_end) + struct.pack("<I", len(comp)) + comp
        out += _u64(len(compressed), size)
        rec = BytesIO()
        rec.write(out)
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))


def _index_runs(msgs) -> list[bytes]:
    """The (log time, offset) entries of one channel as bytes: rosbags' write appends tuples,
    :func:`write_rows` appends (m, 2) uint64 arrays."""
    out, pending = [], []
    for e in msgs:
        if isinstance(e, np.ndarray):
            if pending:
                out.append(np.array(pending, dtype="<u8").tobytes())
                pending = []
            out.append(e.tobytes())
        else:
            pending.append(e)
    if pending:
        out.append(np.array(pending, dtype="<u8").tobytes())
    return out


_FAST_CLASSES: dict[type, type] = {}


def fast_index(bw) -> None:
    """Let the storage of BagWriter ``bw`` close its chunks with :class:`_NumpyIndexClose`."""
    storage = bw._writer.storage
    cls = type(storage)
    if not isinstance(storage, McapWriter) or issubclass(cls, _NumpyIndexClose):
        return
    if cls not in _FAST_CLASSES:   # e.g. (_CrcMcapWriter, _NumpyIndexClose): CRC, then this
        _FAST_CLASSES[cls] = type(f"_Fast{cls.__name__}", (cls, _NumpyIndexClose), {})
    storage.__class__ = _FAST_CLASSES[cls]


def _probe_values(v: float) -> float:
    for c in (1.2345678901e-3, -9.87654321e5):
        if np.float64(c).tobytes() != np.float64(v).tobytes():
            return c
    raise AssertionError("unreachable")  # pragma: no cover


def encode_rows(store, msgtype: str, build: Callable[[int, np.ndarray], object],
                ns: np.ndarray, values: np.ndarray) -> np.ndarray | None:
    """CDR bytes of n messages, one row each: (n, size) uint8, or None when the layout is not
    fixed (then serialise message by message).

    ``build(stamp_ns, row)`` makes the message of one stamp and one row of ``values`` (n, k)
    float64; everything else in the message must be the same for every row.
    """
    n, k = values.shape
    if n == 0 or sys.byteorder != "little":
        return None
    ser = store.serialize_cdr
    row0 = np.array(values[0], dtype=np.float64)
    template = np.frombuffer(bytes(ser(build(int(ns[0]), row0), msgtype)), dtype=np.uint8)
    if template.shape[0] < 12 or template[1] != 1:        # not CDR little-endian with a header
        return None
    offsets = []
    for j in range(k):
        probe = row0.copy()
        probe[j] = _probe_values(row0[j])
        other = np.frombuffer(bytes(ser(build(int(ns[0]), probe), msgtype)), dtype=np.uint8)
        if other.shape != template.shape:
            return None
        diff = np.flatnonzero(other != template)
        if diff.size == 0:
            return None
        # the 8 bytes of the double: the probe's value where the bytes changed
        pos = bytes(other).find(np.float64(probe[j]).tobytes(), max(0, int(diff[0]) - 7))
        if pos < 0 or not (pos <= diff[0] and diff[-1] < pos + 8):
            return None
        offsets.append(pos)
    buf = np.tile(template, (n, 1))
    buf[:, 4:8] = (ns // _NS).astype("<i4").view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = (ns % _NS).astype("<u4").view(np.uint8).reshape(n, 4)
    vals = np.ascontiguousarray(values, dtype="<f8")
    for j, pos in enumerate(offsets):
        buf[:, pos:pos + 8] = vals[:, j:j + 1].view(np.uint8).reshape(n, 8)
    for i in {0, n - 1}:
        if buf[i].tobytes() != bytes(ser(build(int(ns[i]), np.array(values[i])), msgtype)):
            return None
    return buf


def write_rows(bw, conn, ns: np.ndarray, rows: np.ndarray) -> None:
    """Write n serialised messages (rows of ``rows``, stamps ``ns`` [ns]) on ``conn`` of the
    :class:`BagWriter` ``bw``: MCAP records into rosbags' pending chunk, as its ``write`` does."""
    writer = bw._writer
    storage = writer.storage
    n, size = rows.shape
    fast_index(bw)          # the chunk index below holds arrays: only our close_chunk reads them
    if not isinstance(storage, _NumpyIndexClose) or writer.compression_mode.name == "MESSAGE":
        for i, stamp in enumerate(ns.tolist()):
            writer.write(conn, stamp, rows[i].tobytes())
        return
    rec = _RECORD_HEAD + size
    records = np.empty((n, rec), dtype=np.uint8)
    records[:, 0] = 0x05
    records[:, 1:9] = np.frombuffer(np.uint64(rec - 9).astype("<u8").tobytes(), np.uint8)
    records[:, 9:11] = np.frombuffer(np.uint16(conn.id).astype("<u2").tobytes(), np.uint8)
    records[:, 11:15] = 0
    stamps = np.ascontiguousarray(ns, dtype="<u8").view(np.uint8).reshape(n, 8)
    records[:, 15:23] = stamps
    records[:, 23:31] = stamps
    records[:, 31:] = rows
    flat = records.reshape(-1)
    i = 0
    cid = conn.id
    while i < n:
        chunk = storage.chunk
        pos = chunk.bio.tell()
        # records until the one that passes _CHUNK_BYTES (rosbags closes the chunk after it)
        m = min(n - i, max(1, (_CHUNK_BYTES - pos) // rec + 1))
        lo, hi = int(ns[i:i + m].min()), int(ns[i:i + m].max())
        storage.message_start_time = min(lo, storage.message_start_time)
        storage.message_end_time = max(hi, storage.message_end_time)
        storage.channel_stats[cid] += m
        chunk.message_start_time = min(lo, chunk.message_start_time)
        chunk.message_end_time = max(hi, chunk.message_end_time)
        entries = np.empty((m, 2), dtype="<u8")
        entries[:, 0] = ns[i:i + m]
        entries[:, 1] = np.arange(pos, pos + m * rec, rec, dtype=np.uint64)
        chunk.msgs[cid].append(entries)
        chunk.bio.write(flat[i * rec:(i + m) * rec].data)
        if chunk.bio.tell() > _CHUNK_BYTES:
            storage.close_chunk()
        i += m
    writer.counts[cid] += n
    writer.min_timestamp = min(int(ns.min()), writer.min_timestamp)
    writer.max_timestamp = max(int(ns.max()), writer.max_timestamp)


def write_messages(bw, topic: str, msgtype: str, ns: np.ndarray, values: np.ndarray,
                   build: Callable[[int, np.ndarray], object]) -> None:
    """Check stamps, then write n messages of a fixed layout (see :func:`encode_rows`) on
    ``topic`` of the :class:`BagWriter` ``bw``; message by message through the typestore when
    the layout is not fixed."""
    ns = bw._stamps(topic, ns)
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[0] != ns.shape[0]:
        raise ValueError(f"{topic}: values must have shape ({ns.shape[0]}, k), got {values.shape}")
    if bw.validate:
        bad = ~np.isfinite(values)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            from roadcalc_ros.io.bags import BagError
            raise BagError(f"{bw.path}: topic {topic}: non-finite value {values[i, j]} at sample {i}")
    conn = bw._conn(topic, msgtype)
    bw._commit(topic, ns)
    fast_index(bw)
    if ns.shape[0] == 0:
        return
    rows = encode_rows(bw._store, msgtype, build, ns, values)
    if rows is None:
        ser = bw._store.serialize_cdr
        for i, stamp in enumerate(ns.tolist()):
            bw._writer.write(conn, stamp, ser(build(stamp, values[i]), msgtype))
        return
    write_rows(bw, conn, ns, rows)
