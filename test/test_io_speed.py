"""Issue 12 (bag I/O, burst): the fast paths give exactly what the message-by-message paths give.

- ``io.mcapfast.read_raw`` (numpy over the MCAP chunk index) yields the same (log time, bytes)
  per topic, in the same order, as rosbags' reader: on the shipped multi-file drive, on a
  zstd-compressed bag and on a bag of several chunks.
- the probed decode of a topic outside the fixed types (JointState) equals deserialising every
  message; ``BagWriter.write_messages`` of one layout writes the typestore's bytes; the
  recorder's repeated ``append_*`` with a cached template writes the typestore's bytes.
- step 1 with callable guide references (the live sensor guidance's GuidanceTable) runs the
  compiled loop and equals the reference path bit for bit.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.io import bags
from roadcalc_ros.io.bags import BagWriter, read_topics_arrays

REPO = Path(__file__).resolve().parents[1]
DRIVE = REPO / "bags" / "ref_isoC_50kmh_10s"
DT = 1e-3


def _raw_both(path, monkeypatch):
    from roadcalc_ros.io import mcapfast
    reader = bags._open_reader(Path(path))
    try:
        topics = [c.topic for c in reader.connections]
        fast = mcapfast.read_raw(reader, topics, reader.connections)
        with monkeypatch.context() as m:
            m.setattr(bags, "_FAST_PATH", False)
            slow = bags._read_raw(reader, Path(path), topics)
    finally:
        reader.close()
    return topics, fast, slow


def _assert_same_raw(topics, fast, slow):
    assert fast is not None
    for tp in topics:
        assert len(fast[tp]) == len(slow[tp]), tp
        assert [(k, bytes(b)) for k, b in fast[tp]] == [(k, bytes(b)) for k, b in slow[tp]], tp


def test_mcapfast_equals_rosbags_on_the_shipped_drive(monkeypatch):
    topics, fast, slow = _raw_both(DRIVE, monkeypatch)
    assert len(topics) >= 29 and sum(len(slow[t]) for t in topics) > 250_000
    _assert_same_raw(topics, fast, slow)


@pytest.mark.parametrize("compress", [None, "zstd"])
def test_mcapfast_equals_rosbags_on_several_chunks(tmp_path, monkeypatch, compress):
    n = 5000                                   # 20k wrenches + states: several 1 MiB chunks
    t = np.arange(n) * DT
    rng = np.random.default_rng(3)
    with BagWriter(tmp_path / "b", compress=compress) as bw:
        bw.write_wrenches(t, rng.normal(size=(4, n, 6)))
        bw.write_states(t, *(rng.normal(size=(4, n, 6)) for _ in range(3)))
        bw.write_samples("/info", "std_msgs/msg/String", t[:1], {"data": "x" * 17})
    topics, fast, slow = _raw_both(tmp_path / "b", monkeypatch)
    _assert_same_raw(topics, fast, slow)


def test_mcapfast_declines_a_damaged_index(tmp_path, monkeypatch):
    """An index entry that does not point at its message record: None (rosbags reads it)."""
    from roadcalc_ros.io import mcapfast
    with BagWriter(tmp_path / "b") as bw:
        bw.write_wrenches(np.arange(50) * DT, np.ones((4, 50, 6)))
    reader = bags._open_reader(tmp_path / "b")
    try:
        storage = reader.storage.storages[0]
        chunk = storage.chunks[0]
        cid, off = next(iter(chunk.message_index_offsets.items()))
        real = storage.bio
        data = bytearray(Path(real.name).read_bytes())
        data[off + 15 + 8] ^= 0xFF              # first entry's record offset
        import io
        storage.bio = io.BytesIO(bytes(data))
        assert mcapfast.read_raw(reader, ["/spindle/fl/wrench"], reader.connections) is None
        storage.bio = real
    finally:
        reader.close()


def test_probed_decode_equals_deserialising_every_message(monkeypatch):
    """/spindle/joint_states (JointState: names, three sequences) through the probed layout."""
    topic = "/spindle/joint_states"
    fast = read_topics_arrays(DRIVE, [topic])[topic]
    with monkeypatch.context() as m:
        m.setattr(bags, "_FAST_PATH", False)
        slow = read_topics_arrays(DRIVE, [topic])[topic]
    np.testing.assert_array_equal(fast[0], slow[0])
    assert fast[1].keys() == slow[1].keys()
    for k in slow[1]:
        a, b = fast[1][k], slow[1][k]
        assert a.dtype == b.dtype and a.shape == b.shape, k
        np.testing.assert_array_equal(a, b)


def _js_bag(path, n, spin):
    with BagWriter(path) as bw:
        JS = bw.typestore.types["sensor_msgs/msg/JointState"]
        names, empty = list(WHEELS), np.zeros(0)
        bw.write_messages("/js", "sensor_msgs/msg/JointState", np.arange(n) * DT,
                          lambda i, header: JS(header=header, name=names, position=spin[i],
                                               velocity=empty, effort=empty))
        for j, w in enumerate(WHEELS):      # a recorder: many small appends per topic
            for k in range(0, n, 7):
                m = min(7, n - k)
                bw.append_wrenches(w, (np.arange(k, k + m) + 0.5) * DT, spin[k:k + m, :1] * np.ones(6))
                bw.append_profiles(w, (np.arange(k, k + m) + 0.5) * DT, spin[k:k + m, 1:2] * np.ones(6))


def test_write_messages_and_appends_write_the_typestores_bytes(tmp_path, monkeypatch):
    n = 300
    spin = np.random.default_rng(5).normal(size=(n, 4))
    _js_bag(tmp_path / "fast" / "x", n, spin)
    monkeypatch.setattr(bags, "_FAST_PATH", False)
    _js_bag(tmp_path / "slow" / "x", n, spin)
    assert (tmp_path / "fast/x/x.mcap").read_bytes() == (tmp_path / "slow/x/x.mcap").read_bytes()


@pytest.mark.parametrize("chunk", [1, 3, 50])
def test_live_step1_callable_guide_is_compiled_and_bit_identical(monkeypatch, chunk):
    """Step 1 with GuidanceTable callables (vehicle_node's sensor guidance): the compiled loop
    runs (no Python rhs call) and equals the reference path (ROADCALC_KERNELS=numpy)."""
    from roadcalc_ros.core import kernels
    from roadcalc_ros.core.method import step1 as S
    from roadcalc_ros.core.method.estimate import GuidanceTable
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.config import load_vehicle
    from roadcalc_ros.io.guidance import prepare_guidance

    if not kernels.available():
        pytest.skip("numba not installed: no compiled path to compare")
    drive = read_drive(DRIVE)
    g = prepare_guidance(DRIVE, drive, "ins", load_vehicle("ref"))
    n = 600 if chunk >= 50 else 120
    W = drive.wrench_array()[:, :n]
    ref, spin = g.guide.reference[:n], g.guide.spin_reference[:n]

    def live():
        table = GuidanceTable(float(drive.t[0]), drive.sample_period)
        guide = S.Guide(horizontal_bandwidth=g.guide.horizontal_bandwidth,
                        horizontal_damping=g.guide.horizontal_damping,
                        vertical_bandwidth=g.guide.vertical_bandwidth,
                        vertical_damping=g.guide.vertical_damping,
                        spin_bandwidth=g.guide.spin_bandwidth,
                        reference=table.pose, spin_reference=table.spin)
        s = S.Step1Stream(g.model, drive.sample_period, g.x0, guide=guide, t0=float(drive.t[0]))
        out, fed = [], 0
        for k0 in range(0, n, chunk):
            table.extend(ref[k0:k0 + chunk], spin[k0:k0 + chunk])
            out.append(s.push(W[:, fed:table.n_rows]))
            fed = table.n_rows
            table.release(s.n_emitted)
        table.close()
        out.append(s.finish())
        return [np.concatenate([p[i] for p in out], axis=1) for i in (1, 2, 3)]

    calls = []
    rhs = type(g.model)._rhs_lists
    monkeypatch.setattr(type(g.model), "_rhs_lists",
                        lambda self, *a: calls.append(1) or rhs(self, *a))
    old = kernels.use("compiled")
    try:
        fast = live()
        assert not calls                   # the Python rhs never ran
        kernels.use("numpy")
        slow = live()
        assert calls
    finally:
        kernels.use(old)
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a, b)
