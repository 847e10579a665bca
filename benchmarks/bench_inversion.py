#!/usr/bin/env python3
"""Speed of the tire-surrogate inversion (paper eqs. 45-47), batch and streaming.

A synthetic drive of 4 wheels x ``--seconds`` s at ``--rate`` Hz (spindle motion with
spin, measured wrench from a forward simulation of a known road) is inverted with
``invert_surrogate`` (batch; best of ``--repeat`` runs, first call with an empty cache
of the precomputed per-sample maps reported separately) and with ``SurrogateInverter``
fed in windows of 10, 50 and 200 samples (total time and mean time per window).
Also prints the road error against the known road and the wrench reproduced by the
forward simulation. Target: 4 wheels x 10 s at 1 kHz well under 0.1 s.

Usage: ``.venv/bin/python benchmarks/bench_inversion.py [--seconds 10] [--rate 1000] [--repeat 5]``
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from roadcalc_ros.core.models.surrogates import diagonal as sg  # noqa: E402
from roadcalc_ros.core.models.surrogates.diagonal import (  # noqa: E402
    SurrogateInverter, SurrogateParams, invert_surrogate, simulate_surrogate)

WHEELS = ("fl", "fr", "rl", "rr")


def drive(seconds, rate, params, seed=0):
    """Spindle motion and a 'measured' wrench per wheel from a known smooth road."""
    n = int(round(seconds * rate)) + 1
    t = np.arange(n) / rate
    rng = np.random.default_rng(seed)
    out = {}
    for w in WHEELS:
        f = rng.uniform(0.5, 8.0, (3, 6))
        ph = rng.uniform(0, 2 * np.pi, (3, 6))
        amp = np.array([0.01, 0.005, 0.02, 0.01, 0.01, 0.01])
        spin = np.array([0, 0, 0, 0, 30.0, 0])
        om = 2 * np.pi * f
        tt = t[:, None, None]
        q = (amp * np.sin(om * tt + ph)).sum(1) + spin * t[:, None] + [0, 0, 0.3, 0, 0, 0]
        v = (amp * om * np.cos(om * tt + ph)).sum(1) + spin
        a = -(amp * om ** 2 * np.sin(om * tt + ph)).sum(1)
        u = q + 0.3 * amp * np.sin(2 * np.pi * 3.3 * t[:, None]) + [0, 0, 0.014, 0, 0, 0]
        wrench = simulate_surrogate(params, t, q, v, a, u).wrench
        out[w] = (t, q, v, a, wrench, u)
    return out


def general_path(d, p, seconds, rate):
    """One wheel through solve_control_constraint (solve_dae), for comparison."""
    from roadcalc_ros.core.numerics.inversion import solve_control_constraint

    t, q, v, a, wr, _ = d
    n = int(round(seconds * rate)) + 1
    t, q, v, a, wr = t[:n], q[:n], v[:n], a[:n], wr[:n]
    fast = invert_surrogate(p, t, q, v, a, wr)
    from scipy.interpolate import make_interp_spline
    sq, sv, sa = (make_interp_spline(t, x, k=5) for x in (q, v, a))
    A, B, C, D = p.state_space()
    f = lambda tt, x, u: A @ x + B @ u + np.concatenate([np.zeros(6), (p.k_body * sq(tt) + p.d_body * sv(tt)) / p.mass])
    h = lambda tt, x, u: C @ x - p.k_body * sq(tt) - p.d_body * sv(tt) + p.hub_mass * sa(tt)
    jac = dict(dfdx=lambda *_: A, dfdu=lambda *_: B, dhdx=lambda *_: C, dhdu=lambda *_: D)
    t0 = time.perf_counter()
    r = solve_control_constraint(f, h, t, wr, np.concatenate([fast.q_b[0], fast.v_b[0]]), rtol=1e-8, atol=1e-10, **jac)
    dt = time.perf_counter() - t0
    dev = float(np.abs(r.u - fast.u)[5:].max())
    print(f"general solve_control_constraint (solve_dae, rtol 1e-8), 1 wheel x {seconds:g} s: {dt * 1e3:8.1f} ms, "
          f"{r.dae.nsteps} steps, index {r.index}; max |u_general - u_fast| (from sample 5) = {dev:.1e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    import yaml
    cfg = yaml.safe_load((REPO / "config" / "surrogate.yaml").read_text())
    params = {w: SurrogateParams.from_dict(cfg, w) for w in WHEELS}
    data = drive(args.seconds, args.rate, params["fl"])
    n = next(iter(data.values()))[0].size
    print(f"drive: 4 wheels x {n} samples ({args.seconds:g} s at {args.rate:g} Hz), "
          f"substeps {sg.DEFAULT_SUBSTEPS}, stencil {sg.DEFAULT_STENCIL}")

    sg._sample_map.cache_clear()
    t0 = time.perf_counter()
    for w in WHEELS:
        t, q, v, a, wr, _ = data[w]
        invert_surrogate(params[w], t, q, v, a, wr)
    cold = time.perf_counter() - t0
    best = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = {}
        for w in WHEELS:
            t, q, v, a, wr, _ = data[w]
            res[w] = invert_surrogate(params[w], t, q, v, a, wr)
        best = min(best, time.perf_counter() - t0)
    print(f"batch  invert_surrogate, 4 wheels: {best * 1e3:8.1f} ms (best of {args.repeat}); "
          f"first call incl. precomputation {cold * 1e3:.1f} ms; real-time factor {args.seconds / best:,.0f}")

    for win in (10, 50, 200):
        t0 = time.perf_counter()
        n_win = 0
        maxdev = 0.0
        for w in WHEELS:
            t, q, v, a, wr, _ = data[w]
            inv = SurrogateInverter(params[w], t[1] - t[0])
            got = []
            for i in range(0, n, win):
                got.append(inv.push(q[i:i + win], v[i:i + win], a[i:i + win], wr[i:i + win])[1])
                n_win += 1
            got.append(inv.finish()[1])
            u = np.concatenate(got)
            maxdev = max(maxdev, float(np.abs(u - res[w].u).max() / np.abs(res[w].u).max()))
        dt = time.perf_counter() - t0
        print(f"stream window {win:4d}, 4 wheels: {dt * 1e3:8.1f} ms total, "
              f"{dt / n_win * 1e6:7.1f} us per window; max |stream - batch| / max|u| = {maxdev:.1e}")

    general_path(data["fl"], params["fl"], min(1.0, args.seconds), args.rate)

    late = slice(int(0.05 * args.rate), None)
    err = max(float(np.abs(res[w].u - data[w][5])[late].max()) for w in WHEELS)
    rr = []
    for w in WHEELS:
        t, q, v, a, wr, _ = data[w]
        sim = simulate_surrogate(params[w], t, q, v, a, res[w].u, x0=(res[w].q_b[0], res[w].v_b[0]))
        rr.append(float((np.sqrt(np.mean((sim.wrench - wr) ** 2, 0)) / np.sqrt(np.mean(wr ** 2, 0))).max()))
    print(f"accuracy: max |u - u_true| after 50 ms = {err:.2e} m|rad (road forward-simulated with the "
          f"same discretisation); wrench reproduced by simulate_surrogate: max rel. RMS {max(rr):.1e}")


if __name__ == "__main__":
    main()
