"""Reading whole topics of an indexed MCAP bag with numpy (issue 12: bag I/O of ``invert``).

rosbags' reader parses every record of every chunk in Python, builds a tuple per message and
merges the chunks with :mod:`heapq` (a few microseconds per message: about a second for the
263k messages of the 10 s reference drive with its truth).  Here the chunks that hold a wanted
topic are decompressed (and CRC-checked) by rosbags' own ``decompress``, the message index
records behind each chunk give every wanted message's offset, and the records are checked and
cut out with numpy: one gather per topic and chunk instead of a Python step per message.

The result is the same as rosbags' ``Reader.messages`` per topic: the same log times and bytes
in the same order (per storage file: by log time, ties in chunk order then record order; the
files one after the other) — rosbags' filter of log times outside a chunk's declared time span
included.  Whatever is not as expected (unindexed or message-compressed files, an index entry
that does not point at a message record of its channel and log time, a count differing from the
index) makes :func:`read_raw` return None: the caller then reads through rosbags, which
reports the damage as before (``roadcalc_ros.io.bags._read_raw``).
"""
from __future__ import annotations

import sys
from typing import Iterator, Sequence

import numpy as np

__all__ = ["RawMessages", "read_raw", "read_raw_groups"]

_REC_HEAD = 1 + 8 + 2 + 4 + 8 + 8     # opcode, length, channel id, sequence, log, publish time


class RawMessages(Sequence):
    """The messages of one topic: ``(log time [ns], CDR bytes)`` as a sequence (what rosbags'
    reader yields), held as arrays.

    ``ns``: int64 (n,); ``rows``: uint8 (n, size) when every message has the same size (else
    None and ``blobs`` holds the bytes).
    """

    def __init__(self, ns: np.ndarray, rows: np.ndarray | None = None, blobs: list | None = None):
        self.ns = ns
        self.rows = rows
        self.blobs = blobs

    def __len__(self) -> int:
        return int(self.ns.shape[0])

    def _data(self, i: int) -> bytes:
        return self.rows[i].tobytes() if self.rows is not None else self.blobs[i]

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(i)
        return int(self.ns[i]), self._data(i)

    def __iter__(self) -> Iterator[tuple[int, bytes]]:
        for i in range(len(self)):
            yield int(self.ns[i]), self._data(i)


def _rows(buf: np.ndarray, at: np.ndarray, size: int) -> np.ndarray:
    """The ``size`` bytes at each byte offset ``at`` of ``buf``: uint8 (n, size), gathered
    row by row from a strided view (no (n, size) index array)."""
    if buf.shape[0] < size:
        if at.size:
            raise IndexError(f"{size} bytes at offset {int(at[0])} of {buf.shape[0]}")
        return np.empty((0, size), dtype=np.uint8)
    return np.lib.stride_tricks.sliding_window_view(buf, size)[at]   # (IndexError past the end)


def _u64(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at the byte offsets ``at`` of ``buf`` (as int64)."""
    return _rows(buf, at, 8).view("<u8")[:, 0].astype(np.int64)


def read_raw(reader, topics, connections, select=None) -> dict[str, RawMessages] | None:
    """The messages of ``topics`` on ``connections`` (of the reader's) from an open rosbags
    directory ``Reader`` (None: read them through rosbags instead; module docstring).
    ``select(file_index, chunk_index)``: only the chunks it accepts (:func:`read_raw_groups`)."""
    try:
        return _read_raw(reader, list(topics), list(connections), select)
    except Exception:   # anything unexpected: rosbags reads (and reports) it
        return None


def read_raw_groups(reader, topics, connections, max_bytes: int = 64 << 20):
    """:func:`read_raw` in groups of consecutive chunks (per storage file, at most about
    ``max_bytes`` of decompressed chunk data each, at least one chunk), for a copy whose memory
    stays bounded by the group, not the drive: yields ``{topic: RawMessages}`` per group, in
    file and chunk order (within a group rosbags' order; across groups chunk order, which is
    rosbags' order unless one topic's chunks overlap in time).  Yields a single None when the
    file's layout does not allow it (nothing read yet: the caller reads through rosbags), and
    None for a later group whose chunk or index is not as expected."""
    groups = _chunk_groups(reader, set(topics), list(connections), max_bytes)
    if groups is None:
        yield None
        return
    for g in groups:
        yield read_raw(reader, topics, connections, select=lambda si, ci, g=g: (si, ci) in g)


def _storages(reader):
    """The MCAP storages of an open rosbags directory ``Reader`` that this module can cut
    out with numpy (little endian, chunked files not compressed per message), else None."""
    if sys.byteorder != "little":
        return None
    d = getattr(reader, "storage", reader)      # rosbags Reader -> its DirectoryReader
    meta = getattr(d, "metadata", None)
    if meta is None or meta.compression_mode == "message":
        return None
    return getattr(d, "storages", None)


def _chunk_groups(reader, wanted, connections, max_bytes):
    from rosbags.rosbag2.storage_mcap import McapReader

    storages = _storages(reader)
    if storages is None:
        return None
    groups, cur, size = [], set(), 0
    for si, storage in enumerate(storages):
        if not isinstance(storage, McapReader) or storage.bio is None:
            return None
        cids = [c.id for c in storage.connections if c.topic in wanted and _match(c, connections)]
        if cids and not storage.chunks:
            return None
        for ci, chunk in enumerate(storage.chunks if cids else ()):
            if not any(chunk.channel_count.get(cid, 0) for cid in cids):
                continue
            if cur and size + chunk.uncompressed_size > max_bytes:
                groups.append(cur)
                cur, size = set(), 0
            cur.add((si, ci))
            size += chunk.uncompressed_size
        if cur:                                   # a group never spans two files
            groups.append(cur)
            cur, size = set(), 0
    return groups


def _match(x, connections) -> bool:
    """rosbags' DirectoryReader.messages: a storage connection belongs to a requested one
    when topic, type, QoS and (where both have one) type hash agree."""
    return any(y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
               and (not x.digest or not y.digest or y.digest == x.digest) for y in connections)


def _read_raw(reader, topics, connections, select=None):
    from rosbags.rosbag2.storage_mcap import McapReader, decompress

    storages = _storages(reader)
    if storages is None:
        return None
    wanted = set(topics)
    parts: dict[str, list] = {t: [] for t in topics}
    for si, storage in enumerate(storages):
        if not isinstance(storage, McapReader) or storage.bio is None:
            return None
        cids = {c.id: c.topic for c in storage.connections
                if c.topic in wanted and _match(c, connections)}
        if not cids:
            continue
        if not storage.chunks:
            return None
        per = {t: [] for t in set(cids.values())}     # (ns, chunk offset, record offset, data)
        bio = storage.bio
        for ci, chunk in enumerate(storage.chunks):
            if select is not None and not select(si, ci):
                continue
            mine = [cid for cid in cids if chunk.channel_count.get(cid, 0)]
            if not mine:
                continue
            start = chunk.chunk_start_offset
            bio.seek(start + 9 + 24)
            crc = int.from_bytes(bio.read(4), "little")
            bio.seek(start + 9 + 40 + len(chunk.compression))
            data = bio.read(chunk.compressed_size)
            if len(data) != chunk.compressed_size:
                return None
            raw = np.frombuffer(decompress(data, chunk.compression, chunk.uncompressed_size, crc),
                                dtype=np.uint8)
            index_start = start + chunk.chunk_length
            bio.seek(index_start)
            index = bio.read(chunk.message_index_length)
            for cid in mine:
                at = chunk.message_index_offsets[cid] - index_start
                rec = index[at:at + 15]
                if len(rec) != 15 or rec[0] != 0x07 or int.from_bytes(rec[9:11], "little") != cid:
                    return None
                size = int.from_bytes(rec[11:15], "little")
                body = index[at + 15:at + 15 + size]
                if len(body) != size or size % 16:
                    return None
                ent = np.frombuffer(body, dtype="<u8").reshape(-1, 2).astype(np.int64)
                ns, off = ent[:, 0], ent[:, 1]
                if off.size and (off.min() < 0 or off.max() + _REC_HEAD > raw.shape[0]):
                    return None
                length = _u64(raw, off + 1)
                ok = ((raw[off] == 0x05) & (length >= _REC_HEAD - 9)
                      & (off + 9 + length <= raw.shape[0])
                      & ((raw[off + 9].astype(np.int64) | (raw[off + 10].astype(np.int64) << 8))
                         == cid)
                      & (_u64(raw, off + 15) == ns))
                if not ok.all():
                    return None
                keep = (ns >= chunk.message_start_time) & (ns <= chunk.message_end_time)
                ns, off, length = ns[keep], off[keep], length[keep]
                per[cids[cid]].append((ns, np.full(ns.shape, start, dtype=np.int64), off, length,
                                       raw))
        for topic, items in per.items():
            if items:
                parts[topic].append(_gather(items))
    out = {}
    for topic in topics:
        got = parts[topic]
        if not got:
            out[topic] = RawMessages(np.empty(0, dtype=np.int64), np.empty((0, 0), np.uint8))
        elif len(got) == 1:
            out[topic] = got[0]
        else:   # the files one after the other, as rosbags yields them
            ns = np.concatenate([g.ns for g in got])
            if all(g.rows is not None for g in got) and len({g.rows.shape[1] for g in got}) == 1:
                out[topic] = RawMessages(ns, np.concatenate([g.rows for g in got]))
            else:
                out[topic] = RawMessages(ns, blobs=[b for g in got for _, b in g])
    return out


def _gather(items) -> RawMessages:
    """One storage file's messages of a topic, in rosbags' order."""
    ns = np.concatenate([x[0] for x in items])
    chunk_at = np.concatenate([x[1] for x in items])
    rec_at = np.concatenate([x[2] for x in items])
    order = np.lexsort((rec_at, chunk_at, ns))
    sizes = np.concatenate([x[3] for x in items]) - (_REC_HEAD - 9)
    if sizes.size and (sizes == sizes[0]).all():
        size = int(sizes[0])
        rows = np.concatenate([_rows(raw, off + _REC_HEAD, size)
                               for _, _, off, _, raw in items]) if size else \
            np.empty((ns.shape[0], 0), dtype=np.uint8)
        return RawMessages(ns[order], rows[order])
    blobs = [raw[o + _REC_HEAD:o + 9 + ln].tobytes()
             for _, _, offs, lens, raw in items for o, ln in zip(offs.tolist(), lens.tolist())]
    return RawMessages(ns[order], blobs=[blobs[i] for i in order.tolist()])
