"""Live sensor guidance does not hold a window's last samples for the next window (issue 12).

The guidance interpolates the 100 Hz INS and the 200 Hz IMU, so the rows after a window's last
INS / IMU stamp need the next message of each, stamped after the window's last sample. A paced
replay sends that message when it is due (its stamp, a sample period after the window), and
vehicle_node integrates as soon as it is in (a one-shot timer: after what the executor has
queued, so that in a burst the next window's push covers the rows) - it does not wait for the
next window or its 20 ms timer: after it, the node has published the spindle motion up to the window's last sample -
step 1's lag (2 samples). The motion is bit for bit that of the messages sent in the order of
before (with the next window), and the stream names the sensor time it waits for."""
from __future__ import annotations

import numpy as np
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from conftest import uniq
from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.msg import WrenchWindow
from roadcalc_ros.nodes.common import fill_window_msg

N, M = 1000, 50          # samples (the start-state fit takes the first 0.5 s), window
SLOW = ("odom", "imu")   # slower than the wrench


def _capture(vehicle):
    """{wheel: {sample: [rows (18,) as published]}} (test_vehicle_drain's capture)."""
    from test_vehicle_drain import _capture as capture
    return capture(vehicle)[0]


def _feed(ros_context, ref_bag, live: bool):
    """Windows of M samples with the sensor messages up to each window's last sample before
    it; ``live``: also, after each window, the next INS and IMU message (what a paced replay
    sends when due), handed to the node's sensor callback. Returns (rows, per window: the
    samples published after it, the stream's waiting_for before / after its sensor step)."""
    from roadcalc_ros.io.sensors import read_sensors
    from roadcalc_ros.nodes.sensors import SensorPublisher
    from roadcalc_ros.nodes.vehicle import VehicleNode
    d = read_drive(ref_bag)
    W = d.wrench_array()
    vehicle = VehicleNode(context=ros_context, namespace=uniq("sensor_wait"), parameter_overrides=[
        Parameter("reference_bag", value=str(ref_bag)), Parameter("guide", value="ins"),
        Parameter("report_progress", value=False)])
    rows = _capture(vehicle)
    records, _ = read_sensors(str(ref_bag), t=d.t, wrench=W)
    sp = SensorPublisher(vehicle, records)
    raw = {a: sp._raw[a] for a in ("odom", "imu", "joints")}
    stamps = {a: getattr(records, a).t for a in raw}
    sent = {a: 0 for a in raw}

    def send_until(t, attrs, one=False):
        for a in attrs:
            i1 = int(np.searchsorted(stamps[a], t + 1e-12, side="right"))
            if one:
                i1 = min(i1, sent[a] + 1)
            for i in range(sent[a], i1):
                vehicle._on_sensor(a, raw[a][i])
            sent[a] = max(sent[a], i1)
    out = []
    for k in range(N // M):
        lo, hi = k * M, (k + 1) * M
        t_end = float(d.t[hi - 1])
        send_until(t_end, raw)
        for j, w in enumerate(WHEELS):
            m = fill_window_msg(WrenchWindow(), wheel=w, first_sample=lo,
                                sample_period=d.sample_period, final=False, t0=float(d.t[lo]),
                                wrench=W[j, lo:hi])
            vehicle._on_window(w, serialize_message(m))
        before = vehicle.stream.waiting_for()
        if live:      # the next INS and IMU message, due a sample period or so after t_end
            send_until(float(d.t[hi]) + 0.01, SLOW, one=True)
            timer = vehicle._release_timer         # armed: what the executor runs next
            assert timer is not None and not timer.is_canceled()
            vehicle._push_released()
        elif vehicle._release_timer is not None:
            # the messages before this window released the previous window's rows: the push
            # armed then comes after this window's (as in a burst), which covered them
            n = len(rows["fl"])
            vehicle._push_released()
            assert len(rows["fl"]) == n
        out.append((hi, len(rows["fl"]), before, vehicle.stream.waiting_for(), t_end))
    vehicle.destroy_node()
    return rows, out


def test_the_next_ins_message_releases_the_windows_last_samples(ros_context, ref_bag):
    live, steps = _feed(ros_context, ref_bag, live=True)
    old, steps_old = _feed(ros_context, ref_bag, live=False)
    started = [s for s in steps if s[1] > 0]
    assert len(started) >= 8, steps          # the start-state fit: the first 0.5 s
    for hi, published, before, after, t_end in started:
        # before the INS step the guidance waits for a stamp after the window's last INS one
        assert before is not None and before <= t_end + 1e-9, (hi, before, t_end)
        # after it: everything up to the window's end - step 1's lag, nothing waits
        assert published == hi - 2, (hi, published)
        assert after is None, (hi, after)
    # in the order of before the last INS interval of each window waited for the next window
    for (hi, published, *_), (_, published_old, *_) in zip(started, steps_old[-len(started):]):
        assert published_old <= hi - 2 - 5, (hi, published_old)
    # the same motion bit for bit
    for w in WHEELS:
        common = sorted(set(live[w]) & set(old[w]))
        assert len(common) >= N - 2 * M - 500
        for s in common:
            np.testing.assert_array_equal(live[w][s], old[w][s], err_msg=f"{w} sample {s}")
