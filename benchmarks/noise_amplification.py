#!/usr/bin/env python3
"""Noise amplification of the method of control constraints (paper eq. 20).

Eq. 20: for index nu, ||u - u^|| <= c (max|D| + ... + max|D^(nu-1)|), so white noise of
RMS sigma on y_ref, whose j-th derivative grows like sigma / h^j for sample spacing h,
reaches u amplified by ~ h^-(nu-1). Problems: the chain of eq. 34 with unit masses,
k = d = 1, force input on body 1, acceleration output of body N = 1, 2, 3 (index
N by Theorem 1). y_ref is the output of a forward simulation (DOP853, rtol 1e-11) for
u(t) = sin(2 pi 0.5 t); the noise-free inversion is subtracted so that only the noise
response remains. Solved by ``solve_control_constraint`` (quintic spline of y_ref,
RADAU5-class solver, max step = h). The noise is zero on the first 30 samples so that
x0 stays consistent. Prints ratio = RMS(u_noisy - u_clean) / sigma, and the slope of
log(ratio) over log(rate) (expected ~ nu - 1).

Usage: ``.venv/bin/python benchmarks/noise_amplification.py [--seconds 3] [--rates 50 100 200 400]``
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from roadcalc_ros.core.numerics.analysis import constraint_index, spring_damper_chain  # noqa: E402
from roadcalc_ros.core.numerics.inversion import solve_control_constraint  # noqa: E402


def u_true(t):
    return np.sin(2 * np.pi * 0.5 * t)


def case(n_bodies, rate, seconds, sigmas, seed):
    A, B, C, D = spring_damper_chain(n_bodies, np.ones(n_bodies - 1), np.ones(n_bodies - 1))
    t = np.arange(int(round(seconds * rate)) + 1) / rate
    sol = solve_ivp(lambda tt, x: A @ x + B[:, 0] * u_true(tt), (0, seconds), np.zeros(A.shape[0]),
                    method="DOP853", t_eval=t, rtol=1e-11, atol=1e-13)
    y = (C @ sol.y + D @ u_true(t)[None]).T  # (n, 1)
    jac = dict(dfdx=lambda *_: A, dfdu=lambda *_: B, dhdx=lambda *_: C, dhdu=lambda *_: D)
    f = lambda tt, x, u: A @ x + B @ u
    h = lambda tt, x, u: C @ x + D @ u
    kw = dict(rtol=1e-6, atol=1e-9, **jac)
    clean = solve_control_constraint(f, h, t, y, np.zeros(A.shape[0]), **kw)
    rng = np.random.default_rng(seed)
    ratios = []
    for s in sigmas:
        noise = s * rng.standard_normal(y.shape)
        noise[:30] = 0.0
        noisy = solve_control_constraint(f, h, t, y + noise, np.zeros(A.shape[0]), **kw)
        ok = clean.success and noisy.success
        d = (noisy.u - clean.u)[30:]
        ratios.append(np.sqrt(np.mean(d ** 2)) / s if ok else np.nan)
    err_clean = np.abs(clean.u[:, 0] - u_true(t))[5:].max()
    return constraint_index(A, B, C, D), ratios, err_clean


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0, 100.0, 200.0, 400.0])
    ap.add_argument("--sigmas", type=float, nargs="+", default=[1e-4, 1e-3])
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print("chain of eq. 34 (unit masses, k = d = 1), acceleration output of body N; "
          "ratio = RMS(du) / RMS(noise on y_ref)")
    head = " ".join(f"sigma={s:g}".rjust(13) for s in args.sigmas)
    print(f"{'N':>2} {'index':>5} {'rate Hz':>8} {head}  {'clean max|u-u_true|':>20}")
    for n in (1, 2, 3):
        table = []
        for rate in args.rates:
            idx, ratios, err = case(n, rate, args.seconds, args.sigmas, args.seed)
            table.append(ratios)
            cells = " ".join(f"{r:13.4g}" for r in ratios)
            print(f"{n:>2} {idx:>5} {rate:>8g} {cells}  {err:20.2e}")
        r = np.array(table)
        slope = np.polyfit(np.log(args.rates), np.log(r[:, -1]), 1)[0]
        print(f"   slope d log(ratio) / d log(rate) = {slope:.2f}  (eq. 20: ~ index - 1 = {idx - 1})")
    surrogate_rows(args.seconds, args.seed)
    print(f"total {time.perf_counter() - t0:.1f} s")


def surrogate_rows(seconds, seed, rates=(250.0, 500.0, 1000.0, 2000.0), sigma=1.0):
    """Tire surrogate (index 2, config/surrogate.yaml, wheel fl), fixed-step fast path:
    1 N white noise on all six wrench channels; RMS road error per DoF."""
    import yaml

    from roadcalc_ros.core.models.surrogates.diagonal import SurrogateParams, invert_surrogate

    p = SurrogateParams.from_dict(yaml.safe_load((REPO / "config" / "surrogate.yaml").read_text()), "fl")
    print(f"tire surrogate eqs. 45-47 (index 2), fast path, noise {sigma:g} N|N m on v_REF; "
          "RMS du per DoF [m|rad per N|N m]")
    print(f"{'rate Hz':>8} " + " ".join(f"{d:>10}" for d in ("x", "y", "z", "rx", "ry", "rz")))
    rng = np.random.default_rng(seed)
    table = []
    for rate in rates:
        n = int(round(seconds * rate)) + 1
        t = np.arange(n) / rate
        z = np.zeros((n, 6))
        w = np.tile([0, 0, 3500.0, 0, 0, 0], (n, 1))
        noise = sigma * rng.standard_normal((n, 6))
        du = invert_surrogate(p, t, z, z, z, w + noise).u - invert_surrogate(p, t, z, z, z, w).u
        r = np.sqrt(np.mean(du[n // 10:] ** 2, axis=0)) / sigma
        table.append(r)
        print(f"{rate:>8g} " + " ".join(f"{v:10.3e}" for v in r))
    slope = np.polyfit(np.log(rates), np.log(np.array(table)), 1)[0]
    print("   slope per DoF: " + " ".join(f"{v:.2f}" for v in slope) + "  (eq. 20: ~ index - 1 = 1)")


if __name__ == "__main__":
    main()
