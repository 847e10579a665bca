"""``roadcalc measure`` (virtual measurement -> bag) and the shipped virtual measurements.

References for the numbers:
- vertical Newton balance of the whole car on a flat road at constant speed: the mean of the
  sum of the four tire loads is the weight m g (aerodynamic lift is not modelled);
- the variants are overlays of ref (config/vehicles/var*.yaml, paper §3.3): var1 +100 kg chassis
  -> mean total Fz higher by 100 kg x g; var2/var3 spring rates x1.5 / x0.7. The spring rate is
  recovered from the recorded truth by the vertical force balance of each wheel carrier,
  ``Fz - m_u (z'' + g) = F0 + k s + c_b max(s', 0) + c_r min(s', 0) + k_arb (s - s_other)``
  (s = suspension travel, spindle z minus the chassis attachment point; vehicle.py), fitted by
  least squares: the fit is exact up to bushing/geometry terms, so k must match the YAML to
  within 2 % and the ratios to 1 %;
- step 1 (paper eq. 36) on the shipped reference drive: issue 4 §5 acceptance figures
  (vertical spindle displacement error <= 1 % of its RMS, x drift <= 1 cm over 10 s).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import read_drive
from roadcalc_ros.io.config import load_vehicle
from roadcalc_ros.io.truth import bag_topics, read_truth, truth_topics

REPO = Path(__file__).resolve().parents[1]
G = 9.81
SHIPPED_ROAD = "iso8608:C+cleat@35:0.01x0.1,ymin=0+pothole@65:0.02x0.4,y=-0.78,w=0.5+belgian@95:15"
SHIPPED = {v: REPO / "bags" / f"{v}_isoC_50kmh_10s" for v in ("ref", "var1", "var2", "var3")}
ENV = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}


def roadcalc(*args, **kw):
    return subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=300, env=ENV, **kw)


def one_error_line(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


def bag_bytes(path):
    return {p.name: p.read_bytes() for p in sorted(Path(path).iterdir())}


@pytest.fixture(scope="module")
def flat_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("measure") / "flat"
    p = roadcalc("measure", "-o", out, "--road", "flat", "--speed", 50, "--start-speed", 50,
                 "--duration", 1.5, "--seed", 2)
    assert p.returncode == 0, p.stderr
    return out, p


# --------------------------------------------------------------------------------------------
# roadcalc measure
# --------------------------------------------------------------------------------------------
def test_flat_drive_bag(flat_bag):
    out, proc = flat_bag
    assert "real-time factor" in proc.stdout and f"wrote {out}" in proc.stdout
    assert "%" in proc.stderr                       # progress lines (stderr is not a TTY here)
    d = read_drive(out)
    assert d.partial is None and d.n == 1501 and d.sample_period == pytest.approx(1e-3, rel=1e-9)
    np.testing.assert_allclose(d.t, np.arange(1501) * 1e-3, atol=1e-9)
    W = d.wrench_array()
    assert W.shape == (4, 1501, 6) and np.all(np.isfinite(W))
    assert set(bag_topics(out)) == ({f"/spindle/{w}/wrench" for w in WHEELS} | set(truth_topics())
                                    | {"/chassis/odom", "/chassis/imu", "/spindle/joint_states"})
    t, tr = read_truth(out)
    np.testing.assert_array_equal(t, d.t)            # truth shares the wrench stamps
    m = load_vehicle("ref")
    from roadcalc_ros.core.models.vehicle import VehicleModel
    weight = VehicleModel(m, target_speed=50 / 3.6).m.sum() * G
    # vertical Newton balance at constant speed on a flat road: mean sum Fz = m g
    assert W[:, :, 2].sum(axis=0).mean() == pytest.approx(weight, rel=1e-3)
    np.testing.assert_array_equal(tr.road_height, 0.0)
    np.testing.assert_array_equal(tr.road_point[:, :, :2], tr.spindle_pos[:, :, :2])
    assert np.abs(tr.contact_point[:, :, 2]).max() < 1e-12
    # contact point below the wheel centre (x within the patch, y within the tire width)
    assert np.abs(tr.contact_point[:, :, :2] - tr.spindle_pos[:, :, :2]).max() < 0.1
    np.testing.assert_array_equal(tr.drive_torque[:2], 0.0)          # rear-wheel drive
    np.testing.assert_array_equal(tr.drive_torque[2], tr.drive_torque[3])
    # the tire's normal load is the recorded Fz on a flat road (no enveloping tilt)
    np.testing.assert_allclose(tr.wheel_load, W[:, :, 2], rtol=1e-6, atol=1e-6)
    assert tr.wrench_true is None                    # no noise requested
    assert tr.info["road_spec"] == "flat" and tr.info["seed"] == 2 and tr.info["vehicle"] == "ref"
    # default measurement chain: RK4 at 4 kHz, anti-alias FIR 150 Hz, decimated to 1 kHz
    aa = tr.info["antialias"]
    assert tr.info["substeps"] == 4 and tr.info["step_s"] == pytest.approx(2.5e-4)
    assert (aa["corner_hz"], aa["passband_hz"], aa["stopband_hz"], aa["fs_hz"]) == \
        pytest.approx((150.0, 100.0, 200.0, 4000.0))
    assert "anti-alias FIR 150 Hz" in proc.stdout
    # chassis x advances at the controlled speed: 50 km/h over 1.5 s
    dx = tr.chassis_pose[-1, 0] - tr.chassis_pose[0, 0]
    assert dx == pytest.approx(50 / 3.6 * 1.5, rel=0.01)


def test_seed_reproducible_and_overwrite(tmp_path):
    """Same command -> the same bytes; another seed -> another road (and noise)."""
    args = ["--road", "iso8608:C", "--duration", 0.5, "--noise", "2,offset=10", "--seed", 5]
    a, b = tmp_path / "1" / "drive", tmp_path / "2" / "drive"    # same name: same MCAP name
    a.parent.mkdir()
    b.parent.mkdir()
    assert roadcalc("measure", "-o", a, *args).returncode == 0
    assert roadcalc("measure", "-o", b, *args).returncode == 0
    assert bag_bytes(a) == bag_bytes(b)
    # noise: measured = true + offset + N(0, std), seeded (core.virtual.measure)
    d = read_drive(a)
    _, tr = read_truth(a, parts=["wrench", "road"])
    e = d.wrench_array() - tr.wrench_true
    n = e.size                                             # 24 channels x 501 samples
    assert abs(e.mean() - 10.0) < 5 * 2.0 / np.sqrt(n)     # 5 sigma of the sample mean
    assert e.std() == pytest.approx(2.0, rel=5 / np.sqrt(2 * n))
    # another seed on --overwrite: a different road under the wheels
    p = roadcalc("measure", "-o", b, *args[:-1], 6, "--overwrite")
    assert p.returncode == 0, p.stderr
    _, tr6 = read_truth(b, parts=["road"])
    dz = tr6.road_height - tr.road_height
    assert np.sqrt(np.mean(dz ** 2)) > 1e-3                # class C: road RMS ~ cm
    assert read_truth(b, parts=[])[1].info["seed"] == 6


def test_bad_input_exit_2(tmp_path, flat_bag, capsys):
    """Exit status 2 and one line naming the problem (in-process: these fail before computing)."""
    from roadcalc_ros.cli import main

    def err(*args):
        status = main(["measure", *map(str, args)])
        captured = capsys.readouterr()
        return subprocess.CompletedProcess(args, status, captured.out, captured.err)

    out = tmp_path / "x"
    one_error_line(err("-o", out, "--vehicle", "nope"), "unknown vehicle 'nope'")
    one_error_line(err("-o", out, "--road", "iso8608:Q"), "term 0", "A..H")
    one_error_line(err("-o", out, "--road", "cleat@10:0.01"), "term 0", "dimension")
    one_error_line(err("-o", out, "--duration", -1), "--duration")
    one_error_line(err("-o", out, "--speed", 0), "--speed")
    one_error_line(err("-o", out, "--noise", "std=-1"), "--noise", "std")
    one_error_line(err("-o", out, "--noise", "5,gain=2"), "--noise", "item 1")
    one_error_line(err("-o", out, "--antialias", "fast"), "--antialias", "'off'")
    one_error_line(err("-o", out, "--antialias", -5), "--antialias", "> 0")
    # stop band from 4/3 x 400 Hz = 533 Hz > 500 Hz (Nyquist of --rate 1000): no anti-aliasing
    one_error_line(err("-o", out, "--antialias", 400), "--antialias 400 Hz", "Nyquist", "375")
    one_error_line(err("-o", flat_bag[0]), "exists", "--overwrite")
    one_error_line(err("-o", tmp_path / "no" / "x"), "parent directory")
    notbag = tmp_path / "notes"
    notbag.mkdir()
    (notbag / "notes.txt").write_text("keep me")
    one_error_line(err("-o", notbag, "--overwrite"), "not a bag", "not replaced")
    assert (notbag / "notes.txt").read_text() == "keep me"
    assert not out.exists()
    with pytest.raises(SystemExit) as ex:                  # --help shows the road grammar
        main(["measure", "--help"])
    assert ex.value.code == 0 and "iso8608:CLASS" in capsys.readouterr().out


def test_diverging_run_exit_1(tmp_path, capsys, monkeypatch):
    """A run that fails (the core reports a non-finite state) exits 1, one line, no output."""
    from roadcalc_ros.cli import main
    from roadcalc_ros.core.virtual import measure

    def diverge(*args, **kw):
        raise FloatingPointError("virtual_measurement: state not finite at t = 0.1550 s")

    monkeypatch.setattr(measure, "virtual_measurement", diverge)
    out = tmp_path / "x"
    assert main(["measure", "-o", str(out), "--no-progress"]) == 1
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "not finite" in lines[0] and "nothing written" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_interrupt_writes_nothing(tmp_path):
    """Ctrl-C during the computation: exit 130, no output bag, no temporary directory left."""
    out = tmp_path / "int"
    p = subprocess.Popen([sys.executable, "-m", "roadcalc_ros.cli", "measure", "-o", str(out),
                          "--duration", "6"], cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    first = p.stderr.readline()                 # first progress line: the run is under way
    assert "%" in first, first
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "interrupted" in err
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# the shipped virtual measurements (bags/README.md)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def shipped():
    return {v: read_drive(p) for v, p in SHIPPED.items()}


def test_shipped_names_counts(shipped):
    vehicles = [p.name for p in (REPO / "bags").iterdir() if (p / "metadata.yaml").is_file()
                and not p.name.startswith("synthetic_")]
    assert sorted(vehicles) == sorted(p.name for p in SHIPPED.values())
    assert [n for n in vehicles if n.startswith("ref")] == ["ref_isoC_50kmh_10s"]
    script = (REPO / "scripts" / "make_drives.sh").read_text()
    assert f'ROAD="{SHIPPED_ROAD}"' in script
    names = {"ref": "VehicleRef", "var1": "VehicleVar1", "var2": "VehicleVar2", "var3": "VehicleVar3"}
    for v, d in shipped.items():
        assert d.n == 10001 and d.duration == pytest.approx(10.0, abs=1e-9) and d.partial is None
        assert d.sample_period == pytest.approx(1e-3, rel=1e-9)
        assert d.topics == {**{f"/spindle/{w}/wrench": "geometry_msgs/msg/WrenchStamped"
                               for w in WHEELS}, **truth_topics(),
                            # recorded sensors, in the bag's second file (scripts/add_sensors.py)
                            "/chassis/odom": "nav_msgs/msg/Odometry",
                            "/chassis/imu": "sensor_msgs/msg/Imu",
                            "/spindle/joint_states": "sensor_msgs/msg/JointState"}
        info = read_truth(d.path, parts=[])[1].info
        assert (info["vehicle"], info["vehicle_name"], info["road_spec"], info["seed"],
                info["speed_kmh"], info["rate_hz"], info["noise"]) == \
            (v, names[v], SHIPPED_ROAD, 0, 50.0, 1000.0, None)
        assert np.all(np.isfinite(d.wrench_array()))
        size = sum(p.stat().st_size for p in d.path.iterdir())
        assert size < 40e6                                          # small enough for git


def test_shipped_measurement_chain(shipped):
    """The shipped drives were recorded through the anti-alias chain (bags/README.md): RK4 at
    4 kHz, zero-phase FIR with corner 150 Hz (stop band from 200 Hz <= 500 Hz Nyquist)."""
    for v, d in shipped.items():
        info = read_truth(d.path, parts=[])[1].info
        aa = info["antialias"]
        assert info["substeps"] == 4 and info["step_s"] == pytest.approx(2.5e-4), v
        assert (aa["corner_hz"], aa["stopband_hz"], aa["fs_hz"]) == pytest.approx((150, 200, 4000))
        assert aa["stopband_gain"] <= 2e-4 and aa["passband_ripple"] <= 2e-4
    # spectrum of the recorded loads: above the 200 Hz stop-band edge only the filter's
    # leakage is left: <= the stop-band gain (1.1e-4) times the 1-100 Hz band's RMS in every
    # channel (measured <= 3.7e-6; the raw 1 kHz recording had ~20 % of the Fx RMS above 100 Hz,
    # issue 5 §3)
    W = shipped["ref"].wrench_array()
    X = np.abs(np.fft.rfft((W - W.mean(axis=1, keepdims=True)) * np.hanning(W.shape[1])[:, None],
                           axis=1)) ** 2
    f = np.fft.rfftfreq(W.shape[1], 1e-3)
    hi = np.sqrt(X[:, f >= 200].sum(axis=1))
    lo = np.sqrt(X[:, (f >= 1) & (f <= 100)].sum(axis=1))
    assert np.all(hi <= aa["stopband_gain"] * lo), hi / lo


def _carrier_fit(v, d):
    """Least-squares fit of the carrier's vertical force balance (module docstring)."""
    from roadcalc_ros.core.models.vehicle import VehicleModel, rotation_zyx
    m = VehicleModel(load_vehicle(v), target_speed=50 / 3.6)
    t, tr = read_truth(d.path, parts=["chassis", "state"])
    attach = tr.chassis_pose[None, :, :3] + np.einsum("nij,wj->wni",
                                                      rotation_zyx(tr.chassis_pose[:, 3:]), m.r0)
    s = tr.spindle_pos[:, :, 2] - attach[:, :, 2]                   # suspension travel [m]
    sd = np.gradient(s, t, axis=1)                                  # [m/s]
    F = d.wrench_array()[:, :, 2] - m.m_u[:, None] * (tr.spindle_acc[:, :, 2] + m.g)   # [N]
    fits = []
    for j in range(4):
        A = np.column_stack([np.ones_like(t), s[j], np.maximum(sd[j], 0), np.minimum(sd[j], 0),
                             s[j] - s[j ^ 1]])
        c, *_ = np.linalg.lstsq(A, F[j], rcond=None)
        assert np.std(F[j] - A @ c) < 0.01 * np.std(F[j])           # the balance is explained
        fits.append(c)
    return m, np.array(fits)


def test_shipped_variants_differ_as_configured(shipped):
    fz = {v: d.wrench_array()[:, :, 2].sum(axis=0).mean() for v, d in shipped.items()}
    # var1: +100 kg chassis -> mean total Fz + 100 kg x g (Newton, mean vertical acceleration ~0)
    assert fz["var1"] - fz["ref"] == pytest.approx(100.0 * G, rel=0.005)
    for v in ("var2", "var3"):                     # springs only: the same weight
        assert fz[v] == pytest.approx(fz["ref"], rel=1e-3)
        assert not np.array_equal(shipped[v].wrench_array(), shipped["ref"].wrench_array())
    k = {}
    for v, d in shipped.items():
        m, c = _carrier_fit(v, d)
        np.testing.assert_allclose(c[:, 1], m.k_s, rtol=0.02)       # spring rate [N/m]
        np.testing.assert_allclose(c[:, 2], m.c_comp, rtol=0.02)    # bump damping [N s/m]
        np.testing.assert_allclose(c[:, 3], m.c_reb, rtol=0.02)     # rebound damping
        np.testing.assert_allclose(c[:, 4], m.k_arb, rtol=0.03)     # anti-roll bar [N/m]
        k[v] = c[:, 1]
    np.testing.assert_allclose(k["var1"] / k["ref"], 1.0, rtol=0.01)
    np.testing.assert_allclose(k["var2"] / k["ref"], 1.5, rtol=0.01)
    np.testing.assert_allclose(k["var3"] / k["ref"], 0.7, rtol=0.01)


def test_step1_on_shipped_reference(shipped):
    """Step 1 with the truth chassis pose as guidance reference and the initial state from truth
    reproduces the truth spindle motion (issue 4 §5)."""
    from roadcalc_ros.core.method.step1 import Guide, simulate_step1, state_from_truth
    from roadcalc_ros.core.models.vehicle import VehicleModel
    d = shipped["ref"]
    t, tr = read_truth(d.path, parts=["chassis", "state", "drive_torque"])
    m = VehicleModel(load_vehicle("ref"), target_speed=50 / 3.6)
    sp = tr.spindle_pos
    x0 = state_from_truth(m, tr.chassis_pose[0], tr.chassis_velocity[0], sp[:, 0],
                          tr.spindle_vel[:, 0], tr.drive_torque[:, 0].sum())
    r = simulate_step1(m, d.t, d.wrench_array(), x0,
                       guide=Guide(reference=tr.chassis_pose, spin_reference=sp[:, :, 4].T))
    z = sp[:, :, 2]
    rms = np.sqrt(np.mean((z - z.mean(axis=1, keepdims=True)) ** 2, axis=1))
    err = np.sqrt(np.mean((r.pos[:, :, 2] - z) ** 2, axis=1))
    assert np.all(rms > 0.005)                                      # a real excitation
    assert np.all(err <= 0.01 * rms), err / rms
    assert np.abs(r.pos[:, :, 0] - sp[:, :, 0]).max() <= 0.01      # x drift <= 1 cm in 10 s
