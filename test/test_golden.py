"""Golden outputs (issue 15): ``roadcalc invert``, ``roadcalc simulate`` and the study against
values recorded on the code before ``roadcalc_ros/core`` was regrouped (test/data/golden.json).

Behaviour must be unchanged by a refactoring: every number within 1e-12 relative (to the scale
of its channel: the largest magnitude of that channel in the recorded array, so that values
crossing zero are compared at the precision the channel carries). Recorded per array: every
``STRIDE``-th sample plus, over all samples, per channel the sum, the sum of squares and the
largest magnitude (any change anywhere moves these). The invert record (``/roadcalc/invert``) and
every number of the study's ``metrics.json`` except the timings are compared in full.

Re-record (only on purpose, with the old code checked out):
``OPENBLAS_NUM_THREADS=1 .venv/bin/python test/test_golden.py --record``.
``ROADCALC_GOLDEN_RTOL=0`` runs the comparison bit for bit.
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "test" / "data" / "golden.json"
RTOL = float(os.environ.get("ROADCALC_GOLDEN_RTOL", "1e-12"))
STRIDE = 100         # samples kept of the 10 s drive (1 kHz)
STUDY_STRIDE = 75    # samples kept of the 3 s study drives
STUDY_DURATION = 3.0
WHEELS = ("fl", "fr", "rl", "rr")


def _bag(prefix: str) -> Path:
    found = sorted(p for p in (REPO / "bags").glob(f"{prefix}_*") if (p / "metadata.yaml").is_file())
    if not found:
        raise RuntimeError(f"no shipped drive bags/{prefix}_*")
    return found[0]


def _summary(a, stride=None) -> dict:
    """Every ``stride``-th sample (axis -2 is time; none without a stride) and per-channel sums,
    sums of squares and largest magnitudes over all samples."""
    a = np.asarray(a, dtype=float)
    axes = tuple(range(a.ndim - 1))
    out = {"shape": list(a.shape), "sum": a.sum(axis=axes).tolist(),
           "sumsq": (a * a).sum(axis=axes).tolist(), "maxabs": np.abs(a).max(axis=axes).tolist()}
    if stride:
        out["samples"] = a[..., ::stride, :].tolist()
    return out


def _wheels(per_wheel: dict, i: int | None = None) -> np.ndarray:
    return np.stack([per_wheel[w] if i is None else per_wheel[w][i] for w in WHEELS])


def _invert_meta(path) -> dict:
    from roadcalc_ros.io.bags import read_topic_arrays
    _, f = read_topic_arrays(path, "/roadcalc/invert", msgtype="std_msgs/msg/String")
    meta = json.loads(str(f["data"][0]))
    meta.pop("input", None)        # a path of the run
    return meta


def collect(tmp: Path, inv: Path | None = None) -> dict:
    """Run invert, simulate (var1, ref) and the 3 s study; the numbers to compare. ``inv``: the
    truth-guided inversion of the reference drive when already made (conftest's
    ``ref_inverted_truth``, the same call)."""
    from roadcalc_ros.cli.invert import invert_bag
    from roadcalc_ros.cli.simulate import simulate_bag
    from roadcalc_ros.cli.study import VEHICLES, drive_from_bag
    from roadcalc_ros.core.study.invariance import metrics_json, run_study
    from roadcalc_ros.io.bags import read_drive
    from roadcalc_ros.io.config import config_dir, load_surrogate, load_vehicle, load_yaml

    out: dict = {}
    if inv is None:
        inv = tmp / "inv"
        invert_bag(_bag("ref"), inv, guide="truth")   # the recorded run: guided by the truth
    d = read_drive(inv)
    out["invert"] = {"pos": _summary(_wheels(d.states, 0), STRIDE),
                     "vel": _summary(_wheels(d.states, 1), 2 * STRIDE),
                     "acc": _summary(_wheels(d.states, 2), 2 * STRIDE),
                     "profile": _summary(_wheels(d.profiles), STRIDE),
                     "meta": _invert_meta(inv)}
    out["simulate"] = {}
    for veh in ("var1", "ref"):
        sim = simulate_bag(inv, tmp / f"sim_{veh}", vehicle=veh)
        back = read_drive(tmp / f"sim_{veh}")
        out["simulate"][veh] = {"wrench": _summary(back.wrench_array(), STRIDE),
                                "pos": _summary(_wheels(back.states, 0)),
                                "vel": _summary(sim["vel"]),
                                "acc": _summary(sim["acc"]),
                                "same_vehicle": bool(sim["same_vehicle"]),
                                "guided": bool(sim["guided"])}
    # the study as `roadcalc study --duration 3` computes it (figures left out)
    vehicles = {v: load_vehicle(v) for v in VEHICLES}
    lin = load_surrogate(None)
    nl = load_yaml(config_dir() / "surrogate_nl.yaml")
    for s in (lin, nl):
        s.pop("_source", None)
    drives = {v: drive_from_bag(_bag(v), v, STUDY_DURATION) for v in VEHICLES}
    res = run_study(drives, vehicles, {"linear": lin, "nonlinear": nl}, skip=0.5, k=5.0,
                    coupled_substeps=1, align="position")
    metrics = metrics_json(res)
    metrics.pop("timings")
    metrics.pop("six_channels", None)      # issue 13: a summary of the metrics compared here
    out["study"] = {
        "metrics": metrics,
        "profiles": {s: _summary(res.profiles[s], STUDY_STRIDE) for s in res.surrogates},
        "lift_off": {s: np.asarray(res.lift_off[s]).sum(axis=1).tolist() for s in res.surrogates},
        "measured": {v: _summary(res.measured[v]) for v in res.measured},
        "simulated": {s: {v: _summary(res.simulated[s][v], STUDY_STRIDE)
                          for v in res.simulated[s]} for s in res.surrogates}}
    return json.loads(json.dumps(out, allow_nan=False))


def _scale(summary: dict) -> np.ndarray:
    """Per-channel scale of a recorded array: its largest magnitude (1 where all zero)."""
    m = np.asarray(summary["maxabs"], dtype=float)
    return np.where(m > 0, m, 1.0)


def compare(got, want, path="", scale=None, errors=None) -> list:
    """Differences beyond RTOL, one line each (path, got, want)."""
    errors = [] if errors is None else errors
    if isinstance(want, dict):
        if set(got) != set(want):
            errors.append(f"{path}: keys {sorted(set(got) ^ set(want))} differ")
            return errors
        if "maxabs" in want and "sumsq" in want:
            sc = _scale(want)
            if got["shape"] != want["shape"]:
                errors.append(f"{path}: shape {got['shape']} != {want['shape']}")
                return errors
            for k in ("samples", "sum", "maxabs"):
                if k not in want:
                    continue
                g, w = np.asarray(got[k], float), np.asarray(want[k], float)
                # a sum over n samples carries n times the channel's rounding
                s = sc * (want["shape"][-2] if k == "sum" else 1)
                bad = np.abs(g - w) > RTOL * s
                if bad.any():
                    idx = tuple(int(i) for i in np.argwhere(bad)[0])
                    errors.append(f"{path}.{k}{list(idx)}: {g[idx]!r} != {w[idx]!r} "
                                  f"(scale {np.broadcast_to(s, g.shape)[idx]:.3g})")
            g, w = np.asarray(got["sumsq"], float), np.asarray(want["sumsq"], float)
            bad = np.abs(g - w) > RTOL * np.where(w > 0, w, 1.0)
            if bad.any():
                i = int(np.argwhere(bad)[0][0])
                errors.append(f"{path}.sumsq[{i}]: {g[i]!r} != {w[i]!r}")
            return errors
        for k in want:
            compare(got[k], want[k], f"{path}.{k}", scale, errors)
    elif isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            errors.append(f"{path}: length {len(got) if isinstance(got, list) else got!r} != "
                          f"{len(want)}")
            return errors
        for i, (g, w) in enumerate(zip(got, want)):
            compare(g, w, f"{path}[{i}]", scale, errors)
    elif isinstance(want, bool) or want is None or isinstance(want, str):
        if got != want:
            errors.append(f"{path}: {got!r} != {want!r}")
    elif isinstance(want, (int, float)):
        if not isinstance(got, (int, float)) or isinstance(got, bool):
            errors.append(f"{path}: {got!r} != {want!r}")
        elif not math.isclose(got, want, rel_tol=RTOL, abs_tol=RTOL * 1e-12) and got != want:
            errors.append(f"{path}: {got!r} != {want!r} (relative "
                          f"{abs(got - want) / max(abs(want), 1e-300):.2e})")
    else:
        errors.append(f"{path}: unexpected recorded value {want!r}")
    return errors


def test_compare_catches_a_change():
    """The comparison itself: a 1e-11 relative change of a kept sample, a 1e-9 change of a sample
    between the kept ones (seen by the sums), of one metric and of one record value are each
    reported; the identical copy passes."""
    a = np.linspace(-1.0, 2.0, 40).reshape(1, 20, 2)
    want = json.loads(json.dumps({"x": _summary(a, 5), "m": {"rms": 0.25, "n": 3, "s": "ref"}}))
    assert compare(json.loads(json.dumps(want)), want) == []
    b = a.copy()
    b[0, 10, 1] *= 1 + 1e-11
    c = a.copy()
    c[0, 11, 1] *= 1 + 1e-9
    got = json.loads(json.dumps({"x": _summary(b, 5), "m": {"rms": 0.25 * (1 + 1e-11), "n": 3,
                                                           "s": "var1"}}))
    errs = compare(got, want)
    assert any(e.startswith(".x.samples") for e in errs)
    assert any(e.startswith(".m.rms") for e in errs)
    assert any(e.startswith(".m.s") for e in errs)
    errs = compare(json.loads(json.dumps({"x": _summary(c, 5), "m": want["m"]})), want)
    assert errs and all(e.startswith(".x.sum") for e in errs)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory, ref_inverted_truth, ref_bag):
    assert ref_bag == _bag("ref")
    return collect(tmp_path_factory.mktemp("golden"), ref_inverted_truth)


@pytest.fixture(scope="module")
def golden():
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("part", ["invert", "simulate", "study"])
def test_outputs_match_the_recorded_ones(outputs, golden, part):
    errs = compare(outputs[part], golden[part], part)
    assert not errs, f"{len(errs)} differences beyond {RTOL:g}:\n" + "\n".join(errs[:20])


def test_golden_covers_what_it_claims(golden):
    """The recording holds the outputs named in the module docstring (a truncated or
    hand-edited golden.json would otherwise compare nothing)."""
    assert golden["invert"]["profile"]["shape"] == [4, 10001, 6]
    assert len(golden["invert"]["meta"]["x0"]) > 20
    assert set(golden["simulate"]) == {"var1", "ref"}
    st = golden["study"]
    assert set(st["simulated"]) == {"linear", "nonlinear"}
    assert set(st["simulated"]["nonlinear"]) == {"ref", "var1", "var2", "var3"}
    assert st["profiles"]["linear"]["shape"] == [4, 3001, 6]
    assert "timings" not in st["metrics"] and st["metrics"]["metrics"]["nonlinear"]["var3"]


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit(f"usage: {sys.argv[0]} --record   (rewrites {GOLDEN})")
    import tempfile
    sys.path.insert(0, str(REPO))
    with tempfile.TemporaryDirectory() as d:
        data = collect(Path(d))
    GOLDEN.write_text(json.dumps(data, separators=(",", ":")))
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1e3:.0f} kB)")
