"""Read a long drive window by window (bounded memory), for the streamed ``roadcalc invert``.

:class:`DriveStream` opens a bag, checks its wrench topics as :func:`roadcalc_ros.io.bags.read_drive`
does (all four wheels, type, type hash, message counts, finite values naming topic, sample and
channel, increasing uniform stamps shared by the wheels) and yields :class:`DriveWindow` s of
``window`` samples: the four wrenches and, when the bag has the step-1 reference topics
(``/truth/chassis/state``, ``/truth/<w>/state``), the chassis pose and spindle ``ry`` angles.

Two passes over the storage, message by message (rosbags), holding only raw messages of the
current window: the first reads the stamps of ``/spindle/fl/wrench`` (8 bytes per sample: the
uniformity check and the sample period over the whole drive, as the whole-array reader), the
second the windows, with all topics in log-time order. Decoding is the whole-array reader's
(vectorised fixed-layout CDR, verified against the typestore per batch).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from roadcalc_ros import WHEELS
from roadcalc_ros.io import bags as _b
from roadcalc_ros.io.bags import BagError, STATE_TYPE, WRENCH_CHANNELS, WRENCH_TYPE, wrench_topic
from roadcalc_ros.io.truth import CHASSIS_TOPIC, VECTOR_TYPE, truth_topic

#: decompressed chunk bytes a :class:`DriveStream` pass holds at a time (besides its windows)
GROUP_BYTES = 32 << 20

__all__ = ["DriveStream", "DriveWindow", "copy_topics", "read_topics_batched"]


@dataclass
class DriveWindow:
    """Samples ``first .. first + m - 1`` of a drive."""
    first: int
    stamps_ns: np.ndarray            # (m,) int64
    t: np.ndarray                    # (m,) s
    wrench: np.ndarray               # (4, m, 6)
    pose: np.ndarray | None = None   # (m, 6) chassis pose (reference)
    spin: np.ndarray | None = None   # (m, 4) spindle ry (reference)
    head: dict | None = None         # first window: chassis velocity, spindle pos/vel, torque


def _decode(store, path, topic, msgtype, raws, k, first, wheel=None):
    """(stamps (m,), floats (m, k)) of raw messages; BagError naming the sample on failure."""
    fast = _b._decode_fixed(store, raws, msgtype, k) if raws else None
    if fast is not None:
        stamps, floats, msg = fast
        if wheel is not None and getattr(msg, "wheel", wheel) not in ("", wheel):
            raise BagError(f"{path}: topic {topic} sample {first}: field wheel is {msg.wheel!r}, "
                           f"expected {wheel!r}")
        return stamps, floats
    stamps = np.empty(len(raws), dtype=np.int64)
    floats = np.empty((len(raws), k))
    for i, (_, raw) in enumerate(raws):
        msg = _b._deserialize(store, raw, msgtype, path, topic, first + i)
        stamps[i] = msg.header.stamp.sec * _b._NS + msg.header.stamp.nanosec
        floats[i] = np.concatenate([np.ravel(x) for x in _b._float_fields(msg, msgtype)])[:k] \
            if msgtype != VECTOR_TYPE else (msg.vector.x, msg.vector.y, msg.vector.z)
    return stamps, floats


class DriveStream:
    """A drive bag read in windows (module docstring).

    Attributes
    ----------
    n : int
        Samples per wheel (metadata.yaml, checked while reading).
    t0, sample_period : float
        First stamp [s] and ``(t[-1] - t[0]) / (n - 1)`` [s] (as ``two_step`` computes it).
    has_reference : bool
        The bag has ``/truth/chassis/state`` and ``/truth/<w>/state`` with the drive's stamps.
    has_states : bool
        The bag holds ``/spindle/<w>/state`` (step 1 done already).
    topics : dict
        Every topic and its type.
    """

    def __init__(self, path, *, use_reference: bool = True):
        self.path = path = Path(path)
        reader = _b._open_reader(path)
        try:
            self.topics = types = _b._topic_types(reader)
            present = [w for w in WHEELS if wrench_topic(w) in types]
            missing = [w for w in WHEELS if w not in present]
            if missing:
                raise BagError(f"{path}: topic {wrench_topic(missing[0])} missing (wheels present: "
                               f"{', '.join(present) or 'none'}; topics in bag: "
                               f"{', '.join(sorted(types)) or 'none'})")
            for w in WHEELS:
                _b._check_type(path, wrench_topic(w), types[wrench_topic(w)], WRENCH_TYPE)
                _b._check_digest(reader, path, wrench_topic(w))
            self.counts = {c.topic: 0 for c in reader.connections}
            for c in reader.connections:
                self.counts[c.topic] += c.msgcount
            self.partial = _b._custom_data(reader).get(_b.PARTIAL_KEY)
        finally:
            reader.close()
        self.n = self.counts[wrench_topic("fl")]
        self.has_states = any(_b.state_topic(w) in types for w in WHEELS)
        ref = [CHASSIS_TOPIC] + [truth_topic(w, "state") for w in WHEELS]
        self.has_reference = use_reference and all(
            types.get(t) == STATE_TYPE and self.counts.get(t) == self.n for t in ref)
        self.torque_topics = [truth_topic(w, "drive_torque") for w in WHEELS]
        self.has_torque = self.has_reference and all(
            types.get(t) == VECTOR_TYPE and self.counts.get(t) == self.n for t in self.torque_topics)
        self.store = _b.typestore()
        self._scan_stamps()

    # ---------------------------------------------------------------- pass 1
    def _messages(self, topics):
        """``(topic, log time, CDR bytes)`` of ``topics``: per topic in storage order, the
        topics interleaved by groups of chunks (``io.mcapfast.read_raw_groups``: no rosbags
        record parsing and heap merge per message), else as rosbags' reader yields them."""
        reader = _b._open_reader(self.path, shared=False)     # (a generator: its own reader)
        conns = [c for c in reader.connections if c.topic in topics]
        seen = {t: 0 for t in topics}
        current = None
        try:
            from roadcalc_ros.io.mcapfast import read_raw_groups
            by_rosbags = False
            for group in read_raw_groups(reader, list(topics), conns, GROUP_BYTES):
                if group is None:        # a layout or chunk it does not take: rosbags reads the
                    by_rosbags = True    # rest (and says what is wrong)
                    break
                for current, raw in group.items():
                    for logtime, data in raw:
                        yield current, logtime, data
                    seen[current] += len(raw)
            if by_rosbags:
                skip = dict(seen)        # per topic the storage order is the same: skip those
                for conn, logtime, raw in reader.messages(connections=conns):   # yielded
                    current = conn.topic
                    if skip[current]:
                        skip[current] -= 1
                        continue
                    yield current, logtime, raw
                    seen[current] += 1
        except BagError:
            raise
        except Exception as err:
            where = (f"after topic {current} sample {seen[current] - 1}" if current
                     else "before the first message")
            raise BagError(f"{self.path}: corrupt or truncated storage "
                           f"({_b._storage_names(self.path)}) {where}: {err}") from None
        finally:
            reader.close()
        for t in topics:
            if seen[t] != self.counts[t]:
                raise BagError(f"{self.path}: topic {t}: metadata.yaml counts {self.counts[t]} "
                               f"messages but the storage yielded {seen[t]} (truncated file, or "
                               f"metadata QoS/type differing from the MCAP channel)")

    def _scan_stamps(self):
        topic = wrench_topic("fl")
        if self.n == 0:
            raise BagError(f"{self.path}: topic {topic} is empty (0 messages)")
        parts, batch, got = [], [], 0
        for _, _, raw in self._messages([topic]):
            batch.append((0, raw))
            if len(batch) == 65536:
                parts.append(_decode(self.store, self.path, topic, WRENCH_TYPE, batch, 6, got)[0])
                got += len(batch)
                batch = []
        if batch:
            parts.append(_decode(self.store, self.path, topic, WRENCH_TYPE, batch, 6, got)[0])
        self.stamps_ns = np.concatenate(parts)
        self.period_ns = _b._check_stamps(self.path, topic, self.stamps_ns)
        t_ends = _b._ns_to_seconds(self.stamps_ns[[0, -1]])
        self.t0 = float(t_ends[0])
        self.sample_period = float((t_ends[1] - t_ends[0]) / (self.n - 1))

    # ---------------------------------------------------------------- pass 2
    def windows(self, window: int):
        """Yield :class:`DriveWindow` s of ``window`` samples (the last may be shorter)."""
        window = int(window)
        wt = [wrench_topic(w) for w in WHEELS]
        rt = ([CHASSIS_TOPIC] + [truth_topic(w, "state") for w in WHEELS]) \
            if self.has_reference else []
        tt = self.torque_topics if self.has_torque else []
        topics = wt + rt + tt
        pending = {t: [] for t in topics}
        done = 0
        for topic, logtime, raw in self._messages(topics):
            pending[topic].append((logtime, raw))
            if all(len(pending[t]) >= window for t in topics):
                yield self._window(pending, wt, rt, tt, done, window)
                done += window
        rest = self.n - done
        if rest > 0:
            yield self._window(pending, wt, rt, tt, done, rest)

    def _window(self, pending, wt, rt, tt, first, m):
        path, store = self.path, self.store
        raws = {}
        for t in pending:
            if len(pending[t]) < m:
                raise BagError(f"{path}: topic {t} has {first + len(pending[t])} messages, "
                               f"{wt[0]} has {first + m}: the topics must share stamps")
            raws[t], pending[t] = pending[t][:m], pending[t][m:]
        ref_ns = self.stamps_ns[first:first + m]
        W = np.empty((4, m, 6))
        for j, (w, topic) in enumerate(zip(WHEELS, wt)):
            ns, f = _decode(store, path, topic, WRENCH_TYPE, raws[topic], 6, first, None)
            self._check(topic, ns, ref_ns, first)
            bad = ~np.isfinite(f)
            if bad.any():
                i, c = np.argwhere(bad)[0]
                raise BagError(f"{path}: topic {topic}: non-finite wrench {f[i, c]} at sample "
                               f"{first + i} (wheel {w}, channel {WRENCH_CHANNELS[c]})")
            W[j] = f
        win = DriveWindow(first=first, stamps_ns=ref_ns, t=_b._ns_to_seconds(ref_ns), wrench=W)
        if rt:
            states = []
            for topic, who in zip(rt, ("chassis",) + WHEELS):
                ns, f = _decode(store, path, topic, STATE_TYPE, raws[topic], 18, first, who)
                self._check(topic, ns, ref_ns, first)
                bad = ~np.isfinite(f[:, :12])
                if bad.any():
                    i, c = np.argwhere(bad)[0]
                    raise BagError(f"{path}: topic {topic}: non-finite value {f[i, c]} at sample "
                                   f"{first + i} ({'position' if c < 6 else 'velocity'}[{c % 6}])")
                states.append(f)
            win.pose = np.ascontiguousarray(states[0][:, :6])
            win.spin = np.ascontiguousarray(np.stack([s[:, 4] for s in states[1:]], axis=1))
            if first == 0:
                head = {"chassis_pose": states[0][:, :6], "chassis_velocity": states[0][:, 6:12],
                        "spindle_pos": np.stack([s[:, :6] for s in states[1:]]),
                        "spindle_vel": np.stack([s[:, 6:12] for s in states[1:]]),
                        "drive_torque": None}
                if tt:
                    tq = [_decode(store, path, t, VECTOR_TYPE, raws[t], 3, first)[1][:, 1]
                          for t in tt]
                    head["drive_torque"] = np.sum(np.stack(tq), axis=0)
                win.head = head
        return win

    def _check(self, topic, ns, ref_ns, first):
        tol = _b.UNIFORM_RTOL * self.period_ns + 1.0
        diff = np.abs(ns - ref_ns) > tol
        if diff.any():
            i = int(np.argmax(diff))
            raise BagError(f"{self.path}: topic {topic} sample {first + i}: stamp "
                           f"{ns[i] * 1e-9:.9f} s differs from {wrench_topic('fl')} "
                           f"({ref_ns[i] * 1e-9:.9f} s): the topics must share stamps")

    def last_chassis_speed(self) -> float:
        """Forward speed of the chassis at the reference's last sample [m/s] (one pass over
        ``/truth/chassis/state``)."""
        last = None
        for _, _, raw in self._messages([CHASSIS_TOPIC]):
            last = raw
        _, f = _decode(self.store, self.path, CHASSIS_TOPIC, STATE_TYPE, [(0, last)], 18,
                       self.n - 1)
        psi, vx, vy = f[0, 5], f[0, 6], f[0, 7]
        return float(vx * np.cos(psi) + vy * np.sin(psi))


#: decompressed chunk bytes :func:`copy_topics` holds at a time
COPY_GROUP_BYTES = 64 << 20


def copy_topics(path, writer, topics) -> dict[str, int]:
    """Copy the raw messages of ``topics`` (name -> type) from bag ``path`` into an open
    :class:`~roadcalc_ros.io.bags.BagWriter` (CDR bytes as stored).

    By groups of chunks (``io.mcapfast.read_raw_groups``: records cut out with numpy, written
    as MCAP records in bulk by ``io.mcapwrite.write_rows``; memory: one group of about
    :data:`COPY_GROUP_BYTES`), else (a file layout it does not take) message by message
    through rosbags.  Either way the counts are checked against metadata.yaml."""
    path = Path(path)
    reader = _b._open_reader(path)
    counts = {t: 0 for t in topics}
    try:
        conns = [c for c in reader.connections if c.topic in topics]
        out = {t: writer._conn(t, m) for t, m in topics.items()}
        if _copy_grouped(path, reader, writer, topics, conns, out, counts):
            return counts
        w = writer._writer
        skip = dict(counts)       # copied by groups already (per topic the same order)
        for conn, logtime, raw in reader.messages(connections=conns):
            if skip[conn.topic]:
                skip[conn.topic] -= 1
                continue
            w.write(out[conn.topic], logtime, raw)
            counts[conn.topic] += 1
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"{path}: corrupt or truncated storage while copying "
                       f"{', '.join(topics)}: {err}") from None
    finally:
        reader.close()
    return counts


def _copy_grouped(path, reader, writer, topics, conns, out, counts) -> bool:
    """:func:`copy_topics` by groups of chunks; False when a group could not be read that way
    (``counts``: the messages copied before it)."""
    from roadcalc_ros.io.mcapfast import read_raw_groups
    from roadcalc_ros.io.mcapwrite import write_rows

    w = writer._writer
    for group in read_raw_groups(reader, list(topics), conns, COPY_GROUP_BYTES):
        if group is None:         # rosbags copies the rest (counts: what is written already)
            return False
        for t, raw in group.items():
            if not len(raw):
                continue
            if raw.rows is not None:
                write_rows(writer, out[t], raw.ns, raw.rows)
            else:
                for stamp, blob in zip(raw.ns.tolist(), raw.blobs):
                    w.write(out[t], stamp, blob)
            counts[t] += len(raw)
    for t in topics:
        want = sum(c.msgcount for c in conns if c.topic == t)
        if counts[t] != want:
            raise BagError(f"{path}: topic {t}: metadata.yaml counts {want} messages but the "
                           f"storage yielded {counts[t]} while copying")
    return True



def read_topics_batched(path, topics, *, msgtypes=None, batch: int = 32768, drop=None):
    """:func:`roadcalc_ros.io.bags.read_topics_arrays` (same result, same checks and errors) with
    the raw messages decoded in batches while reading: the memory is the arrays plus one batch
    of raw messages and decoded objects, not every message at once (a 10-minute drive's
    sensors at the transducer rate: 1.2 M JointState and Imu messages each).  ``drop``: topic
    -> field keys not kept (not needed by the caller)."""
    import re

    path = Path(path)
    topics = list(dict.fromkeys(topics))
    msgtypes = dict(msgtypes or {})
    reader = _b._open_reader(path)
    parts = {t: _Merge() for t in topics}
    try:
        types = _b._topic_types(reader)
        store = _b.typestore()
        for topic in topics:
            if topic not in types:
                raise BagError(f"{path}: topic {topic} missing (topics in bag: "
                               f"{', '.join(sorted(types)) or 'none'})")
            if topic in msgtypes:
                _b._check_type(path, topic, types[topic], msgtypes[topic])
            if types[topic] not in store.fielddefs:
                _b._register_from_bag(store, reader, path, topic)
            _b._check_digest(reader, path, topic)
        conns = [c for c in reader.connections if c.topic in topics]
        for t in topics:
            parts[t].total = sum(c.msgcount for c in conns if c.topic == t)
        pending = {t: [] for t in topics}
        done = {t: 0 for t in topics}

        def flush(topic):
            raws, off = pending[topic], done[topic]
            try:
                batch = _b._decode_topic(store, path, topic, types[topic], raws)
                for k in (drop or {}).get(topic, ()):
                    batch[1].pop(k, None)
            except BagError as err:       # sample index within the batch -> within the topic
                raise BagError(re.sub(r"sample (\d+):",
                                      lambda m: f"sample {int(m.group(1)) + off}:", str(err),
                                      count=1)) from None
            parts[topic].append(batch)
            done[topic] += len(raws)
            pending[topic] = []

        current = None
        if conns:                          # (rosbags reads every connection when given none)
            try:
                for conn, logtime, raw in reader.messages(connections=conns):
                    current = conn.topic
                    pending[current].append((logtime, raw))
                    if len(pending[current]) >= batch:
                        flush(current)
            except BagError:
                raise
            except Exception as err:
                where = (f"after topic {current} sample "
                         f"{done[current] + len(pending[current]) - 1}" if current
                         else "before the first message")
                err = " ".join(str(err).split())
                raise BagError(f"{path}: corrupt or truncated storage ({_b._storage_names(path)}) "
                               f"{where}: {err}{_b._REPAIR_HINT.format(path=path)}") from None
        for topic in topics:
            expected = sum(c.msgcount for c in conns if c.topic == topic)
            got = done[topic] + len(pending[topic])
            if got != expected:
                raise BagError(
                    f"{path}: topic {topic}: metadata.yaml counts {expected} messages but the "
                    f"storage yielded {got} (truncated file, or metadata QoS/type differing from "
                    "the MCAP channel)" + _b._REPAIR_HINT.format(path=path))
            if pending[topic] or parts[topic].t is None:
                flush(topic)
    finally:
        reader.close()
    return {t: parts[t].result() for t in topics}


class _Merge:
    """The batches of one topic as one decode of all its messages gives them: numeric arrays
    written into arrays of the topic's message count as they come (no second copy at the end),
    the rest (strings, ragged sequences) concatenated at the end (:func:`_merge_parts`)."""

    def __init__(self):
        self.total = 0
        self.n = 0
        self.t = None
        self.full = {}            # key -> preallocated numeric array
        self.parts = []           # (t, fields) of the other keys, per batch

    def append(self, batch):
        t, fields = batch
        m = t.shape[0]
        if self.t is None:
            self.keys = list(fields)
            self.t = np.empty(max(self.total, m), dtype=t.dtype)
            for k, v in fields.items():
                if isinstance(v, np.ndarray) and v.dtype.kind in "fiub" and v.ndim >= 1:
                    self.full[k] = np.empty((self.t.shape[0],) + v.shape[1:], dtype=v.dtype)
        if self.n + m > self.t.shape[0]:          # (more than metadata said: checked later)
            self.t = np.concatenate((self.t[:self.n], np.empty(m, dtype=self.t.dtype)))
            for k in self.full:
                a = self.full[k]
                self.full[k] = np.concatenate((a[:self.n], np.empty((m,) + a.shape[1:],
                                                                     dtype=a.dtype)))
        rest = {}
        for k, v in fields.items():
            a = self.full.get(k)
            if a is not None and isinstance(v, np.ndarray) and v.shape[1:] == a.shape[1:] \
                    and v.dtype == a.dtype:
                a[self.n:self.n + m] = v
                continue
            if a is not None:                      # no longer uniform: back to parts
                del self.full[k]
                done = a[:self.n]
                for p, (s0, s1) in zip(self.parts, self._spans()):
                    p[1][k] = done[s0:s1]
            rest[k] = v
        self.t[self.n:self.n + m] = t
        self.parts.append((t[:0], rest, m))
        self.n += m

    def _spans(self):
        s0 = 0
        for p in self.parts:
            yield s0, s0 + p[2]
            s0 += p[2]

    def result(self):
        t = self.t[:self.n]
        fields = {}
        if self.parts:
            other = _merge_parts([(np.empty(p[2]), p[1]) for p in self.parts]) \
                if any(p[1] for p in self.parts) else (None, {})
            for k in self.keys:
                fields[k] = self.full[k][:self.n] if k in self.full else other[1][k]
        return t, fields


def _merge_parts(parts):
    """Concatenate the (t, fields) of batches as one decode of all messages would give them."""
    if len(parts) == 1:
        return parts[0]
    t = np.concatenate([p[0] for p in parts])
    fields = {}
    for key in parts[0][1]:
        vals = [p[1][key] for p in parts]
        if all(isinstance(v, np.ndarray) for v in vals) and \
                len({v.shape[1:] for v in vals}) == 1:
            fields[key] = np.concatenate(vals)
        else:                              # ragged across batches: one array per message
            rows = []
            for v in vals:
                rows.extend(list(v))
            fields[key] = [np.asarray(r) for r in rows]
    return t, fields
