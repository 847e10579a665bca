"""MCAP Message records built with numpy straight into rosbags' open chunk (split out of
:mod:`roadcalc_ros.io.msgbatch`, which re-exports it, so that :mod:`roadcalc_ros.io.bags` can
use it without an import cycle; the description is msgbatch's, points 2 and the index).

:func:`write_rows` writes n serialised messages with the same chunking (a chunk is closed after
the record that passes 1 MiB), the same message index and the same counters as rosbags'
``write``: the file is byte-identical to writing each message through rosbags (tested);
:func:`fast_index` gives a writer's storage a ``close_chunk`` that writes the message index with
numpy (the same bytes).
"""
from __future__ import annotations

import numpy as np

from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk

__all__ = ["fast_index", "fixed_records", "write_records", "write_rows"]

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


def _fast_storage(bw) -> bool:
    """Does :func:`write_records` write into ``bw``'s open chunk itself (else rosbags'
    ``write`` per message)?"""
    fast_index(bw)          # the chunk index below holds arrays: only our close_chunk reads them
    return isinstance(bw._writer.storage, _NumpyIndexClose) and \
        bw._writer.compression_mode.name != "MESSAGE"


def _record_head(conn_id: int, size: int) -> bytes:
    """opcode, record length, channel id and sequence (0) of a Message record of ``size``
    bytes of data."""
    return (b"\x05" + np.uint64(_RECORD_HEAD + size - 9).astype("<u8").tobytes()
            + np.uint16(conn_id).astype("<u2").tobytes() + bytes(4))


def write_rows(bw, conn, ns: np.ndarray, rows: np.ndarray) -> None:
    """Write n serialised messages (rows of ``rows``, stamps ``ns`` [ns]) on ``conn`` of the
    :class:`BagWriter` ``bw``: MCAP records into rosbags' pending chunk, as its ``write`` does."""
    writer = bw._writer
    n, size = rows.shape
    if not _fast_storage(bw):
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
    write_records(bw, conn, ns, records)


_FIXED_DTYPES: dict[tuple, np.dtype] = {}


def fixed_records(conn_id: int, ns: np.ndarray, template: np.ndarray, start: int,
                  floats: np.ndarray) -> np.ndarray:
    """Issue 12: the (n, 31 + size) Message records of n messages that are ``template`` (size
    bytes of CDR) with the stamp of ``ns`` [ns] in bytes 4-11 (int32 sec, uint32 nanosec,
    after the encapsulation header) and the float64 ``floats`` (n, k) from byte ``start`` on
    (= size - 8 k): the bytes of ``BagWriter._write_fixed``'s template rows wrapped by
    :func:`write_rows`, without the copies between (the message rows are
    ``records[:, 31:]``). Every row starts as the constant record (head, template) in one
    broadcast copy; then the times, the stamp and the floats are written through one
    structured view (its dtype made once per layout)."""
    n, k = floats.shape
    size = template.shape[0]
    rec = _RECORD_HEAD + size
    key = (rec, start, k)
    dt = _FIXED_DTYPES.get(key)
    if dt is None:
        dt = _FIXED_DTYPES[key] = np.dtype({
            "names": ["log", "pub", "sec", "nsec", "f"],
            "formats": ["<u8", "<u8", "<i4", "<u4", ("<f8", (k,))],
            "offsets": [15, 23, 35, 39, 31 + start], "itemsize": rec})
    row = np.empty(rec, dtype=np.uint8)
    row[:15] = np.frombuffer(_record_head(conn_id, size), np.uint8)
    row[15:_RECORD_HEAD] = 0
    row[_RECORD_HEAD:] = template
    out = np.empty((n, rec), dtype=np.uint8)
    out[:] = row
    v = out.view(dt)[:, 0]
    v["log"] = ns
    v["pub"] = ns
    sec, nsec = np.divmod(ns, _NS)
    v["sec"] = sec
    v["nsec"] = nsec
    v["f"] = floats
    return out


def write_records(bw, conn, ns: np.ndarray, records: np.ndarray) -> None:
    """Write the (n, 31 + size) Message records ``records`` (:func:`write_rows`,
    :func:`fixed_records`; stamps ``ns``) on ``conn`` of the :class:`BagWriter` ``bw``."""
    writer = bw._writer
    storage = writer.storage
    n, rec = records.shape
    if not _fast_storage(bw):
        for i, stamp in enumerate(ns.tolist()):
            writer.write(conn, stamp, records[i, _RECORD_HEAD:].tobytes())
        return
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
