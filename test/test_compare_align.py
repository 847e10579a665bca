"""Issue 14: `roadcalc compare --align position|time|none` (default position when both bags hold
wheel positions), and it says which alignment and which overlap it used.

Analytic case: both drives see the same road load f(x) along the wheel path, but drive at
different speeds; aligned by position the loads agree to the cubic interpolation error, sample
by sample they do not."""
from __future__ import annotations

import json

import numpy as np
import pytest

from roadcalc_ros.cli import main
from roadcalc_ros.io.bags import BagWriter


def drive(path, speed, n, h=1e-3, x0=0.0):
    t = h * np.arange(n)
    x = x0 + speed * t + 0.02 * np.sin(2 * np.pi * 0.5 * t)         # monotone wheel-centre x
    pos = np.zeros((4, n, 6))
    pos[:, :, 0] = x
    W = np.zeros((4, n, 6))
    W[:, :, 2] = 4000.0 + 300.0 * np.sin(2 * np.pi * x / 1.7)[None]   # Fz = f(x), wavelength 1.7 m
    W[:, :, 0] = 50.0 * np.cos(2 * np.pi * x / 2.3)[None]
    with BagWriter(path) as wr:
        wr.write_wrenches(t, W)
        wr.write_states(t, pos, np.zeros_like(pos), np.zeros_like(pos))
    return path


def compare(capsys, *args):
    assert main(["compare", *map(str, args), "--json"]) == 0
    cap = capsys.readouterr()
    return json.loads(cap.out), cap.err


def test_position_alignment_recovers_equal_road_loads(tmp_path, capsys):
    ref = drive(tmp_path / "ref", 14.2, 3000)       # faster: reaches every position of sim
    sim = drive(tmp_path / "sim", 13.9, 2500)
    r, err = compare(capsys, ref, sim)
    assert "alignment position" in err and "compared 2500 samples" in err     # default, overlap
    assert max(r[w]["Fz"]["rms_error"] for w in r) < 1e-6
    assert max(r[w]["Fz"]["correlation"] for w in r) > 1 - 1e-9
    r, err = compare(capsys, ref, sim, "--align", "time")
    assert "alignment time" in err and "samples 0..2499 of 3000" in err
    assert min(r[w]["Fz"]["rms_error"] for w in r) > 0.03     # 0.07: the 300 N wave out of phase
    r, err = compare(capsys, ref, sim, "--align", "none", "--skip", "0.5")
    assert "alignment none" in err and "compared 2000 samples" in err


def test_time_alignment_starts_at_the_common_stamp_and_auto_falls_back(tmp_path, synthetic_bag, capsys):
    r, err = compare(capsys, synthetic_bag, synthetic_bag)          # no wheel positions: time
    assert "alignment time" in err
    assert max(r[w]["Fz"]["rms_error"] for w in r) == 0.0
    assert main(["compare", str(synthetic_bag), str(synthetic_bag), "--align", "position"]) == 2
    assert "needs wheel positions" in capsys.readouterr().err
