"""``roadcalc study``'s speed-ups (issue 12) leave its outputs as they were.

* ``compare_channels`` computes each metric without re-validating its inputs, from rainflow
  cycles cached as arrays: every number equal (bit for bit) to the public functions of
  ``core.metrics`` applied one by one (the code path before), on signals with ties, plateaus
  and constant channels.
* The study's baseline is computed once per variant: equal, for every surrogate, to
  ``compare_channels`` of the variant's measured loads and the reference's (as before, once per
  surrogate), and not shared between them.
* best_lag's cross-correlation through scipy.fft (scipy.signal's FFT path repeated; its import
  left out) equals ``scipy.signal.correlate`` bit for bit.
* The figures: drawn without pyplot and written with zlib level 1, the decoded pixels equal
  those of the pyplot route with the default PNG compression (the old code, drawn in the test).
* The study's stages: each vehicle's loads ("vehicle", drawn meanwhile with --jobs 2) as soon as
  its system AB runs are done.
* ``--jobs 2`` (RK4 limits, figures and half of the drives' metrics in a second process,
  ``cli.background``) writes the same
  bytes as ``--jobs 1`` (report.md, metrics.json but its timings, every PNG); a failing
  background task leaves the work to this process.
"""
from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

from roadcalc_ros.core import metrics as M


def _signals(seed=0, n=3000):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    base = np.cumsum(rng.normal(size=n)) + 5.0 * np.sin(2 * np.pi * 3 * t)
    sigs = [base, np.round(base, 0),                       # plateaus and repeated values
            base * 1.1 + 0.3 * rng.normal(size=n), np.roll(base, 7)]
    return sigs


def _old_channel_metrics(r, s, dt, k, max_lag, n_levels):
    """The per-channel metrics as compare_channels computed them before (public functions)."""
    m = dict.fromkeys(M.METRIC_KEYS, float("nan"))
    if np.any(r != 0.0):
        m["rms_error"] = M.rms_error(r, s)
    if np.ptp(r) > 0.0:
        m["correlation"] = M.correlation(r, s)
        m["lag"], m["lag_correlation"] = M.best_lag(r, s, dt, max_lag)
        m["damage_ratio"] = M.damage_ratio(r, s, k)
        m["level_crossing_error"] = M.level_crossing_comparison(r, s, n_levels)["max_log_ratio"]
    return m


def _same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_compare_channels_equals_the_public_functions_bit_for_bit():
    sigs = _signals()
    n = sigs[0].size
    ref = {"fl": np.column_stack([sigs[0], sigs[1], np.zeros(n), np.full(n, 2.0), sigs[2],
                                  sigs[3]]),
           "rr": np.column_stack(sigs[::-1] + sigs[:2])}
    sim = {"fl": np.column_stack([sigs[2], sigs[3], sigs[0], sigs[1], np.full(n, 1.0),
                                  sigs[0]]),
           "rr": np.column_stack(sigs + sigs[2:])}
    M._CYCLES.clear()
    got = M.compare_channels(ref, sim, 1e-3, k=5.0)
    M._CYCLES.clear()
    for w in ref:
        for j, ch in enumerate(M.CHANNELS):
            old = _old_channel_metrics(ref[w][:, j], sim[w][:, j], 1e-3, 5.0, 0.2, 32)
            for key in M.METRIC_KEYS:
                assert _same(got[w][ch][key], old[key]), (w, ch, key, got[w][ch][key], old[key])
    # a constant channel: NaN but the RMS error; an all-zero one: NaN throughout
    assert math.isnan(got["fl"]["Mx"]["damage_ratio"]) and got["fl"]["Mx"]["rms_error"] > 0
    assert all(math.isnan(v) for v in got["fl"]["Fz"].values())


def test_rainflow_cycles_cached_as_arrays_returns_the_librarys_count():
    import rainflow

    x = _signals(1)[1]
    M._CYCLES.clear()
    lib = [(float(r), float(c)) for r, c in rainflow.count_cycles(x.tolist()) if r > 0]
    first = M.rainflow_cycles(x)
    again = M.rainflow_cycles(x)                 # from the cache
    assert first == lib and again == lib and all(type(r) is float for r, _ in again)
    again.append((1.0, 1.0))                     # the caller's list, not the cache
    assert M.rainflow_cycles(x) == lib
    assert M.rainflow_cycles([1.0, 1.0, 1.0]) == [] and M.rainflow_cycles([0.0, 2.0]) == [(2.0, 0.5)]
    # pseudo-damage and damage ratio from the cached arrays, as from the lists
    d = sum(c * r ** 5 for r, c in lib)
    assert M.pseudo_damage(x) == pytest.approx(d, rel=1e-13)
    y = 1.5 * x
    assert M.damage_ratio(x, y) == pytest.approx(1.5 ** 5, rel=1e-12)
    with pytest.raises(ValueError, match="constant"):
        M.damage_ratio(np.ones(10), x[:10])


def test_correlation_by_scipy_fft_equals_scipy_signal_correlate_bit_for_bit():
    """best_lag's cross-correlation repeats scipy.signal.correlate's FFT path with scipy.fft
    (long signals): every value equal, bit for bit, on both sides of scipy's choice of method,
    for equal and unequal lengths and signals with a large mean."""
    from scipy.signal import choose_conv_method, correlate

    rs = np.random.default_rng(5)
    fft_taken = 0
    for n1, n2 in [(2, 2), (3, 7), (500, 500), (2000, 2000), (2400, 2400), (2600, 2600),
                   (3000, 2999), (4096, 4096), (9498, 9498), (10001, 10001), (7000, 3000),
                   (3001, 12000), (20011, 20011)]:
        a = rs.standard_normal(n1) * 1e3 + 4e3
        b = np.cumsum(rs.standard_normal(n2))
        want = correlate(a, b, mode="full", method="auto")
        got = M._correlate_full(a, b)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), (n1, n2)
        if M._fft_chosen(n1, n2):             # taken only where scipy takes the FFT too
            assert choose_conv_method(a, b[::-1]) == "fft"
            fft_taken += 1
    assert fft_taken == 7                     # the pairs from 3000 samples on


def test_metrics_of_long_signals_do_not_import_scipy_signal():
    """compare_channels on 5000-sample signals (best_lag through scipy.fft) in a fresh process:
    scipy.signal (0.6 s of import with scipy.stats) stays unimported."""
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from roadcalc_ros.core import metrics as M\n"
            "rs = np.random.default_rng(0)\n"
            "r = np.cumsum(rs.standard_normal((5000, 6)), axis=0)\n"
            "m = M.compare_channels({'fl': r}, {'fl': r + rs.standard_normal((5000, 6))}, 1e-3)\n"
            "assert 0.5 < m['fl']['Fz']['correlation'] <= 1.0\n"
            "print('scipy.signal' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_study_baseline_once_per_variant_equals_per_surrogate(tmp_path):
    from roadcalc_ros.core.study.invariance import StudyDrive, _as_dict, run_study
    from roadcalc_ros.io.config import config_dir, load_surrogate, load_vehicle, load_yaml

    from roadcalc_ros.cli.study import drive_from_bag
    from roadcalc_ros.io.resources import bags_dir

    names = ("ref", "var1")
    drives = {v: drive_from_bag(sorted(bags_dir().glob(f"{v}_*"))[0], v, duration=0.8)
              for v in names}
    assert all(isinstance(d, StudyDrive) for d in drives.values())
    vehicles = {v: load_vehicle(v) for v in names}
    lin = load_surrogate()
    nl = load_yaml(config_dir() / "surrogate_nl.yaml")
    for d in (lin, nl):
        d.pop("_source", None)
    seen = []
    res = run_study(drives, vehicles, {"linear": lin, "nonlinear": nl}, skip=0.2,
                    coupled_substeps=1, stages=lambda stage, part: seen.append(
                        (stage, set(part.simulated.get("linear", {})), part.metrics,
                         set(part.simulated.get("nonlinear", {})), part.info.get("vehicle"),
                         dict(part.measured))))
    # each vehicle's runs with both surrogates, then stage "vehicle" (its loads complete, the
    # variant's measurement aligned as the metrics compare it), then "simulated"
    assert [x[0] for x in seen] == ["inverted", "vehicle", "vehicle", "simulated"]
    assert seen[0][1] == set() and seen[-1][1] == set(names) and seen[-1][2] == {}
    assert [(x[1], x[3], x[4]) for x in seen[1:3]] == [({"ref"}, {"ref"}, "ref"),
                                                       (set(names), set(names), "var1")]
    assert seen[1][5]["var1"] is seen[-1][5]["var1"]
    i0, i1 = res.info["metric_samples"]
    sl = slice(i0, i1)
    old = M.compare_channels(_as_dict(res.measured["var1"][:, sl]),
                             _as_dict(res.measured["ref"][:, sl]), res.info["sample_period"])
    a, b = (res.metrics[s]["var1"]["baseline"] for s in ("linear", "nonlinear"))
    assert json.dumps(a) == json.dumps(old) == json.dumps(b)
    a["fl"]["Fz"]["rms_error"] = -1.0            # copies, not one dict shared by the labels
    assert b["fl"]["Fz"]["rms_error"] == old["fl"]["Fz"]["rms_error"]
    # metrics computed elsewhere (the second process: vehicle_metrics of stage "vehicle"'s
    # loads, sent sliced) are taken as they come; None from there: computed here, the same
    from roadcalc_ros.core.study.invariance import vehicle_metrics
    sent = {}

    def grab(stage, part):
        if stage == "vehicle" and part.info["vehicle"] == "ref":
            i0_, i1_ = part.info["metric_samples"]
            sl_ = slice(i0_, i1_)
            sent["ref"] = vehicle_metrics(
                "ref", {"ref": part.measured["ref"][:, sl_].copy()},
                {s: {"ref": d["ref"][:, sl_].copy()} for s, d in part.simulated.items()},
                part.surrogates, slice(None), part.info["sample_period"], part.info["k"])
    res2 = run_study(drives, vehicles, {"linear": lin, "nonlinear": nl}, skip=0.2,
                     coupled_substeps=1, stages=grab, elsewhere=(("ref",), lambda: sent))
    res3 = run_study(drives, vehicles, {"linear": lin, "nonlinear": nl}, skip=0.2,
                     coupled_substeps=1, elsewhere=(("ref",), lambda: None))
    a["fl"]["Fz"]["rms_error"] = old["fl"]["Fz"]["rms_error"]
    want = json.dumps(res.metrics)
    assert json.dumps(res2.metrics) == want == json.dumps(res3.metrics)
    assert res2.metrics["linear"]["ref"] is sent["ref"]["linear"]
    assert list(res2.metrics["nonlinear"]) == list(res.metrics["nonlinear"]) == list(names)


def _pixels(png: bytes):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"))


def test_figures_pixels_as_drawn_with_pyplot():
    """plot_forces now (own Agg canvas, zlib level 1) vs the same figure drawn as before
    (pyplot figure, tight_layout, savefig at 110 dpi with the default compression)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from roadcalc_ros.core.study import figures as F

    t = np.arange(3000) * 1e-3
    rng = np.random.default_rng(3)
    curves = {f"c{i}": np.cumsum(rng.normal(size=(3000, 6)), axis=0) * 50.0 for i in range(4)}
    new = io.BytesIO()
    F.plot_forces(new, t, curves, t_show=(0.5, 2.0), title="front left")
    # the old code of plot_forces
    sl = F._window(t, (0.5, 2.0))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, ax in enumerate(axes):
        for style, (lab, w) in zip(("k-", "r--", "b:", "g-.", "m--"), curves.items()):
            ax.plot(t[sl], 1e-3 * w[sl, j], style, lw=1.0, label=lab)
        ax.set_ylabel(F._FORCES[j])
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("front left")
    fig.tight_layout()
    old = io.BytesIO()
    fig.savefig(old, format="png", dpi=110)
    plt.close(fig)
    a, b = _pixels(new.getvalue()), _pixels(old.getvalue())
    assert a.shape == b.shape == (770, 990, 4)
    assert np.array_equal(a, b)
    assert new.getvalue() != old.getvalue()      # another zlib level, the same image


_BACKGROUND = """
import numpy as np
from roadcalc_ros.cli.background import Background, BackgroundFailed

b = Background(lambda inbox: ("sum", sum(inbox.get()) + inbox.get()["x"]))
assert b.pid is not None, "did not fork"
b.send(np.arange(100_000.0))                 # larger than a pipe's buffer
b.send({"x": 1.0})
assert b.result() == ("sum", float(np.arange(100_000.0).sum()) + 1.0)

def boom(_inbox):
    raise ValueError("bad")
try:
    Background(boom).result()
    raise AssertionError("no BackgroundFailed")
except BackgroundFailed as exc:
    assert "ValueError: bad" in str(exc), exc
off = Background(lambda inbox: 1, enabled=False)
try:
    off.result()
    raise AssertionError("no BackgroundFailed")
except BackgroundFailed:
    pass
slow = Background(lambda inbox: inbox.get())  # waits for a message that never comes
assert slow.pid is not None
slow.cancel()
assert slow.pid is None
print("ok")
"""


def test_background_result_failure_and_messages():
    """In a fresh process: Background forks only while no other thread runs, which a test
    session (kernel loaders, rclpy) does not promise."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-c", _BACKGROUND], cwd=repo, capture_output=True,
                       text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(repo)))
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def test_background_declines_to_fork_beside_another_thread():
    import threading
    from roadcalc_ros.cli.background import Background, BackgroundFailed
    stop = threading.Event()
    th = threading.Thread(target=stop.wait)
    th.start()
    try:
        b = Background(lambda inbox: 1)
        assert b.pid is None
        with pytest.raises(BackgroundFailed, match="not started"):
            b.result()
    finally:
        stop.set()
        th.join()


#: `roadcalc study` in a fresh process (Background forks only with no other thread running,
#: which a test session does not promise), reporting which background results it collected
_DRIVER = """
import json, sys
from roadcalc_ros.cli import background as B
from roadcalc_ros.cli import main
import roadcalc_ros.cli.study as S
got = []
result = B.Background.result
def keep(self):
    value = result(self)
    got.append(f"figures {len(value['figures'])}, metrics of {','.join(value['metrics'])}"
               if isinstance(value, dict) and "figures" in value else type(value).__name__)
    return value
B.Background.result = keep
if sys.argv[1] == "broken":
    def broken(*a):
        def task(inbox):
            raise RuntimeError("broken on purpose")
        return task
    S._figures_task = S._ab_limits_task = broken
rc = main(sys.argv[2:])
print(json.dumps({"rc": rc, "got": got}))
"""


def _study(tmp_path, name, jobs, how="plain"):
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    out = tmp_path / name
    env = dict(os.environ, PYTHONPATH=str(repo), OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", _DRIVER, how, "study", "-o", str(out),
                        "--duration", "1", "--vehicles", "ref,var1", "--jobs", str(jobs)],
                       env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    rep = json.loads(p.stdout.strip().splitlines()[-1])
    assert rep["rc"] == 0, p.stderr[-3000:]
    return out, rep["got"]


def _outputs(d):
    m = json.loads((d / "metrics.json").read_text())
    m.pop("timings")
    return {"report.md": (d / "report.md").read_bytes(), "metrics": json.dumps(m),
            **{p.name: p.read_bytes() for p in sorted(d.glob("*.png"))}}


def test_jobs_2_writes_the_same_files_as_jobs_1(tmp_path):
    one, got1 = _study(tmp_path, "one", 1)
    two, got2 = _study(tmp_path, "two", 2)
    # the RK4 limits; the figures and the first half of the drives' metrics: the child's
    assert got1 == [] and got2 == ["dict", "figures 4, metrics of ref"]
    one = _outputs(one)
    assert len(one) == 2 + 4 and one == _outputs(two)
    # background tasks that fail: this process does their work, the same files
    three, got3 = _study(tmp_path, "three", 2, "broken")
    assert got3 == [] and _outputs(three) == one


def test_jobs_bad_value(tmp_path, capsys):
    from roadcalc_ros.cli import main

    assert main(["study", "-o", str(tmp_path / "o"), "--jobs", "3"]) == 2
    err = capsys.readouterr().err
    assert "--jobs: expected 1 or 2, got 3" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_ab_limit_with_cached_equilibrium_and_system_a_equals_the_plain_computation():
    """rates.ab_limit keeps the vehicle's equilibrium per vehicle and computes system A's
    derivative once for the Jacobian columns of the surrogate states: the eigenvalues equal
    (bit for bit) the computation as it was (written out here)."""
    from roadcalc_ros.core.method import rates
    from roadcalc_ros.core.method.coupled import _spindle_pos_vel, ab_derivative
    from roadcalc_ros.core.models.surrogates import from_config
    from roadcalc_ros.core.models.vehicle import VehicleModel
    from roadcalc_ros.core.numerics.stability import jacobian, rk4_max_steps
    from roadcalc_ros.io.config import config_dir, load_surrogate, load_vehicle, load_yaml

    lin = load_surrogate()
    nl = load_yaml(config_dir() / "surrogate_nl.yaml")
    for d in (lin, nl):
        d.pop("_source", None)
    rates._STATE_CACHE.clear()
    for veh in ("var1", "ref"):
        for conf in (lin, nl):                     # the second surrogate: cached equilibrium
            params = load_vehicle(veh)
            got = rates.ab_limit(params, conf)
            sur = from_config(conf)
            model = VehicleModel(params, target_speed=13.9)
            x = model.initial_state(13.9)
            q_r, v_r = _spindle_pos_vel(x)
            fz = np.asarray(model.static_wheel_loads(), dtype=float)[:, 2]
            u0 = q_r.copy()
            u0[:, 2] += fz * sur.static_compliance() + sur.static_sag_excess(fz)
            q_b, v_b = sur.rest_state(q_r, v_r, np.zeros((4, 6)), u0)
            f = ab_derivative(model, sur.coupled_terms(),
                              lambda k2, xa: model.rhs(0.0, xa, np.zeros((4, 6))), x.size)
            z0 = np.concatenate((x, q_b.ravel(), v_b.ravel()))
            lam = np.linalg.eig(jacobian(lambda z: f(0, z, u0)[0], z0))[0]
            assert np.array_equal(got["eigenvalues"], lam), (veh, conf.get("model"))
            assert got["h_max"] == float(np.min(rk4_max_steps(lam)))
    assert len(rates._STATE_CACHE) == 2
