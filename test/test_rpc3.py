"""RPC III reader and writer (roadcalc_ros.io.rpc3): round trips of every layout variant, and
agreement with two independent implementations, both test-only dependencies:

* ``rpc-reader`` 0.9 (N. Melin): reads little-endian files of whole groups. Its quirks, found
  here: it multiplies SHORT_INTEGER data by an extra ``INT_FULL_SCALE / 32768`` (0.05 %: MTS
  and rpc3-file take value = count x SCALE), ignores HALF_FRAMES and SAMPLES, misreads a partly
  filled last group (it reads only the frames that exist, while the file stores whole groups),
  and its time vector starts at DELTA_T instead of 0. It is compared on whole groups, with its
  factor taken out.
* ``rpc3-file`` 1.0.0rc6 (A. Martin): reads (SAMPLES honoured) and writes; our reader is also
  checked on files its writer made.
"""
from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from roadcalc_ros.io.rpc3 import (INT_FULL_SCALE, RECORD, Rpc3Error, Rpc3Writer, iter_blocks,
                                  read_header, read_rpc3, scales_for, write_rpc3)

rpc_reader = pytest.importorskip("rpc_reader.rpc_reader")
rpc3 = pytest.importorskip("rpc3")


def signals(n, nch, seed=0):
    """Band-limited random channels of different amplitudes (N-sized, like spindle loads)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    amp = 10.0 ** rng.uniform(0, 4, nch)
    x = np.stack([a * (np.sin(2 * np.pi * (1 + j) * t + j) + 0.3 * rng.standard_normal(n))
                  for j, a in enumerate(amp)], axis=1)
    x[:, 0] += 3700.0           # an offset channel (Fz-like)
    return x


def set_keyword(path, key, value):
    """Overwrite one header keyword's value in place (a header that lies)."""
    raw = bytearray(path.read_bytes())
    for i in range(0, len(raw), RECORD):
        if raw[i:i + 32].rstrip(b"\0") == key.encode():
            raw[i + 32:i + RECORD] = str(value).encode().ljust(96, b"\0")
            path.write_bytes(bytes(raw))
            return
    raise KeyError(key)


def quantised(x, scales):
    return np.rint(x / scales) * scales


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------
def test_float_round_trip_is_exact_float32(tmp_path):
    x = signals(3000, 5)
    p = tmp_path / "f.rsp"
    write_rpc3(p, [f"c{j}" for j in range(5)], ["N"] * 5, x, 1e-3, float32=True)
    h, y = read_rpc3(p)
    assert h.data_type == "FLOATING_POINT" and h.samples == 3000
    np.testing.assert_array_equal(y, x.astype(np.float32).astype(np.float64))


def test_short_integer_error_within_half_a_count_and_1_over_32767_of_full_scale(tmp_path):
    x = signals(5000, 6)
    p = tmp_path / "i.rsp"
    write_rpc3(p, [f"c{j}" for j in range(6)], ["kN"] * 6, x, 5e-4)
    h, y = read_rpc3(p)
    scale = h.scales
    np.testing.assert_allclose(scale, np.abs(x).max(axis=0) / INT_FULL_SCALE, rtol=1e-15)
    err = np.abs(y - x).max(axis=0)
    assert (err <= scale / 2 * (1 + 1e-12)).all()
    assert (err <= np.abs(x).max(axis=0) / 32767).all()
    # and the stored counts are exactly round(x / SCALE)
    np.testing.assert_array_equal(y, quantised(x, scale))


@pytest.mark.parametrize("layout", [
    dict(pts_per_frame=256, frames_per_group=1),
    dict(pts_per_frame=128, frames_per_group=4),                      # several frames per group
    dict(pts_per_frame=256, frames_per_group=2, half_frames=True),    # half frame at the end
    dict(pts_per_frame=100, frames_per_group=3, partitions=[2, 3]),   # partitions
    dict(pts_per_frame=64, frames_per_group=2, byteorder=">"),        # big-endian
    dict(pts_per_frame=256, frames_per_group=1, write_samples=False),  # no SAMPLES keyword
])
@pytest.mark.parametrize("n", [1024, 1100, 1])
def test_layout_round_trip(tmp_path, layout, n):
    x = signals(n, 5, seed=n)
    p = tmp_path / "v.rsp"
    scales = scales_for(x)
    with Rpc3Writer(p, [f"c{j}" for j in range(5)], ["N"] * 5, 2e-3, scales=scales, **layout) as w:
        for s in range(0, n, 333):
            w.write(x[s:s + 333])
    h = read_header(p)
    ppf = layout["pts_per_frame"]
    if layout.get("write_samples", True):
        assert h.samples == n
    else:   # without SAMPLES: whole frames (and the half frame), padded with the last value
        tail = n - (n // ppf) * ppf
        assert h.half_frames == 0
        assert h.samples == -(-n // ppf) * ppf
        assert tail == 0 or h.frames == -(-n // ppf)
    y = read_rpc3(p)[1]
    np.testing.assert_array_equal(y[:n], quantised(x, scales))
    # padding holds each channel's last value (no extra load cycle for a fatigue count)
    np.testing.assert_array_equal(y[n:], np.broadcast_to(quantised(x, scales)[-1], y[n:].shape))
    if layout.get("half_frames") and n == 1100:
        assert (h.frames, h.half_frames) == (4, 1)       # 4 x 256 + 76 <= 128: a half frame
    if layout.get("partitions"):
        assert h.partitions == [(1, 2), (3, 3)]
    # streaming in small blocks gives the same data
    parts = [b for _, b in iter_blocks(h, groups_per_block=1)]
    np.testing.assert_array_equal(np.vstack(parts), y)


def test_big_endian_equals_little_endian(tmp_path):
    x = signals(2048, 4)
    for fl in (False, True):
        pl, pb = tmp_path / f"le{fl}.rsp", tmp_path / f"be{fl}.rsp"
        write_rpc3(pl, list("abcd"), ["N"] * 4, x, 1e-3, float32=fl, pts_per_frame=512)
        write_rpc3(pb, list("abcd"), ["N"] * 4, x, 1e-3, float32=fl, pts_per_frame=512, byteorder=">")
        assert read_header(pb).params["FORMAT"] == "BINARY_IEEE_BIG_END"
        np.testing.assert_array_equal(read_rpc3(pl)[1], read_rpc3(pb)[1])
        # the data bytes are the byte-swapped little-endian ones
        hl, hb = read_header(pl), read_header(pb)
        dl = np.frombuffer(pl.read_bytes()[hl.data_offset:], hl.dtype)
        db = np.frombuffer(pb.read_bytes()[hb.data_offset:], hb.dtype)
        np.testing.assert_array_equal(dl, db)
        assert dl.tobytes() == db.byteswap().tobytes()


def test_non_ascii_descriptions_are_decoded(tmp_path):
    x = signals(300, 3)
    p = tmp_path / "u.rsp"
    names = ["Längskraft VL", "Moment µ-Achse", "轮力 Fz"]     # cp1252, cp1252, only UTF-8
    write_rpc3(p, names, ["kN", "N·m", "°"], x, 1e-3)
    raw = p.read_bytes()
    assert "Längskraft VL".encode("cp1252") in raw and "轮力 Fz".encode("utf-8") in raw
    h = read_header(p)
    assert [c.name for c in h.channels] == names
    assert [c.unit for c in h.channels] == ["kN", "N·m", "°"]
    # latin-1 bytes that are neither UTF-8 nor cp1252-defined still decode (0x81)
    set_keyword(p, "DESC.CHAN_1", "")
    raw = bytearray(p.read_bytes())
    i = raw.find(b"DESC.CHAN_1")
    raw[i + 32:i + 35] = b"A\x81B"
    p.write_bytes(bytes(raw))
    assert read_header(p).channels[0].name == "A\x81B"


def test_repeats_and_keywords_are_kept(tmp_path):
    p = tmp_path / "r.rsp"
    write_rpc3(p, ["a"], ["N"], np.ones((10, 1)), 1e-3, params={"REPEATS": 12, "TIME_TYPE": "DRIVE"},
               t0=12.5)
    h = read_header(p)
    assert h.repeats == 12 and h.params["TIME_TYPE"] == "DRIVE" and h.t0 == 12.5
    assert h.samples == 10            # REPEATS is a playback count: the data is not repeated
    np.testing.assert_allclose(h.times()[:3], [12.5, 12.501, 12.502])


# ------------------------------------------------------------------------------------------
# independent readers and writer
# ------------------------------------------------------------------------------------------
def read_with_rpc_reader(path):
    r = rpc_reader.ReadRPC(path)
    with contextlib.redirect_stdout(io.StringIO()):
        r.import_rpc_data_from_file()
    return r


@pytest.mark.parametrize("fpg", [1, 4])
@pytest.mark.parametrize("fl", [False, True])
def test_against_rpc_reader_on_whole_groups(tmp_path, fpg, fl):
    ppf = 256
    n = ppf * fpg * 3                   # whole groups: what rpc-reader reads right
    x = signals(n, 7, seed=fpg)
    p = tmp_path / "w.tim"
    write_rpc3(p, [f"ch {j}" for j in range(7)], ["N"] * 7, x, 1 / 2048, float32=fl,
               pts_per_frame=ppf, frames_per_group=fpg, partitions=[3, 4])
    ours = read_rpc3(p)[1]
    r = read_with_rpc_reader(p)
    theirs = np.asarray(r.get_data())
    if not fl:   # its extra factor INT_FULL_SCALE / 32768
        theirs = theirs * (32768 / INT_FULL_SCALE)
    np.testing.assert_allclose(theirs, ours, rtol=1e-12, atol=0)
    assert r.headers["DELTA_T"] == pytest.approx(1 / 2048, rel=1e-15)
    assert [r.channels[j]["Description"] for j in range(7)] == [f"ch {j}" for j in range(7)]
    # its time vector starts at DELTA_T (ours at 0)
    np.testing.assert_allclose(np.asarray(r.get_time()[0])[:2], [1 / 2048, 2 / 2048], rtol=1e-6)


def test_rpc_reader_misreads_a_partial_last_group_which_we_read(tmp_path):
    ppf, fpg = 128, 4
    n = ppf * fpg + ppf                 # one whole group + one frame of the second
    x = signals(n, 3)
    p = tmp_path / "partial.rsp"
    write_rpc3(p, ["a", "b", "c"], ["N"] * 3, x, 1e-3, float32=True, pts_per_frame=ppf,
               frames_per_group=fpg)
    ours = read_rpc3(p)[1]
    np.testing.assert_array_equal(ours, x.astype(np.float32))
    theirs = np.asarray(read_with_rpc_reader(p).get_data())
    np.testing.assert_array_equal(theirs[:ppf * fpg], ours[:ppf * fpg])   # first group agrees
    # in the last group it reads channel a's padding as channel b: the documented defect
    assert not np.array_equal(theirs[ppf * fpg:, 1], ours[ppf * fpg:, 1])


@pytest.mark.parametrize("n", [2048, 2500])
@pytest.mark.parametrize("fl", [False, True])
def test_against_rpc3_file_reader(tmp_path, n, fl):
    x = signals(n, 4)
    p = tmp_path / "x.rsp"
    write_rpc3(p, list("wxyz"), ["N", "kN", "m/s^2", "deg"], x, 1e-3, float32=fl,
               pts_per_frame=512, frames_per_group=2)
    ours = read_rpc3(p)[1]
    rpc3.progressbar = False
    chans, params = rpc3.read(str(p))
    assert [c.name for c in chans] == list("wxyz") and [c.unit for c in chans] == ["N", "kN", "m/s^2", "deg"]
    theirs = np.stack([c.data for c in chans], axis=1)
    assert theirs.shape == (n, 4)
    # it returns float32 (counts x SCALE rounded to float32)
    np.testing.assert_array_equal(theirs, ours.astype(np.float32))


@pytest.mark.parametrize("datatype", [int, float])
def test_files_written_by_rpc3_file_read_by_us(tmp_path, datatype):
    x = signals(3000, 3).astype(np.float32)
    rpc3.progressbar = False
    chans = [rpc3.Channel(name=f"k{j}", unit="N", dt=5e-4, data=x[:, j]) for j in range(3)]
    p = tmp_path / "theirs.rsp"
    rpc3.write(str(p), chans, datatype=datatype, pts_per_group=1024)
    h, ours = read_rpc3(p)
    assert h.samples == 3000 and h.delta_t == 5e-4 and [c.name for c in h.channels] == ["k0", "k1", "k2"]
    if datatype is float:
        np.testing.assert_array_equal(ours, x)
    else:
        # its own reader on its own file agrees with ours (it returns float32)
        theirs = np.stack([c.data for c in rpc3.read(str(p))[0]], axis=1)
        np.testing.assert_array_equal(theirs, ours.astype(np.float32))
        # within half a count of the data (its float32 arithmetic may round a tie either way)
        scale = h.scales
        assert (np.abs(ours - x) <= scale / 2 + np.abs(x) * 2.0**-23).all()


# ------------------------------------------------------------------------------------------
# bad files
# ------------------------------------------------------------------------------------------
@pytest.fixture
def good(tmp_path):
    p = tmp_path / "good.rsp"
    write_rpc3(p, ["a", "b", "c"], ["N"] * 3, signals(2048, 3), 1e-3, pts_per_frame=256,
               frames_per_group=2)
    return p


def test_truncated_file(good):
    raw = good.read_bytes()
    good.write_bytes(raw[:-1000])
    with pytest.raises(Rpc3Error, match=r"truncated: CHANNELS = 3, PTS_PER_GROUP = 512, FRAMES = 8 .*"
                                       r"data end in group 4 of 4, before sample 1536 of 2048"):
        read_header(good)
    good.write_bytes(raw + b"\0" * 3072)
    with pytest.raises(Rpc3Error, match="longer than its header says: .* need 17408 bytes, the file has 20480"):
        read_header(good)
    good.write_bytes(raw[:100])
    with pytest.raises(Rpc3Error, match="too short for an RPC III header"):
        read_header(good)


@pytest.mark.parametrize("key, value, message", [
    ("CHANNELS", 4, "CHANNELS = 4 but channel 4 has no DESC.CHAN_4"),
    ("CHANNELS", 2, "CHANNELS = 2 but the header describes channel 3"),
    ("PTS_PER_GROUP", 768, "truncated: CHANNELS = 3, PTS_PER_GROUP = 768, FRAMES = 8 .* need .* bytes"),
    ("PTS_PER_GROUP", 300, "PTS_PER_GROUP = 300 is not a multiple of PTS_PER_FRAME = 256"),
    ("FRAMES", 9, "truncated"),
    ("FRAMES", 6, "SAMPLES = 2048 exceeds the 1536 points per channel"),
    ("SAMPLES", 5000, "SAMPLES = 5000 exceeds"),
    ("DELTA_T", "fast", "DELTA_T = 'fast' is not a number"),
    ("DATA_TYPE", "DOUBLE", "DATA_TYPE = 'DOUBLE' not supported"),
    ("FORMAT", "ASCII", "FORMAT = 'ASCII' not supported"),
    ("PART.NCHAN_1", 2, "partition"),
])
def test_header_that_lies(good, key, value, message):
    set_keyword(good, key, value)
    with pytest.raises(Rpc3Error, match=message) as err:
        read_header(good)
    assert str(good) in str(err.value)


def test_not_an_rpc_file(tmp_path):
    p = tmp_path / "x.rsp"
    p.write_bytes(b"time,a\n" * 100)
    with pytest.raises(Rpc3Error, match="not an RPC III file"):
        read_header(p)


def test_writer_refuses_values_beyond_16_bit_and_leaves_no_file(tmp_path):
    p = tmp_path / "o.rsp"
    with pytest.raises(Rpc3Error, match=r"channel a: value 4000.0 at sample 1 exceeds 32752 counts of SCALE 0.1"):
        with Rpc3Writer(p, ["a"], ["N"], 1e-3, scales=[0.1]) as w:
            w.write(np.array([[1.0], [4000.0]]))
    assert not p.exists()
