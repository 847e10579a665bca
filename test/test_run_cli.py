"""`roadcalc run` (issue 5): the suite in one process writes what `roadcalc invert` writes; SIGINT
leaves a valid bag with all samples so far, marked partial."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive, read_topic_arrays

pytestmark = pytest.mark.dds
REPO = Path(__file__).resolve().parents[1]


def test_run_equals_invert(ref_bag, ref_inverted_truth, tmp_path):
    env = dict(os.environ)
    inv, run = ref_inverted_truth, tmp_path / "run"     # `roadcalc invert BAG --guide truth`
    p = subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", "run", str(ref_bag), "-o", str(run),
                        "--window", "64", "--no-check", "--guide", "truth"], cwd=REPO, env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "x real time" in p.stdout and "10001 samples" in p.stdout
    a, b = read_drive(inv), read_drive(run)
    assert b.partial is None
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    for w in WHEELS:
        np.testing.assert_array_equal(a.wrench[w], b.wrench[w])
        for x, y in zip(a.states[w], b.states[w]):
            np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9 * np.abs(x).max())
        np.testing.assert_allclose(b.profiles[w], a.profiles[w], rtol=1e-9,
                                   atol=1e-9 * np.abs(a.profiles[w]).max())


def test_sensor_guided_run_checks_theorem2(ref_bag, tmp_path):
    """The main job as setup.sh runs it: the shipped drive's INS guides step 1 (auto), and the
    Theorem-2 check drives system AB with the same sensor guidance: the profiles reproduce the
    measured loads to the bounds of test_theorem2 (forces 1e-3, torques 1e-2 relative RMS)."""
    import re
    p = subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", "run", str(ref_bag), "-o",
                        str(tmp_path / "run"), "--window", "200"], cwd=REPO, env=dict(os.environ),
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "guided by the ins sensors" in p.stdout, p.stdout
    m = re.search(r"Theorem 2 .*forces ([0-9.e+-]+), torques ([0-9.e+-]+)", p.stdout)
    assert m, p.stdout
    forces, torques = float(m.group(1)), float(m.group(2))
    assert forces <= 1e-3 and torques <= 1e-2, p.stdout


def test_sigint_during_run_leaves_a_valid_partial_bag(ref_bag, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "roadcalc_ros.cli", "run", str(ref_bag), "-o", str(out),
                             "--rate", "1.0", "--no-check", "--verbose", "--guide", "truth"], cwd=REPO, env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    from test_processes import LineWatcher

    log = LineWatcher(proc)
    assert log.wait_for("replaying", 180), log.text()   # start-up done: the 10 s drive begins
    time.sleep(4.0)                                      # discovery (< 1.5 s) + a few s of data
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130, log.text()
    meta = (out / "metadata.yaml").read_text()
    assert "roadcalc_ros.partial" in meta and "interrupted" in meta
    d = read_drive(ref_bag)
    for w in WHEELS:
        t, f = read_topic_arrays(out, f"/spindle/{w}/wrench")
        assert 0 < len(t) < d.n
        np.testing.assert_array_equal(t, d.t[: len(t)])           # all samples so far, in order
        t, f = read_topic_arrays(out, f"/road/{w}/profile")
        assert 0 < len(t) and np.all(np.isfinite(f["displacement"]))
