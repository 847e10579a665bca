"""recorder_node writes each stream's windows in batches (issue 12, ``FLUSH_SAMPLES``): the bag
is the one that writing every window at once gives, and whatever was received is in a bag that
is finalised early (interrupted drive)."""
from __future__ import annotations

import numpy as np
from conftest import uniq
from rclpy.parameter import Parameter

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import fill_window_msg
from roadcalc_ros.nodes.recorder import FLUSH_SAMPLES, RecorderNode


def feed(ctx, ns, out, drive, window, flush, stop=None):
    """A recorder fed the drive's wrench windows directly (no DDS); ``stop``: close it after
    that many samples per wheel, before the final window."""
    rec = RecorderNode(context=ctx, namespace=ns,
                       parameter_overrides=[Parameter("output", value=str(out)),
                                            Parameter("report_progress", value=False)])
    rec.flush_samples = flush
    n = drive.n if stop is None else stop
    try:
        for first in range(0, n, window):
            last = min(first + window, drive.n)
            for w in WHEELS:
                rec._on_window(f"spindle/{w}/wrench_window", fill_window_msg(
                    WrenchWindow(), wheel=w, first_sample=first, sample_period=drive.sample_period,
                    final=last == drive.n, t0=0.0, stamp_ns=int(drive.stamps_ns[first]),
                    wrench=drive.wrench[w][first:last]))
        if stop is not None:
            rec.close("interrupted")
        assert rec.done.done()
        return rec
    finally:
        rec.destroy_node()


def test_batched_bag_equals_window_by_window(ros_context, synthetic_bag, tmp_path):
    d = read_drive(synthetic_bag)
    assert d.n > FLUSH_SAMPLES                   # two batches per stream at least
    ns = uniq("t_recbuf")
    feed(ros_context, ns, tmp_path / "each", d, 7, flush=1)       # every window at once
    rec = feed(ros_context, ns, tmp_path / "batched", d, 7, flush=FLUSH_SAMPLES)
    assert rec.done.result()[0], rec.problems
    each, batched = read_drive(tmp_path / "each"), read_drive(tmp_path / "batched")
    assert each.partial is None and batched.partial is None
    np.testing.assert_array_equal(batched.stamps_ns, d.stamps_ns)
    np.testing.assert_array_equal(batched.stamps_ns, each.stamps_ns)
    for w in WHEELS:
        np.testing.assert_array_equal(batched.wrench[w], d.wrench[w])
        np.testing.assert_array_equal(batched.wrench[w], each.wrench[w])


def test_interrupted_bag_holds_every_received_sample(ros_context, synthetic_bag, tmp_path):
    """Finalised before the drive's end with fewer samples buffered than a batch: none lost."""
    d = read_drive(synthetic_bag)
    stop = 350                                  # < FLUSH_SAMPLES: nothing written before close
    assert stop < FLUSH_SAMPLES
    rec = feed(ros_context, uniq("t_recbuf_int"), tmp_path / "int", d, 50, FLUSH_SAMPLES, stop=stop)
    assert not rec.done.result()[0]
    back = read_drive(tmp_path / "int")
    assert back.partial is not None and "interrupted" in back.partial
    assert back.n == stop
    np.testing.assert_array_equal(back.stamps_ns, d.stamps_ns[:stop])
    for w in WHEELS:
        np.testing.assert_array_equal(back.wrench[w], d.wrench[w][:stop])
