"""Issue 12, less Python per window in the inversion and recorder callbacks: each fast path
gives what the general path gives.

- ``parse_window`` gives a valid window its :class:`Window` at once (one finite check over a
  strided view of all its arrays): the Window that ``window_from_msg``'s checks make of the
  same message (fields, arrays, stamp), for every kind, wheel and frame names of every length
  mod 8, rclpy's serialisation (its padding bytes between the arrays are not zero) and the
  nodes' encoder; a bad window (NaN or inf in any field, huge values, arrays of different
  lengths or not a multiple of 6, unknown wheel, bad period) gets none, and
  ``window_from_msg`` raises ``Window.from_flat``'s error for it as before;
- ``Aligner.pop`` of whole windows cut alike returns what its general path (searches,
  slices) returns for every cut, late start and uneven cut;
- the recorder's stamps made at the flush equal each window's stamp + round(i * period),
  window by window (one or several lengths and periods in a batch).
"""
from __future__ import annotations

import array

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from roadcalc_ros.io.stream import Aligner, Window, WindowError
from roadcalc_ros.msg import RoadProfileWindow, SpindleStateWindow, WrenchWindow
from roadcalc_ros.nodes import common
from roadcalc_ros.nodes.common import WindowEncoder, fill_window_msg, parse_window, window_from_msg

RNG = np.random.default_rng(2026)
FIELDS = {WrenchWindow: ("wrench",), SpindleStateWindow: ("position", "velocity", "acceleration"),
          RoadProfileWindow: ("displacement",)}


def _msg(cls, n, wheel="fl", frame=None, first=17, period=1e-3, final=False, scale=1.0):
    arrays = {f: scale * RNG.normal(size=(n, 6)) for f in FIELDS[cls]}
    m = fill_window_msg(cls(), wheel=wheel, first_sample=first, sample_period=period,
                        final=final, t0=0.0, stamp_ns=1_700_000_000_123_456_789 + first, **arrays)
    if frame is not None:
        m.header.frame_id = frame
    return m, arrays


def _full_check(raw):
    """The Window of window_from_msg's own checks (the message's eager Window set aside)."""
    eager, raw.window = raw.window, None
    try:
        return window_from_msg(raw, where="t")
    finally:
        raw.window = eager


def _same(a: Window, b: Window) -> None:
    assert (a.wheel, a.first_sample, a.sample_period, a.final, a.t0, a.n, a.end) == \
        (b.wheel, b.first_sample, b.sample_period, b.final, b.t0, b.n, b.end)
    assert a.arrays.keys() == b.arrays.keys()
    for f in a.arrays:
        assert a.arrays[f].shape == b.arrays[f].shape == (a.n, 6)
        assert a.arrays[f].tobytes() == b.arrays[f].tobytes()


@pytest.mark.parametrize("cls", list(FIELDS))
def test_eager_window_is_the_checked_window(cls):
    pads = set()
    for k in range(10):
        n = 1 + 7 * k
        m, arrays = _msg(cls, n, wheel=("fl", "fr", "rl", "rr")[k % 4], frame="f" * k,
                         first=2**33 + k, final=bool(k % 2))
        for data in (serialize_message(m),
                     WindowEncoder(cls).encode(wheel=m.wheel, first_sample=m.first_sample,
                                               sample_period=m.sample_period, final=m.final,
                                               t0=0.0, stamp_ns=1_700_000_000_123_456_789
                                               + m.first_sample, **arrays)):
            raw = parse_window(data, cls.__name__)
            assert raw is not None and raw.window is not None
            _same(raw.window, _full_check(raw))
            assert window_from_msg(raw, where="t") is raw.window
            for f in FIELDS[cls]:
                np.testing.assert_array_equal(raw.window.arrays[f], arrays[f])
                a = raw.window.arrays[f]
                assert a.flags.writeable and a.flags.aligned and a.flags.c_contiguous
            if len(FIELDS[cls]) > 1:        # the bytes between two arrays (length, padding)
                b = data[4:]
                o = b.find(arrays[FIELDS[cls][0]][-1].tobytes()) + 48
                pads.add(b[o + 4:o + 8])
    if len(FIELDS[cls]) > 1:
        assert len(pads) > 1, "rclpy's padding bytes were all zero: the view's gaps untested"


@pytest.mark.parametrize("case", ["nan", "inf", "-inf", "huge", "length", "mismatch", "wheel",
                                  "period", "inf period"])
@pytest.mark.parametrize("cls", list(FIELDS))
def test_bad_window_gets_no_eager_window_and_the_same_error(cls, case):
    fields = FIELDS[cls]
    for field in fields:                       # the bad value in each of the arrays
        m, _ = _msg(cls, 5, scale=1e300 if case == "huge" else 1.0)
        a = np.asarray(getattr(m, field)).copy()
        if case in ("nan", "inf", "-inf"):
            a[13] = float(case)
            setattr(m, field, array.array("d", a.tobytes()))
        elif case == "length":
            setattr(m, field, array.array("d", bytes(8 * 31)))
        elif case == "mismatch":
            setattr(m, field, array.array("d", bytes(8 * 24)))
        elif case == "wheel":
            m.wheel = "xx"
        elif case == "period":
            m.sample_period = 0.0
        elif case == "inf period":
            m.sample_period = float("inf")
        raw = parse_window(serialize_message(m), cls.__name__)
        assert raw is not None
        if case == "huge":                     # finite: valid (no overflow on the way)
            assert raw.window is not None
            _same(raw.window, _full_check(raw))
            continue
        if case == "mismatch" and len(fields) == 1:
            assert raw.window is not None      # (one array: any multiple of 6 is valid)
            continue
        assert raw.window is None
        with pytest.raises(WindowError) as got:
            window_from_msg(raw, where="topic t (first_sample 17)")
        with pytest.raises(WindowError) as ref:
            window_from_msg(m, where="topic t (first_sample 17)")
        assert str(got.value) == str(ref.value)
        if case == "nan":
            assert f"field '{field}' is not finite at sample 19 (channel 1" in str(got.value)


def _general_pop(al: Aligner):
    """Aligner.pop without its whole-window path."""
    saved = al._pop_whole
    al._pop_whole = lambda: None
    try:
        return al.pop()
    finally:
        al._pop_whole = saved


def _window(first, n, t0, field, rng, h=1e-3):
    return Window("fl", first, h, False, t0, {field: rng.normal(size=(n, 6))})


def _feed(pop, cuts_a, cuts_b, start_b=0):
    """Two streams cut at cuts_a / cuts_b (window lengths), b starting at start_b; the pops
    (first, {name: {field: array}}) after every add, and the aligner's final state."""
    al = Aligner(("a", "b"))
    rng = np.random.default_rng(7)   # the same data for both pops
    out = []
    wa, wb = [], []
    k = 0
    for n in cuts_a:
        wa.append(_window(k, n, 10.0 + k * 1e-3, "x", rng))
        k += n
    k = start_b
    for n in cuts_b:
        wb.append(_window(k, n, 10.0 + k * 1e-3, "y", rng))
        k += n
    order = sorted([(w.first_sample, 0, w) for w in wa] + [(w.first_sample, 1, w) for w in wb],
                   key=lambda x: (x[0], x[1]))
    for _, s, w in order:
        al.add("ab"[s], w)
        while (item := pop(al)) is not None:
            first, data = item
            out.append((first, {nm: {f: a.tobytes() for f, a in d.items()}
                                for nm, d in data.items()}, al.t0, al.start))
    return out, (al.start, al.t0, al.dropped, al.available())


@pytest.mark.parametrize("cuts_a,cuts_b,start_b", [
    ([50] * 6, [50] * 6, 0),           # cut alike: whole windows
    ([50] * 6, [50] * 6, 100),         # b starts late (a's first samples dropped)
    ([50, 30, 20, 50], [30, 70, 50], 0),
    ([1] * 40, [1] * 40, 0),
    ([7, 7, 7], [7, 14], 0),
])
def test_whole_window_pop_equals_the_general_pop(cuts_a, cuts_b, start_b):
    fast = _feed(lambda al: al.pop(), cuts_a, cuts_b, start_b)
    ref = _feed(_general_pop, cuts_a, cuts_b, start_b)
    assert fast == ref
    assert fast[0], "nothing popped"


def test_recorder_stamps_at_the_flush_equal_each_windows_stamps():
    from roadcalc_ros.nodes.recorder import RecorderNode

    class R:          # the two methods without a node
        _offsets: dict = {}
        _offsets_of = RecorderNode._offsets_of
        _stamps = RecorderNode._stamps
    r = R()
    base = 1_700_000_000_000_000_007
    for periods, lengths in (([1e-3] * 5, [50] * 5), ([1e-3] * 4, [50, 50, 17, 50]),
                             ([1e-3, 1e-3, 2.5e-3], [3, 3, 3]), ([1 / 3e3], [1]),
                             ([1 / 3e3] * 3, [40] * 3)):
        buf, ref, t = [], [], base
        for h, n in zip(periods, lengths):
            buf.append(("fl", t, n, h, {}))
            ref.append(t + np.round(np.arange(n) * (h * 1e9)).astype(np.int64))
            t += int(round(n * h * 1e9)) + 11
        got = r._stamps(buf)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, np.concatenate(ref))
