"""roadcalc import / export (roadcalc_ros.io.exchange): a lab drive in RPC III, MDF4 and CSV
against its ground truth, round trips bag -> file -> bag, time bases (jitter, mixed rates,
resampling), the sensor topics, batched writing byte-identical to rosbags, and every bad input
of issue 10 point 4 (one line, exit 2, nothing written)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from roadcalc_ros import WHEELS
from roadcalc_ros.io import exchange
from roadcalc_ros.io.bags import BagWriter, read_drive, read_topic_arrays
from roadcalc_ros.io.exchange import ExchangeError, export_bag, import_file
from roadcalc_ros.io.rpc3 import INT_FULL_SCALE, read_header, read_rpc3, write_rpc3

REPO = Path(__file__).resolve().parents[1]
G = 9.80665
LOADS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
IMU = ("ax", "ay", "az", "wx", "wy", "wz")


def roadcalc(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def one_error_line(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# ------------------------------------------------------------------------------------------
# a lab drive: kN, mirrored left transducers, wrapped degrees, IMU in g and deg/s
# ------------------------------------------------------------------------------------------
class Lab:
    def __init__(self, n=3000, rate=1000.0, t0=0.0, seed=1):
        rng = np.random.default_rng(seed)
        self.n, self.rate, self.h = n, rate, 1.0 / rate
        t = t0 + np.arange(n) / rate
        self.t = t
        W = np.empty((4, n, 6))
        for j in range(4):
            for c in range(6):
                a = (500.0, 300.0, 800.0, 60.0, 90.0, 40.0)[c]
                W[j, :, c] = a * np.sin(2 * np.pi * (1.5 + 0.7 * c + 0.2 * j) * t + rng.uniform(0, 6)) \
                    + (3700.0 if c == 2 else 0.0)
        self.W = W                                   # road axes, N and N m
        w0 = 40.0 + np.arange(4)                     # rad/s
        self.angle = 0.2 + w0 * (t - t0)[:, None] + 0.3 * np.sin(2 * np.pi * 1.3 * t)[:, None]
        self.omega = w0 + 0.3 * 2 * np.pi * 1.3 * np.cos(2 * np.pi * 1.3 * t)[:, None]
        self.accel = np.stack([0.5 * np.sin(2 * np.pi * 0.8 * t), 0.3 * np.cos(2 * np.pi * 0.5 * t),
                               G + 0.4 * np.sin(2 * np.pi * 3.0 * t)], axis=1)
        self.gyro = np.stack([0.05 * np.sin(2 * np.pi * 2.0 * t), 0.04 * np.sin(2 * np.pi * 1.0 * t),
                              0.1 * np.cos(2 * np.pi * 0.3 * t)], axis=1)

    def channels(self):
        """(names, units, values (n, k)) as the lab's file holds them."""
        names, units, cols = [], [], []
        for j, w in enumerate(WHEELS):
            for c, comp in enumerate(LOADS):
                x = self.W[j, :, c] / 1e3
                if comp == "Fy" and w in ("fl", "rl"):
                    x = -x                           # left transducers: y points outwards
                names.append(f"{w.upper()}_{comp.upper()}")
                units.append("kN" if c < 3 else "kNm")
                cols.append(x)
        for j, w in enumerate(WHEELS):
            names.append(f"{w.upper()}_ANGLE")
            units.append("deg")
            cols.append(np.mod(np.degrees(self.angle[:, j]), 360.0))
        for c, comp in enumerate(("ACC_X", "ACC_Y", "ACC_Z")):
            names.append(comp)
            units.append("g")
            cols.append(self.accel[:, c] / G)
        for c, comp in enumerate(("GYR_X", "GYR_Y", "GYR_Z")):
            names.append(comp)
            units.append("deg/s")
            cols.append(np.degrees(self.gyro[:, c]))
        return names, units, np.stack(cols, axis=1)

    def map(self, path, **extra):
        m = {"wheels": {w: {**{c: f"{w.upper()}_{c.upper()}" for c in LOADS}, "angle": f"{w.upper()}_ANGLE"}
                        for w in WHEELS},
             "imu": {"ax": "ACC_X", "ay": "ACC_Y", "az": "ACC_Z", "wx": "GYR_X", "wy": "GYR_Y", "wz": "GYR_Z"},
             "factor": {"fl.Fy": -1.0, "rl.Fy": -1.0}}
        m.update(extra)
        path.write_text(yaml.safe_dump(m, allow_unicode=True), encoding="utf-8")
        return path

    def write(self, path, fmt, **kw):
        names, units, X = self.channels()
        if fmt == "rsp":
            write_rpc3(path, names, units, X, self.h, t0=self.t[0], **kw)
        elif fmt == "mf4":
            from asammdf import MDF, Signal
            mdf = MDF(version="4.10")
            mdf.append([Signal(X[:, k], self.t, name=n, unit=u) for k, (n, u) in enumerate(zip(names, units))],
                       comment="lab drive")
            mdf.save(str(path), overwrite=True)
            mdf.close()
        else:
            header = ",".join(["time [s]"] + [f"{n} [{u}]" for n, u in zip(names, units)])
            np.savetxt(path, np.column_stack([self.t, X]), fmt="%.17g", delimiter=",", header=header,
                       comments="")
        return names, units, X


def read_joints(bag):
    t, f = read_topic_arrays(bag, exchange.JOINT_TOPIC, msgtype=exchange.JOINT_TYPE)
    assert [list(map(str, r)) for r in f["name"][[0, -1]]] == [list(WHEELS)] * 2
    return t, np.asarray(f["position"]), np.asarray(f["velocity"])


def read_imu(bag):
    t, f = read_topic_arrays(bag, exchange.IMU_TOPIC, msgtype=exchange.IMU_TYPE)
    assert set(f["header.frame_id"]) == {"imu_link"}
    assert (np.asarray(f["orientation_covariance"])[:, 0] == -1).all()
    acc = np.column_stack([f[f"linear_acceleration.{c}"] for c in "xyz"])
    gyr = np.column_stack([f[f"angular_velocity.{c}"] for c in "xyz"])
    return t, acc, gyr


@pytest.mark.parametrize("fmt", ["rsp", "mf4", "csv"])
def test_lab_drive_imports_to_its_ground_truth(tmp_path, fmt):
    lab = Lab(t0=2.5 if fmt != "rsp" else 0.0)
    src = tmp_path / f"drive.{fmt}"
    names, units, X = lab.write(src, fmt)
    s = import_file(src, tmp_path / "bag", lab.map(tmp_path / "map.yaml"))
    assert s["messages"] == {"wrench": lab.n, "joint_states": lab.n, "imu": lab.n}
    d = read_drive(tmp_path / "bag")
    np.testing.assert_allclose(d.t, lab.t, atol=1e-9, rtol=0)
    W = d.wrench_array()
    if fmt == "rsp":     # 16 bit: within half a count of each channel (in its SI unit)
        half = np.abs(X).max(axis=0) / INT_FULL_SCALE / 2 * (1 + 1e-9)
        for j in range(4):
            assert (np.abs(W[j] - lab.W[j]) <= half[6 * j:6 * j + 6] * 1e3).all()
        q_angle = np.radians(half[24:28]).max() * 2
        q_acc, q_gyr = half[28:31] * G, np.radians(half[31:34])
    else:               # float64 files: the unit factor's rounding only
        np.testing.assert_allclose(W, lab.W, rtol=1e-12, atol=1e-9)
        q_angle, q_acc, q_gyr = 1e-12, np.full(3, 1e-12), np.full(3, 1e-12)
    # wheel angles: unwrapped (the file wraps at 360 deg), within half a count
    tj, pos, vel = read_joints(tmp_path / "bag")
    np.testing.assert_allclose(tj, lab.t, atol=1e-9, rtol=0)
    assert np.abs(pos - lab.angle).max() <= q_angle / 2 + 1e-9
    # rate: central difference, error <= q / (2 h) + h^2 max|theta'''| / 6 inside, first order at the ends
    h = lab.h
    jerk = 0.3 * (2 * np.pi * 1.3) ** 3
    assert np.abs(vel[1:-1] - lab.omega[1:-1]).max() <= q_angle / (2 * h) + h * h * jerk / 6 + 1e-6
    acc2 = 0.3 * (2 * np.pi * 1.3) ** 2
    assert np.abs(vel[[0, -1]] - lab.omega[[0, -1]]).max() <= q_angle / h + h * acc2 / 2 + 1e-6
    # IMU: g and deg/s to SI; specific force reads +9.81 on z
    ti, acc, gyr = read_imu(tmp_path / "bag")
    assert (np.abs(acc - lab.accel) <= q_acc + 1e-9).all() and (np.abs(gyr - lab.gyro) <= q_gyr + 1e-12).all()
    assert acc[:, 2].mean() == pytest.approx(G, abs=0.01)
    # the import record and the file's own header in metadata.yaml
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta["custom_data"]
    rec = json.loads(custom["roadcalc_ros.import"])
    assert rec["channels"]["fl.Fy"] == {"channel": "FL_FY", "unit": "kN", "factor": -1000.0,
                                        "unit_assumed_si": False}
    assert rec["time_bases"]["wrench"]["rate_hz"] == pytest.approx(1000.0)
    if fmt == "rsp":
        assert custom["rpc3.DESC.CHAN_1"] == "FL_FX" and custom["rpc3.DELTA_T"] == "0.001"
        assert int(custom["rpc3.CHANNELS"]) == 34
    if fmt == "mf4":
        assert custom["mdf4.group0.comment"] == "lab drive"


def test_mdf4_direct_block_reading_equals_asammdf(tmp_path, monkeypatch):
    """Sorted uncompressed groups are read block by block with numpy: the same values as
    asammdf's own reading (used for every other layout), for several data types."""
    from asammdf import MDF, Signal
    lab = Lab(n=5000)
    names, units, X = lab.channels()
    mdf = MDF(version="4.10")
    sig = []
    for k, (n, u) in enumerate(zip(names, units)):
        x = X[:, k].astype(np.float32) if k % 3 == 1 else X[:, k]
        sig.append(Signal(x, lab.t, name=n, unit=u))
    sig.append(Signal(np.arange(lab.n, dtype=np.int16), lab.t, name="COUNTER", unit=""))
    mdf.append(sig)
    mdf.save(str(tmp_path / "d.mf4"), overwrite=True)
    mdf.close()
    src = exchange.Mdf4Source(tmp_path / "d.mf4")
    chans = names + ["COUNTER"]
    assert src._direct(0, [src.channels[c].locator[1] for c in chans]) is not None
    direct = {c: np.concatenate([b[c] for _, b in src.blocks(chans, 777)]) for c in chans}
    t_direct = src.base("group0")
    monkeypatch.setattr(exchange.Mdf4Source, "_direct", lambda *a: None)
    src2 = exchange.Mdf4Source(tmp_path / "d.mf4")
    ref = src2.read(chans)
    for c in chans:
        np.testing.assert_array_equal(direct[c], ref[c])
    np.testing.assert_array_equal(direct["COUNTER"], np.arange(lab.n))
    b2 = src2.base("group0")
    assert (t_direct.t0, t_direct.period, t_direct.n) == (b2.t0, b2.period, b2.n)


def test_streamed_blocks_equal_one_block(tmp_path, monkeypatch):
    lab = Lab(n=5000)
    src = tmp_path / "d.rsp"
    lab.write(src, "rsp", pts_per_frame=256)
    m = lab.map(tmp_path / "m.yaml")
    import_file(src, tmp_path / "one", m)
    monkeypatch.setattr(exchange, "BLOCK", 700)      # blocks cut groups and the angle difference
    import_file(src, tmp_path / "many", m)
    for a, b in zip(read_joints(tmp_path / "one"), read_joints(tmp_path / "many")):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(read_drive(tmp_path / "one").wrench_array(),
                                  read_drive(tmp_path / "many").wrench_array())


def test_omega_channel_and_non_ascii_names_and_unit_override(tmp_path):
    lab = Lab(n=1500)
    names, units, X = lab.channels()
    names = [n.replace("FL_FZ", "Vertikalkraft VL °") for n in names]
    om = np.degrees(lab.omega)
    src = tmp_path / "d.rsp"
    write_rpc3(src, names + [f"{w}_om" for w in WHEELS], units + ["deg/s"] * 4,
               np.hstack([X, om]), lab.h, float32=True)
    m = lab.map(tmp_path / "m.yaml")
    raw = yaml.safe_load(m.read_text(encoding="utf-8"))
    raw["wheels"]["fl"]["Fz"] = "Vertikalkraft VL °"
    for w in WHEELS:
        raw["wheels"][w]["omega"] = f"{w}_om"
    raw["units"] = {"GYR_Z": "rad/s"}          # the file's unit overridden by the map
    m.write_text(yaml.safe_dump(raw, allow_unicode=True), encoding="utf-8")
    import_file(src, tmp_path / "bag", m)
    _, pos, vel = read_joints(tmp_path / "bag")
    np.testing.assert_allclose(vel, lab.omega, rtol=1e-6)       # float32 file
    np.testing.assert_allclose(read_drive(tmp_path / "bag").wrench_array()[0, :, 2], lab.W[0, :, 2], rtol=1e-6)
    _, _, gyr = read_imu(tmp_path / "bag")
    np.testing.assert_allclose(gyr[:, 2], np.degrees(lab.gyro[:, 2]), rtol=1e-6)


def test_constants_and_a_subset_of_wheels(tmp_path):
    lab = Lab(n=500)
    src = tmp_path / "d.csv"
    lab.write(src, "csv")
    m = {"wheels": {"fl": {**{c: f"FL_{c.upper()}" for c in LOADS}, "Mz": 12.5}}}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(m))
    s = import_file(src, tmp_path / "bag", tmp_path / "m.yaml")
    assert s["wheels"] == ["fl"]
    t, f = read_topic_arrays(tmp_path / "bag", "/spindle/fl/wrench")
    assert (f["wrench.torque.z"] == 12.5).all()
    np.testing.assert_allclose(f["wrench.force.y"], -lab.W[0, :, 1], rtol=1e-12)   # no factor given


# ------------------------------------------------------------------------------------------
# round trips bag -> file -> bag
# ------------------------------------------------------------------------------------------
@pytest.fixture
def result_bag(tmp_path):
    """A bag with wrenches and profiles starting at t0 = 3.25 s (like an inversion output)."""
    lab = Lab(n=2100, t0=3.25)
    bag = tmp_path / "result"
    u = np.stack([np.column_stack([1e-3 * np.sin(2 * np.pi * (2 + k) * lab.t + j) for k in range(6)])
                  for j in range(4)])
    with BagWriter(bag) as bw:
        bw.write_wrenches(lab.t, lab.W)
        bw.write_profiles(lab.t, u)
    return bag, lab, u


def exported_columns(path):
    """{name: (unit, values)} read back from an exported file with an independent reader."""
    if path.suffix == ".rsp":
        h, X = read_rpc3(path)
        return {c.name: (c.unit, X[:, k]) for k, c in enumerate(h.channels)}, h.times()
    if path.suffix == ".mf4":
        from asammdf import MDF
        mdf = MDF(str(path))
        out = {}
        for gi, g in enumerate(mdf.groups):
            for ci, ch in enumerate(g.channels):
                if ci != mdf.masters_db.get(gi):
                    s = mdf.get(ch.name, group=gi, index=ci)
                    out[ch.name] = (s.unit, s.samples, s.timestamps, s.comment)
        return out, None
    import csv
    with open(path) as f:
        header = next(csv.reader(f))
    X = np.loadtxt(path, delimiter=",", skiprows=1)
    cols = {}
    for k, cell in enumerate(header[1:], 1):
        name, unit = cell.split(" [")
        cols[name] = (unit.rstrip("]"), X[:, k])
    return cols, X[:, 0]


@pytest.mark.parametrize("suffix, flt", [(".rsp", False), (".rsp", True), (".mf4", False), (".csv", False)])
def test_export_reads_back_to_the_format_resolution_and_reimports(tmp_path, result_bag, suffix, flt):
    bag, lab, u = result_bag
    out = tmp_path / f"x{suffix}"
    p = roadcalc("export", bag, "-o", out, *(["--float"] if flt else []))
    assert p.returncode == 0, p.stderr
    assert "48 channels x 2100 samples from 8 topic(s)" in p.stdout
    cols, t = exported_columns(out)
    assert list(cols)[:7] == ["fl_Fx", "fl_Fy", "fl_Fz", "fl_Mx", "fl_My", "fl_Mz", "fr_Fx"]
    assert cols["fl_Fz"][0] == "N" and cols["rr_Mz"][0] == "N*m" and cols["fl_uz"][0] == "m" \
        and cols["fl_urx"][0] == "rad"
    for j, w in enumerate(WHEELS):
        for c, comp in enumerate(LOADS):
            ref = lab.W[j, :, c]
            got = cols[f"{w}_{comp}"][1]
            if suffix == ".rsp" and not flt:      # 16 bit scaled to the channel's range
                assert np.abs(got - ref).max() <= np.abs(ref).max() / 32767
                assert np.abs(got - ref).max() <= np.abs(ref).max() / INT_FULL_SCALE / 2 * (1 + 1e-12)
            elif flt:
                np.testing.assert_array_equal(got, ref.astype(np.float32))
            else:
                np.testing.assert_array_equal(got, ref)
        for c, comp in enumerate(("ux", "uy", "uz", "urx", "ury", "urz")):
            got, ref = cols[f"{w}_{comp}"][1], u[j, :, c]
            tol = 0 if suffix in (".mf4", ".csv") else (np.abs(ref).max() / 32767 if not flt else 1e-10)
            assert np.abs(got - ref).max() <= tol
    if suffix == ".mf4":     # opens in asammdf with names, units and comments
        assert "spindle load of wheel fl" in cols["fl_Fz"][3] and "/spindle/fl/wrench" in cols["fl_Fz"][3]
        np.testing.assert_allclose(cols["fl_Fz"][2], lab.t, rtol=0, atol=1e-12)
    else:
        np.testing.assert_allclose(t, lab.t, rtol=0, atol=1e-9)    # ROADCALC_T0 keeps the start
    # and back into a bag: stamps to the ns, values as in the file
    m = {"wheels": {w: {c: f"{w}_{c}" for c in LOADS} for w in WHEELS}}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(m))
    p = roadcalc("import", out, "-o", tmp_path / "back", "--map", tmp_path / "m.yaml")
    assert p.returncode == 0, p.stderr
    a, b = read_drive(bag), read_drive(tmp_path / "back")
    assert np.abs(a.stamps_ns - b.stamps_ns).max() <= 1
    for j, w in enumerate(WHEELS):
        np.testing.assert_array_equal(b.wrench[w], np.column_stack([cols[f"{w}_{c}"][1] for c in LOADS]))


def test_export_sensor_topics_on_their_own_time_bases(tmp_path):
    lab = Lab(n=2000)
    bag = tmp_path / "drive"
    from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord
    with BagWriter(bag) as bw:
        bw.write_wrenches(lab.t, lab.W)
        exchange.write_joint_states(bw, JointRecord(t=lab.t, angle=lab.angle, rate=lab.omega))
        k = slice(None, None, 5)                                   # IMU at 200 Hz
        exchange.write_imu(bw, ImuRecord(t=lab.t[k], gyro=lab.gyro[k], accel=lab.accel[k]))
    topics = ["/spindle/fl/wrench", exchange.JOINT_TOPIC, exchange.IMU_TOPIC]
    s = export_bag(bag, tmp_path / "x.mf4", topics=topics)
    assert s["groups"] == 2
    cols, _ = exported_columns(tmp_path / "x.mf4")
    np.testing.assert_array_equal(cols["rr_angle"][1], lab.angle[:, 3])
    np.testing.assert_array_equal(cols["fl_omega"][1], lab.omega[:, 0])
    np.testing.assert_array_equal(cols["imu_az"][1], lab.accel[::5, 2])
    assert cols["imu_az"][0] == "m/s^2" and cols["imu_wz"][0] == "rad/s"
    assert cols["imu_az"][2].shape == (400,)
    # RPC III holds one time base: refused in one line, nothing written
    one_error_line(roadcalc("export", bag, "-o", tmp_path / "x.rsp", "--topics", *topics),
                   "RPC III holds one time base", "/chassis/imu")
    assert not (tmp_path / "x.rsp").exists()
    # wrench + joint states share the base: RPC III and back through import, angles exact in float
    export_bag(bag, tmp_path / "j.rsp", topics=topics[:2], float32=True)
    m = {"wheels": {w: {**{c: (f"{w}_{c}" if w == "fl" else 0.0) for c in LOADS}, "angle": f"{w}_angle",
                        "omega": f"{w}_omega"} for w in WHEELS}}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(m))
    import_file(tmp_path / "j.rsp", tmp_path / "back", tmp_path / "m.yaml")
    _, pos, vel = read_joints(tmp_path / "back")
    np.testing.assert_array_equal(vel, lab.omega.astype(np.float32))
    np.testing.assert_allclose(pos, lab.angle, rtol=1e-7)


# ------------------------------------------------------------------------------------------
# time bases
# ------------------------------------------------------------------------------------------
def csv_drive(path, t, extra_cols=()):
    lab = Lab(n=t.shape[0])
    cols = [t] + [lab.W[j, :, c] for j in range(4) for c in range(6)]
    names = ["time [s]"] + [f"{w}_{c} [N{'*m' if k > 2 else ''}]" for w in WHEELS for k, c in enumerate(LOADS)]
    for n, v in extra_cols:
        names.append(n)
        cols.append(v)
    np.savetxt(path, np.column_stack(cols), fmt="%.17g", delimiter=",", header=",".join(names), comments="")
    (path.parent / "m.yaml").write_text(yaml.safe_dump({"wheels": {w: {c: f"{w}_{c}" for c in LOADS}
                                                                    for w in WHEELS}}))
    return lab


def test_jitter_below_1_percent_is_snapped_and_reported(tmp_path):
    n = 1000
    rng = np.random.default_rng(3)
    t = 1.0 + np.arange(n) * 1e-3 + rng.uniform(-4e-6, 4e-6, n)   # 0.4 % of the period
    t[0], t[-1] = 1.0, 1.0 + (n - 1) * 1e-3
    csv_drive(tmp_path / "d.csv", t)
    p = roadcalc("import", tmp_path / "d.csv", "-o", tmp_path / "bag", "--map", tmp_path / "m.yaml")
    assert p.returncode == 0, p.stderr
    assert "snapped to the uniform grid, largest shift" in p.stdout
    d = read_drive(tmp_path / "bag")
    np.testing.assert_allclose(d.t, 1.0 + np.arange(n) * 1e-3, atol=1e-9, rtol=0)
    t[500] += 3e-5                                                 # 3 %: refused
    csv_drive(tmp_path / "d.csv", t)
    one_error_line(roadcalc("import", tmp_path / "d.csv", "-o", tmp_path / "bag2", "--map", tmp_path / "m.yaml"),
                   "d.csv", "time column 'time'", "not uniformly sampled: sample 500")
    assert not (tmp_path / "bag2").exists()


def mixed_rate_mdf(path, fz_rate=500.0):
    """fl's Fz at fz_rate in its own channel group, the rest at 1 kHz: a sine of 3 Hz each."""
    from asammdf import MDF, Signal
    t = np.arange(2000) / 1000.0
    t2 = np.arange(int(2 * fz_rate)) / fz_rate
    mdf = MDF(version="4.10")
    f = lambda tt, k: 1000.0 * np.sin(2 * np.pi * 3.0 * tt + k)   # noqa: E731
    sigs = [Signal(f(t, k), t, name=f"{w}_{c}", unit="N" if c[0] == "F" else "Nm")
            for k, (w, c) in enumerate((w, c) for w in WHEELS for c in LOADS) if (w, c) != ("fl", "Fz")]
    mdf.append(sigs, comment="1 kHz")
    mdf.append([Signal(f(t2, 2), t2, name="fl_Fz", unit="N")], comment="slow")
    mdf.save(str(path), overwrite=True)
    mdf.close()
    (path.parent / "m.yaml").write_text(yaml.safe_dump({"wheels": {w: {c: f"{w}_{c}" for c in LOADS}
                                                                    for w in WHEELS}}))
    return f


def test_mdf4_mixed_rates_refused_unless_resample(tmp_path):
    f = mixed_rate_mdf(tmp_path / "mixed.mf4")
    line = one_error_line(roadcalc("import", tmp_path / "mixed.mf4", "-o", tmp_path / "bag", "--map",
                                   tmp_path / "m.yaml"), "mixed.mf4", "wrench channels are on different time bases",
                          "fl_Fz", "500 Hz", "--resample")
    assert "1000 Hz" in line and not (tmp_path / "bag").exists()
    p = roadcalc("import", tmp_path / "mixed.mf4", "-o", tmp_path / "bag", "--map", tmp_path / "m.yaml",
                 "--resample", 1000)
    assert p.returncode == 0, p.stderr
    assert "resampled: scipy.signal.resample_poly" in p.stdout and "500 Hz -> 1000 Hz (up 2, down 1)" in p.stdout
    d = read_drive(tmp_path / "bag")
    rec = json.loads(yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
                     ["rosbag2_bagfile_information"]["custom_data"]["roadcalc_ros.import"])
    assert "resample_poly" in rec["resampled"]
    # a 3 Hz sine upsampled 2x: exact to the FIR's passband ripple away from the ends
    inner = slice(100, -100)
    err = np.abs(d.wrench["fl"][inner, 2] - f(d.t[inner], 2)).max()
    assert err < 1e-2 * 1000.0
    np.testing.assert_allclose(d.wrench["fr"][:, 0], f(d.t, 6), atol=1e-9)   # 1 kHz channels untouched


# ------------------------------------------------------------------------------------------
# batched writing: the same bytes as rosbags
# ------------------------------------------------------------------------------------------
def test_batched_messages_are_byte_identical_to_rosbags(tmp_path, monkeypatch):
    from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord
    from roadcalc_ros.io import msgbatch
    lab = Lab(n=12000)       # several MCAP chunks

    def write(bag):
        with BagWriter(bag) as bw:
            for j, w in enumerate(WHEELS):
                exchange.write_wrench_block(bw, w, lab.t, lab.W[j])
            for s in range(0, lab.n, 7000):
                exchange.write_joint_states(bw, JointRecord(lab.t[s:s + 7000], lab.angle[s:s + 7000],
                                                            lab.omega[s:s + 7000]))
            exchange.write_imu(bw, ImuRecord(lab.t, lab.gyro, lab.accel))

    write(tmp_path / "fast" / "bag")
    with BagWriter(tmp_path / "ref") as bw:          # the existing per-message path for wrenches
        bw.write_wrenches(lab.t, lab.W)
    monkeypatch.setattr(msgbatch, "encode_rows", lambda *a: None)   # typestore, message by message
    write(tmp_path / "slow" / "bag")
    fast, slow = (tmp_path / "fast/bag/bag.mcap").read_bytes(), (tmp_path / "slow/bag/bag.mcap").read_bytes()
    assert fast == slow
    assert (tmp_path / "fast/bag/metadata.yaml").read_text() == (tmp_path / "slow/bag/metadata.yaml").read_text()
    # chunk CRCs and message counts check out in an independent reader
    from mcap.reader import make_reader
    with open(tmp_path / "fast/bag/bag.mcap", "rb") as fh:
        counts = {}
        for _, ch, msg in make_reader(fh, validate_crcs=True).iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
    assert counts == {**{f"/spindle/{w}/wrench": lab.n for w in WHEELS}, exchange.JOINT_TOPIC: lab.n,
                      exchange.IMU_TOPIC: lab.n}
    # the numpy message index: same file as rosbags' own close_chunk
    from roadcalc_ros.io.msgbatch import fast_index
    with BagWriter(tmp_path / "ref2" / "ref") as bw:
        fast_index(bw)
        bw.write_wrenches(lab.t, lab.W)
    assert (tmp_path / "ref2/ref/ref.mcap").read_bytes() == (tmp_path / "ref/ref.mcap").read_bytes()
    a, b = read_drive(tmp_path / "fast/bag"), read_drive(tmp_path / "ref")
    np.testing.assert_array_equal(a.wrench_array(), b.wrench_array())
    _, pos, vel = read_joints(tmp_path / "fast/bag")
    np.testing.assert_array_equal(pos, lab.angle)
    np.testing.assert_array_equal(vel, lab.omega)


# ------------------------------------------------------------------------------------------
# bad input: one line, exit 2, nothing written
# ------------------------------------------------------------------------------------------
@pytest.fixture
def lab_rsp(tmp_path):
    lab = Lab(n=2048)
    lab.write(tmp_path / "d.rsp", "rsp", pts_per_frame=256, frames_per_group=2)
    lab.map(tmp_path / "m.yaml")
    return tmp_path / "d.rsp", tmp_path / "m.yaml"


def _set_kw(path, key, value):
    raw = bytearray(path.read_bytes())
    i = raw.find(key.encode().ljust(32, b"\0"))
    raw[i + 32:i + 128] = str(value).encode().ljust(96, b"\0")
    path.write_bytes(bytes(raw))


def _edit_map(m, fn):
    raw = yaml.safe_load(m.read_text())
    fn(raw)
    m.write_text(yaml.safe_dump(raw))


BAD = {
    "truncated": (lambda f, m: f.write_bytes(f.read_bytes()[:-5000]),
                  ["d.rsp", "truncated", "FRAMES = 8", "before sample 1536 of 2048"]),
    "lying CHANNELS": (lambda f, m: _set_kw(f, "CHANNELS", 35), ["d.rsp", "CHANNELS = 35", "channel 35"]),
    "lying PTS_PER_GROUP": (lambda f, m: _set_kw(f, "PTS_PER_GROUP", 768),
                            ["d.rsp", "PTS_PER_GROUP = 768", "need"]),
    "missing channel": (lambda f, m: _edit_map(m, lambda r: r["wheels"]["rr"].update(Mz="RR_MZZ")),
                        ["d.rsp", "wheels.rr.Mz", "no channel 'RR_MZZ'", "channels: FL_FX, FL_FY"]),
    "unit of another dimension": (lambda f, m: _edit_map(m, lambda r: r.update(units={"FR_FZ": "mm"})),
                                  ["channel 'FR_FZ'", "unit 'mm' is a length, it cannot be a force"]),
    "unknown unit": (lambda f, m: _edit_map(m, lambda r: r.update(units={"ACC_Y": "furlong/fortnight"})),
                     ["channel 'ACC_Y'", "imu.ay", "not a known acceleration unit"]),
    "bad map key": (lambda f, m: _edit_map(m, lambda r: r.update(wheel={})), ["m.yaml", "unknown key 'wheel'"]),
    "bad component": (lambda f, m: _edit_map(m, lambda r: r["wheels"]["fl"].update(Fw="X")),
                      ["m.yaml", "wheels.fl.Fw: unknown component"]),
    "bad wheel": (lambda f, m: _edit_map(m, lambda r: r["wheels"].update(fm=r["wheels"]["fl"])),
                  ["m.yaml", "wheels.fm: unknown wheel"]),
    "load missing": (lambda f, m: _edit_map(m, lambda r: r["wheels"]["rl"].pop("My")),
                     ["m.yaml", "wheels.rl: load component(s) My missing"]),
    "angles of some wheels": (lambda f, m: _edit_map(m, lambda r: r["wheels"]["rr"].pop("angle")),
                              ["m.yaml", "wheels.rr.angle missing", "all four wheels"]),
    "bad factor": (lambda f, m: _edit_map(m, lambda r: r["factor"].update({"fl.Fq": 1})),
                   ["m.yaml", "factor.fl.Fq"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_one_line_exit_2_nothing_written(lab_rsp, case):
    f, m = lab_rsp
    edit, needles = BAD[case]
    edit(f, m)
    out = f.parent / "out"
    one_error_line(roadcalc("import", f, "-o", out, "--map", m), *needles)
    assert not out.exists()
    assert [p.name for p in f.parent.iterdir() if p.name.startswith(".")] == []   # no temp left


def test_duplicate_channel_names(tmp_path):
    lab = Lab(n=300)
    names, units, X = lab.channels()
    names[5] = "FL_FX"                       # FL_MZ's channel named like FL_FX
    write_rpc3(tmp_path / "d.rsp", names, units, X, lab.h)
    m = lab.map(tmp_path / "m.yaml")
    _edit_map(m, lambda r: r["wheels"]["fl"].update(Mz=0.0))
    one_error_line(roadcalc("import", tmp_path / "d.rsp", "-o", tmp_path / "o", "--map", m),
                   "wheels.fl.Fx", "channel name 'FL_FX' is not unique", "channel 1, channel 6")
    # CSV header with a duplicate
    (tmp_path / "d.csv").write_text("time [s],a [N],a [N]\n0,1,2\n0.001,1,2\n")
    (tmp_path / "m2.yaml").write_text(yaml.safe_dump({"wheels": {"fl": {c: "a" for c in LOADS}}}))
    one_error_line(roadcalc("import", tmp_path / "d.csv", "-o", tmp_path / "o", "--map", tmp_path / "m2.yaml"),
                   "d.csv", "'a' is not unique", "column 2, column 3")
    assert not (tmp_path / "o").exists()


def test_output_equal_to_or_inside_the_input_and_existing(tmp_path, lab_rsp, result_bag):
    f, m = lab_rsp
    one_error_line(roadcalc("import", f, "-o", f, "--map", m), "output would be (inside) the input")
    bag = result_bag[0]
    one_error_line(roadcalc("export", bag, "-o", bag / "x.rsp"), "output would be (inside) the input")
    (tmp_path / "taken.csv").write_text("keep")
    one_error_line(roadcalc("export", bag, "-o", tmp_path / "taken.csv"), "taken.csv", "output exists")
    assert (tmp_path / "taken.csv").read_text() == "keep"
    one_error_line(roadcalc("export", bag, "-o", tmp_path / "x.xlsx"), "unknown output type '.xlsx'")
    one_error_line(roadcalc("export", bag, "-o", tmp_path / "x.rsp", "--topics", "/truth/road"),
                   "--topics /truth/road: not exportable")
    one_error_line(roadcalc("import", tmp_path / "nothere.rsp", "-o", tmp_path / "b", "--map", m),
                   "nothere.rsp", "not found")


def test_csv_bad_cell_and_no_time_base(tmp_path):
    fl = {c: ("a" if c[0] == "F" else "b") for c in LOADS}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump({"wheels": {"fl": fl}}))
    (tmp_path / "d.csv").write_text("time [s],a [N],b [N m]\n0,1,0\n0.001,oops,0\n0.002,3,0\n")
    one_error_line(roadcalc("import", tmp_path / "d.csv", "-o", tmp_path / "o", "--map", tmp_path / "m.yaml"),
                   "d.csv", "line 3, column 'a'", "'oops' is not a finite number")
    (tmp_path / "e.csv").write_text("a [N];b [kN*m]\n1;0\n2;0\n3;0\n")
    one_error_line(roadcalc("import", tmp_path / "e.csv", "-o", tmp_path / "o", "--map", tmp_path / "m.yaml"),
                   "e.csv", "no time column", "rate:")
    (tmp_path / "m.yaml").write_text(yaml.safe_dump({"wheels": {"fl": fl}, "rate": 500}))
    p = roadcalc("import", tmp_path / "e.csv", "-o", tmp_path / "o", "--map", tmp_path / "m.yaml")
    assert p.returncode == 0, p.stderr
    assert "no unit in the file" not in p.stdout
    np.testing.assert_allclose(read_topic_arrays(tmp_path / "o", "/spindle/fl/wrench")[0], [0, 0.002, 0.004])


def test_import_map_errors_are_exchange_errors(tmp_path):
    (tmp_path / "m.yaml").write_text("wheels: [fl]\n")
    with pytest.raises(ExchangeError, match="'wheels' must map wheels"):
        exchange.load_map(tmp_path / "m.yaml")


def test_export_states_to_csv_with_their_units(tmp_path):
    lab = Lab(n=300)
    rng = np.random.default_rng(2)
    P, V, A = (rng.standard_normal((4, lab.n, 6)) for _ in range(3))
    bag = tmp_path / "states"
    with BagWriter(bag) as bw:
        bw.write_wrenches(lab.t, lab.W)
        bw.write_states(lab.t, P, V, A)
    out = tmp_path / "s.csv"
    s = export_bag(bag, out, topics=["/spindle/rl/state"])
    assert s["channels"] == 18
    cols, t = exported_columns(out)
    assert list(cols)[:7] == ["rl_x", "rl_y", "rl_z", "rl_rx", "rl_ry", "rl_rz", "rl_vx"]
    assert [cols[k][0] for k in ("rl_z", "rl_ry", "rl_vz", "rl_vry", "rl_az", "rl_ary")] == \
        ["m", "rad", "m/s", "rad/s", "m/s^2", "rad/s^2"]
    np.testing.assert_array_equal(cols["rl_ary"][1], A[2, :, 4])
    np.testing.assert_array_equal(cols["rl_vx"][1], V[2, :, 0])
    one_error_line(roadcalc("export", bag, "-o", tmp_path / "f.csv", "--float"), "--float: only for RPC III")
    assert not (tmp_path / "f.csv").exists()


@pytest.mark.parametrize("sig, status", [("SIGTERM", 143), ("SIGINT", 130)])
def test_interrupted_import_writes_nothing(tmp_path, sig, status):
    import signal
    import time
    lab = Lab(n=200000, rate=2000.0)          # 100 s at 2 kHz: a few seconds of writing
    lab.write(tmp_path / "d.rsp", "rsp")
    m = lab.map(tmp_path / "m.yaml")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "roadcalc_ros.cli", "import", tmp_path / "d.rsp", "-o", out,
                             "--map", m], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not any(p.name.startswith(".out.") for p in tmp_path.iterdir()):   # writing has begun
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert "Traceback" not in err and len([ln for ln in err.splitlines() if ln.strip()]) == 1
    assert not out.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
