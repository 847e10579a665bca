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

# the record writer lives in io.mcapwrite (io.bags uses it too); re-exported here
from roadcalc_ros.io.mcapwrite import _probe_values, fast_index, write_rows  # noqa: F401

__all__ = ["encode_rows", "fast_index", "write_rows", "write_messages"]

_NS = 1_000_000_000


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
