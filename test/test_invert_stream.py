"""The streamed ``roadcalc invert`` (issue 10, point 3): equal to the whole-array path, bounded
pieces (windowed guidance table, inverters releasing states), bad input mid-stream."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS

REF = Path(__file__).resolve().parents[1] / "bags" / "ref_isoC_50kmh_10s"


def _raw(path):
    from roadcalc_ros.io.bags import _open_reader, _read_raw
    r = _open_reader(Path(path))
    try:
        topics = sorted(r.topics)
        return {t: [(lt, bytes(b)) for lt, b in v] for t, v in _read_raw(r, Path(path), topics).items()}
    finally:
        r.close()


def test_stream_equals_whole_array_on_reference_drive(tmp_path, monkeypatch):
    """Small windows (777 samples, not a divisor of the drive) against --no-stream: every
    message byte-identical except the profiles, which agree to 1e-9 of their range (rounding of
    the inverters' windowed FIR/recursion); the default switches to streaming above the
    threshold."""
    from roadcalc_ros.cli.invert import invert_bag
    from roadcalc_ros.io import invert_stream
    from roadcalc_ros.io.bags import read_drive

    whole = invert_bag(REF, tmp_path / "whole", stream=False, guide="truth")
    monkeypatch.setattr(invert_stream, "STREAM_ABOVE", 5000)       # the drive has 10001
    streamed = invert_bag(REF, tmp_path / "str", window=777, guide="truth")
    assert streamed.get("streamed") and "streamed" not in whole
    assert streamed["samples"] == whole["samples"] == 10001
    assert streamed["residual_max"] == pytest.approx(whole["residual_max"], rel=1e-6)
    a, b = _raw(tmp_path / "whole"), _raw(tmp_path / "str")
    assert sorted(a) == sorted(b)
    for topic in a:
        if topic.startswith("/road/"):
            continue
        assert a[topic] == b[topic], topic
    da, db = read_drive(tmp_path / "whole"), read_drive(tmp_path / "str")
    assert np.array_equal(da.stamps_ns, db.stamps_ns)
    for w in WHEELS:
        ua, ub = da.profiles[w], db.profiles[w]
        err = np.abs(ua - ub).max(axis=0) / np.abs(ua).max(axis=0)
        assert err.max() <= 1e-9, (w, err)
        assert err.max() > 0 or np.array_equal(ua, ub)


def test_nan_mid_stream_exits_2_and_leaves_nothing(tmp_path, capsys):
    from roadcalc_ros.cli import main
    from roadcalc_ros.io.bags import BagWriter, read_drive

    d = read_drive(REF)
    W = d.wrench_array()[:, :3000].copy()
    W[1, 1700, 2] = np.nan
    bag = tmp_path / "nan_drive"
    with BagWriter(bag, validate=False) as wr:
        wr.write_wrenches(d.t[:3000], W)
    out = tmp_path / "out"
    rc = main(["invert", str(bag), "-o", str(out), "--speed", "50", "--stream",
               "--window", "500"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "/spindle/fr/wrench" in err[0] and "sample 1700" in err[0] \
        and "Fz" in err[0], err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan_drive"]   # no temp dir left


def test_drive_with_sensors_is_not_streamed_by_truth(tmp_path, monkeypatch, capsys):
    """The streamed path guides by /truth only: a long drive with sensors is inverted whole
    (guided by its sensors, never by the truth), and an explicit --stream is refused (exit 2)."""
    from roadcalc_ros.cli import main
    from roadcalc_ros.io import invert_stream

    monkeypatch.setattr(invert_stream, "STREAM_ABOVE", 5000)       # the drive has 10001
    out = tmp_path / "out"
    rc = main(["invert", str(REF), "-o", str(out), "--stream"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--stream" in err[0] and "ins" in err[0], err
    assert not out.exists()


def test_stream_table_equals_whole_drive_table():
    """The windowed guidance table gives step 1's whole-drive values bit for bit."""
    from roadcalc_ros.core.method.step1 import _RefTable
    from roadcalc_ros.core.method.streaming import StreamTable

    rng = np.random.default_rng(3)
    r = np.cumsum(rng.standard_normal((1203, 6)), axis=0)
    h = 1 / 2000
    ref = _RefTable(r, h, 0.0, "reference", 6)
    for win in (2, 7, 500):
        tab = StreamTable(h, "reference", 6)
        k2 = 0
        for s in range(0, r.shape[0], win):
            tab.extend(r[s:s + win])
            if s + win >= r.shape[0]:
                tab.close()
            top = 2 * (r.shape[0] - 1) if tab.closed else 2 * (min(s + win, r.shape[0]) - 2)
            while k2 <= top:
                assert np.array_equal(tab.at(k2), ref.at(k2)), (win, k2)
                k2 += 1
        assert k2 == 2 * r.shape[0] - 1
    with pytest.raises(ValueError, match="sample 3 needed"):
        t = StreamTable(h, "reference", 6)
        t.extend(r[:3])
        t.at(4)                      # node 2's rate needs sample 3 (or the end of the drive)


@pytest.mark.parametrize("model", ["diagonal", "nonlinear"])
def test_inverter_release_states_same_profiles(model):
    """Windows with release_states give the profiles and states of one push without it."""
    from roadcalc_ros.io.config import load_surrogate
    from roadcalc_ros.core.models.surrogates import from_config

    cfg = load_surrogate(None if model == "diagonal" else
                         str(REF.parents[1] / "config" / "surrogate_nl.yaml"))
    sur = from_config(cfg)
    assert sur.name == model
    n, h = 900, 1e-3
    t = np.arange(n) * h
    q = np.column_stack([0.01 * np.sin(2 * np.pi * f * t) for f in (1, 2, 3, 4, 5, 6)])
    v = np.gradient(q, h, axis=0)
    a = np.gradient(v, h, axis=0)
    w = np.column_stack([100 * np.sin(2 * np.pi * 3 * t + c) for c in range(6)])
    w[:, 2] += 4000.0
    one = sur.inverter("fl", h)
    u1 = np.concatenate([one.push(q, v, a, w)[1], one.finish()[1]])
    qb1, vb1 = one.state()
    inv = sur.inverter("fl", h)
    us, qbs = [], []
    for s in range(0, n, 97):
        f, u = inv.push(q[s:s + 97], v[s:s + 97], a[s:s + 97], w[s:s + 97])
        us.append(u)
        qb, _ = inv.state()
        assert inv.state_offset == sum(x.shape[0] for x in qbs)
        qbs.append(qb)
        inv.release_states()
    us.append(inv.finish()[1])
    qbs.append(inv.state()[0])
    u2, qb2 = np.concatenate(us), np.concatenate(qbs)
    assert u2.shape == u1.shape == (n, 6) and qb2.shape == qb1.shape
    scale = np.abs(u1).max(axis=0)
    assert (np.abs(u2 - u1).max(axis=0) / scale).max() <= 1e-9
    assert np.abs(qb2 - qb1).max() <= 1e-9 * np.abs(qb1).max()
