"""Issue 14: failures end cleanly. A node failing mid-stream ends `roadcalc run` with exit 1 and a
marked partial bag; a recorder whose publisher vanished says so and gives up after
stall_timeout; every set-up error of `run` is found before any node starts (nothing at -o);
vehicle YAML is validated at start-up naming file and key; low sample rates are refused with
the minimum rate (RK4 stability of the linearised system A, checked against the nonlinear
model); absurd sizes and diverging inputs give one line, not a traceback."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.cli import main
from roadcalc_ros.io.bags import BagWriter, read_drive

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def short_drive(tmp_path_factory, ref_bag):
    """2 s of the reference drive's loads (no truth: `--speed 50` gives the driver's speed)."""
    d = read_drive(ref_bag)
    n = 2000
    root = tmp_path_factory.mktemp("drives")
    W = d.wrench_array()[:, :n].copy()
    with BagWriter(root / "plain") as wr:
        wr.write_wrenches(d.t[:n], W)
    W[2, 1000, 2] = 1e30                                     # one absurd sample mid-drive
    with BagWriter(root / "huge") as wr:
        wr.write_wrenches(d.t[:n], W)
    W = d.wrench_array()[:, : 10 * n : 10]                   # every 10th sample: 100 Hz
    with BagWriter(root / "slow") as wr:
        wr.write_wrenches(d.t[: 10 * n : 10], W)
    return root


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.dds
def test_run_ends_with_exit_1_and_a_partial_bag_when_a_node_fails(short_drive, tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", "run", str(short_drive / "huge"),
                        "-o", str(out), "--speed", "50", "--no-check"], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stderr
    assert "a node failed: vehicle_node: step 1 diverged in samples 1000.." in p.stderr
    assert "Traceback" not in p.stderr
    meta = (out / "metadata.yaml").read_text()
    assert "roadcalc_ros.partial" in meta and "step 1 diverged" in meta
    from roadcalc_ros.io.bags import read_topic_arrays
    t, _ = read_topic_arrays(out, "/spindle/rl/wrench")
    # the loads up to the failure at least (in a burst the replay may have sent all 2000: its
    # credit, max_ahead 2000, is the whole drive, and the recorder keeps what it received)
    assert 1000 <= len(t) <= 2000
    ts, _ = read_topic_arrays(out, "/spindle/rl/state")
    assert 0 < len(ts) <= 1000                              # step 1's motion ends at the failure


@pytest.mark.dds
@pytest.mark.processes
def test_recorder_reports_a_vanished_publisher_and_gives_up_after_stall_timeout(synthetic_bag, tmp_path):
    from test_processes import LineWatcher, ros2_run_argv
    from test_signals import recording_started, wait_until

    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log"))
    out = tmp_path / "rec"
    ns = f"__ns:=/stall_{os.getpid()}"
    rec = subprocess.Popen(ros2_run_argv("recorder_node", "-r", ns, "-p", f"output:={out}",
                                         "-p", "stall_timeout:=3.0"),
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = LineWatcher(rec)
    assert log.wait_for("recording 4 streams", 300), log.text()
    rep = subprocess.Popen(ros2_run_argv("replay_node", "-r", ns, "-p", f"bag:={synthetic_bag}",
                                         "-p", "window:=10", "-p", "rate:=0.25"),
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: recording_started(out), 300, rec), log.text()
        # the publisher dies mid-drive (SIGTERM: its participant leaves the graph at once; after
        # SIGKILL DDS notices only when the lease expires, and stall_timeout ends the recording)
        rep.send_signal(signal.SIGTERM)
        assert log.wait_for("publisher disappeared", 120), log.text()
        status = rec.wait(timeout=300)
    finally:
        rep.kill()
        rep.wait()
        rec.kill()
    text = log.text()
    assert status == 1, text
    meta = (out / "metadata.yaml").read_text()
    assert "stall_timeout 3" in meta and "roadcalc_ros.partial" in meta


def _yaml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_run_preflight_refuses_set_up_errors_before_any_node_starts(short_drive, tmp_path, capsys):
    neg = _yaml(tmp_path / "negative.yaml", "base: ref\nname: neg\nchassis:\n  mass: -1350.0\n")
    bad_sur = _yaml(tmp_path / "sur.yaml", "surrogate:\n  mass: -1\n")
    corrupt = tmp_path / "corrupt"
    shutil.copytree(short_drive / "plain", corrupt)
    (mcap,) = corrupt.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    data[len(data) // 3] ^= 0xFF                            # a flipped byte inside a chunk
    mcap.write_bytes(bytes(data))
    plain = short_drive / "plain"
    cases = [
        (["--rate", "-1", "--speed", "50"], plain, "--rate"),
        (["--vehicle", "nosuchcar", "--speed", "50"], plain, "unknown vehicle 'nosuchcar'"),
        (["--vehicle", str(neg), "--speed", "50"], plain, f"{neg}: vehicle parameters: 'chassis.mass' must be > 0"),
        (["--surrogate", str(bad_sur), "--speed", "50"], plain, str(bad_sur)),
        (["--speed", "50"], short_drive / "slow", "minimum 136.5 Hz"),
        ([], plain, "no --speed"),
        (["--speed", "50"], corrupt, "roadcalc repair"),
    ]
    for extra, bag, needle in cases:
        out = tmp_path / "out"
        assert main(["run", str(bag), "-o", str(out), "--no-check", *extra]) == 2, extra
        line = one_line(capsys.readouterr().err)
        assert needle in line, (needle, line)
        assert not out.exists() and not list(tmp_path.glob(".out.*")), extra   # nothing at -o


def test_vehicle_yaml_is_validated_at_start_up_by_both_nodes(tmp_path, capsys, ros_context):
    from roadcalc_ros.nodes.entry import run_nodes
    from roadcalc_ros.nodes.inversion import InversionNode
    from roadcalc_ros.nodes.vehicle import VehicleNode
    from rclpy.parameter import Parameter

    neg = _yaml(tmp_path / "negative.yaml", "base: ref\nname: neg\naxles:\n  rear:\n    unsprung_mass: -35\n")
    for cls, extra in ((VehicleNode, {}), (InversionNode, {"wheel": "fl"})):
        status = run_nodes(lambda context: [cls(context=context, **extra, parameter_overrides=[
            Parameter("vehicle", value=str(neg))])], prog=cls.__name__, context=ros_context)
        assert status == 2
        line = one_line(capsys.readouterr().err)
        assert str(neg) in line and "axles.rear.unsprung_mass" in line, line


def test_rk4_limit_of_step_1_matches_the_nonlinear_model():
    """The linearised limit (136.5 Hz for ref) separates diverging from working rates of the
    nonlinear system A integrated with the same RK4: 125 and 135 Hz diverge, 140 Hz works."""
    from roadcalc_ros.core.method.rates import step1_limit
    from roadcalc_ros.core.numerics.stability import (IMAG_AXIS, REAL_AXIS, rk4_amplification,
                                                      rk4_max_step)
    from roadcalc_ros.core.models.vehicle import VehicleModel, rk4_step
    from roadcalc_ros.io.config import load_vehicle

    # the region's axis crossings (Hairer-Wanner): |R| = 1 there
    assert rk4_max_step(-1.0) == pytest.approx(-REAL_AXIS, rel=1e-9)
    assert rk4_max_step(1j) == pytest.approx(IMAG_AXIS, rel=1e-9)
    assert rk4_amplification(REAL_AXIS) == pytest.approx(1.0, abs=1e-12)
    veh = load_vehicle("ref")
    lim = step1_limit(veh)
    assert 130.0 < lim["min_rate"] < 140.0
    model = VehicleModel(veh, target_speed=13.9)
    x0 = model.initial_state(13.9)
    W = np.asarray(model.static_wheel_loads(), dtype=float)
    rng = np.random.default_rng(0)
    for rate, stable in ((125.0, False), (135.0, False), (140.0, True)):
        h = 1.0 / rate
        x = x0 + 1e-6 * rng.standard_normal(x0.size)
        with np.errstate(all="ignore"):
            for k in range(int(3 * rate)):
                x = rk4_step(lambda t, y: model.rhs(t, y, W), k * h, x, h)
        # stable: the car drove 3 s (positions and spin angles grow by ~250); unstable: > 1e9
        dev = np.abs(x - x0).max() if np.all(np.isfinite(x)) else np.inf
        assert (dev < 1e4) == stable, (rate, dev)


def test_measure_refuses_absurd_duration_and_low_rate(tmp_path, capsys):
    assert main(["measure", "-o", str(tmp_path / "m"), "--duration", "1e9"]) == 2
    assert "GB of memory" in one_line(capsys.readouterr().err)
    assert main(["measure", "-o", str(tmp_path / "m"), "--rate", "1"]) == 2
    assert "minimum 136.5 Hz" in one_line(capsys.readouterr().err)
    assert not (tmp_path / "m").exists()


def _ab_equilibrium(surrogate_file):
    """System AB of ref on a level road in static equilibrium (as core.method.rates.ab_limit
    linearises it); also the spindle velocities (the road rolls under the car)."""
    from roadcalc_ros.core.method.coupled import _spindle_pos_vel
    from roadcalc_ros.core.models.surrogates import from_config
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.io.config import config_dir, load_vehicle, load_yaml

    conf = load_yaml(config_dir() / surrogate_file)
    conf.pop("_source", None)
    sur = from_config(conf)
    veh = load_vehicle("ref")
    model = VehicleModel(veh, target_speed=13.9)
    x = model.initial_state(13.9)
    q_r, v_r = _spindle_pos_vel(x)
    fz = model.static_wheel_loads()[:, 2]
    u0 = q_r.copy()
    u0[:, 2] += fz * sur.static_compliance() + sur.static_sag_excess(fz)
    q_b, v_b = sur.rest_state(q_r, v_r, np.zeros((4, 6)), u0)
    return veh, sur, model, x, u0, q_b, v_b, v_r


@pytest.mark.parametrize("surrogate_file, limits, duration", [
    ("surrogate.yaml", (353.0, 353.5), 2.0),        # the paper's diagonal surrogate as shipped
    ("surrogate_nl.yaml", (300.0, 450.0), 1.5),     # (its parameters are tuned by issue 13)
])
def test_rk4_limit_of_system_ab_matches_the_nonlinear_model(surrogate_file, limits, duration):
    """System AB's linearised limit (353.2 Hz with the shipped diagonal surrogate: its vertical
    belt) separates diverging from working rates of simulate_coupled itself (the RK4 of
    `simulate`, `run`'s check and the study), started in static equilibrium on a level road
    rolling at the car's speed, 1.5-2 s: 12 and 1.5 Hz below the limit the loads grow by kN or
    diverge, 2.5 Hz above they stay within 1 kN (measured: 40 N)."""
    from roadcalc_ros.core.method.coupled import simulate_coupled
    from roadcalc_ros.core.method.rates import ab_limit
    from roadcalc_ros.core.numerics.stability import rk4_max_step, rk4_max_steps

    veh, sur, model, x, u0, q_b, v_b, v_r = _ab_equilibrium(surrogate_file)
    lim = ab_limit(veh, sur)
    assert limits[0] < lim["min_rate"] < limits[1], lim["min_rate"]
    # the vectorised step limits are the scalar ones
    lam = lim["eigenvalues"]
    assert np.array_equal(rk4_max_steps(lam), [rk4_max_step(v) for v in lam])
    f = lim["min_rate"]
    rates = ((f - 12.0, False), (f - 1.5, False), (f + 2.5, True))
    rng = np.random.default_rng(0)
    for rate, stable in rates:
        n = int(duration * rate)
        t = np.arange(n) / rate
        u = np.repeat(u0[:, None, :], n, axis=1)
        u[:, :, 0] += v_r[:, None, 0] * t                       # the road under the rolling car
        u[:, :, 4] += v_r[:, None, 4] * t                       # ry: the spin (includes it)
        x1 = x + 1e-6 * rng.standard_normal(x.size)
        try:
            with np.errstate(all="ignore"):
                res = simulate_coupled(model, sur, t, u, x1, q_b, v_b)
            dev = np.abs(res.wrench - res.wrench[:, :1]).max()
        except FloatingPointError:                              # "state not finite at t = ..."
            dev = np.inf
        # stable: the loads stay within 1 kN of the static ones; unstable: they grow without bound
        assert (dev < 1e3) == stable, (rate, dev)


@pytest.fixture(scope="module")
def ab_rate_drives(tmp_path_factory):
    """Virtual measurements just below and just above system AB's minimum rate (353.2 Hz), both
    above step 1's (136.5 Hz): 0.6 s, no sensors (step 1 guided by the truth)."""
    root = tmp_path_factory.mktemp("ab_rate")
    for name, vehicle, rate in (("ref_345", "ref", 345), ("ref_360", "ref", 360),
                                ("var1_345", "var1", 345)):
        assert main(["measure", "-o", str(root / name), "--vehicle", vehicle, "--rate", str(rate),
                     "--duration", "0.6", "--sensors", "none", "--no-progress"]) == 0
    return root


def test_system_ab_refuses_a_drive_below_its_minimum_rate_up_front(ab_rate_drives, tmp_path,
                                                                   capsys):
    """`simulate`, `run` (its Theorem-2 check) and `study` refuse a drive sampled below system
    AB's RK4 limit before integrating: exit 2, one line with the rate, the minimum and why,
    nothing written; just above it `simulate` works."""
    d = ab_rate_drives
    for rate in (345, 360):
        assert main(["invert", str(d / f"ref_{rate}"), "-o", str(tmp_path / f"inv_{rate}")]) == 0
    capsys.readouterr()
    sim = tmp_path / "sim_345"
    assert main(["simulate", str(tmp_path / "inv_345"), "-o", str(sim), "--vehicle", "ref"]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith(f"roadcalc simulate: error: {tmp_path / 'inv_345'}: sample rate 345 Hz "
                           f"is below the minimum 353.2 Hz of system AB"), line
    assert "stiffest mode 155 Hz" in line and "q_B z" in line and ">= 354 Hz" in line, line
    assert not sim.exists()
    assert main(["simulate", str(tmp_path / "inv_360"), "-o", str(tmp_path / "sim_360"),
                 "--vehicle", "ref"]) == 0
    assert read_drive(tmp_path / "sim_360").n == read_drive(d / "ref_360").n
    capsys.readouterr()
    # run: refused in its preflight (no node started, nothing at -o); --no-check skips AB
    out = tmp_path / "run_345"
    assert main(["run", str(d / "ref_345"), "-o", str(out)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "sample rate 345 Hz is below the minimum 353.2 Hz of system AB" in line, line
    assert "give --no-check" in line and not out.exists()
    # study: every surrogate (and vehicle) with its --substeps
    folder = tmp_path / "bags"
    folder.mkdir()
    for name in ("ref_345", "var1_345"):
        shutil.copytree(d / name, folder / name)
    study = tmp_path / "study"
    for jobs in ("1", "2"):       # --jobs 2: checked after the inversion, before system AB
        assert main(["study", "--bags", str(folder), "-o", str(study), "--vehicles", "ref,var1",
                     "--jobs", jobs]) == 2
        err = capsys.readouterr().err                 # (after its "reading BAG ..." progress)
        errors = [ln for ln in err.splitlines() if "error" in ln]
        assert len(errors) == 1 and "Traceback" not in err, err
        line = errors[0]
        assert "(linear surrogate): sample rate 345 Hz is below the minimum 353.2 Hz" in line, line
        assert "or --substeps 2" in line and not study.exists()
        assert "surrogate) with" not in err, err      # refused before any system AB run


def test_simulate_of_a_profile_spike_names_topic_sample_and_channel(short_drive, tmp_path, capsys):
    inv = tmp_path / "inv"
    assert main(["invert", str(short_drive / "plain"), "-o", str(inv), "--speed", "50"]) == 0
    capsys.readouterr()
    d = read_drive(inv)
    u = np.stack([d.profiles[w] for w in WHEELS])
    u[1, 1000, 2] = 1e6                                      # a 1e6 m spike, fr, z
    spike = tmp_path / "spike"
    with BagWriter(spike) as wr:
        wr.write_wrenches(d.t, d.wrench_array())
        wr.write_states(d.t, *(np.stack([d.states[w][i] for w in WHEELS]) for i in range(3)))
        wr.write_profiles(d.t, u)
    assert main(["simulate", str(spike), "-o", str(tmp_path / "sim"), "--vehicle", "ref"]) == 1
    line = one_line(capsys.readouterr().err)
    assert "/road/fr/profile sample 1000 channel z" in line and "diverged" in line, line
    assert not (tmp_path / "sim").exists()
