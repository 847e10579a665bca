#!/usr/bin/env python3
"""Work-precision benchmark of roadcalc_ros.core.numerics.dae (RADAU5-class Radau IIA).

1. Test Set for IVP Solvers (Mazzia & Magherini, Bari, release 2.4):
   transistor amplifier (index 1, n = 8), Fekete (index 2, n = 160),
   car axis (index 3, n = 10); rtol = atol = 1e-4 ... 1e-10: mescd, steps,
   nfev, njev, nlu, wall time.
2. Peers in the same run:
   * SUNDIALS IDA (scikit-sundae ``sksundae.ida.IDA``, BDF) on the transistor
     amplifier (index 1, residual form M y' - f(t, y) = 0; tol >= 1e-8);
   * scipy ``solve_ivp(method='Radau')`` on Van der Pol, eps = 1e-6 (Test Set
     "vdpol", stiff ODE, reference at t = 2).
   Ratios: time(ours) / time(peer) and mescd(ours) - mescd(peer).

Note on tolerances: like RADAU5, ``solve_dae`` transforms rtol internally
(rtol' = 0.1 rtol^(2/3)); IDA and scipy use them as given, so the table
compares at equal *user* tolerance and reports the accuracy actually reached.

Usage: ``python benchmarks/bench_dae.py [--quick]`` (prints tables, no files).
"""

import argparse
import importlib.util
import os
import sys
import time
from pathlib import Path

# single-threaded BLAS: reproducible timings on a shared 2-core machine (a
# multi-threaded OpenBLAS thrashes when other processes load the cores)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from roadcalc_ros.core.numerics.dae import solve_dae  # noqa: E402

_spec = importlib.util.spec_from_file_location(
    "testset_problems", ROOT / "test" / "data" / "testset_problems.py")
tp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tp)

# Test Set "vdpol": y0 = (2, 0), eps = 1e-6, t in [0, 2]; reference computed
# with RADAU (quad-like precision), Test Set file vdpol.f, subroutine solut.
VDP_REF = np.array([0.1706167732170483e1, -0.8928097010247975e0])


def vdp(t, y):
    return np.array([y[1], ((1.0 - y[0] ** 2) * y[1] - y[0]) / 1e-6])


def vdp_jac(t, y):
    return np.array([[0.0, 1.0], [(-2.0 * y[0] * y[1] - 1.0) / 1e-6, (1.0 - y[0] ** 2) / 1e-6]])


def timed(fn, repeat=1):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def work_precision(tols):
    print("== Test Set work-precision (solve_dae, rtol = atol = tol) ==")
    hdr = f"{'problem':<11}{'idx':>4}{'tol':>8}{'ok':>4}{'mescd':>7}{'steps':>7}{'rej':>5}" \
          f"{'nfev':>8}{'njev':>6}{'nlu':>6}{'time s':>9}"
    print(hdr)
    for name in ("transistor", "fekete", "caraxis"):
        pr = tp.PROBLEMS[name]()
        for tol in tols:
            with np.errstate(over="ignore"):
                r, dt = timed(lambda: solve_dae(
                    pr["fun"], pr["t_span"], pr["y0"], mass=pr["mass"], index=pr["var_index"],
                    rtol=tol, atol=tol, jac=pr.get("jac")))
            scd = tp.mescd(r.y[:, -1], pr["ref"], tol, tol) if r.success else float("nan")
            print(f"{name:<11}{pr['index']:>4}{tol:>8.0e}{'y' if r.success else 'n':>4}"
                  f"{scd:>7.2f}{r.nsteps:>7}{r.nreject:>5}{r.nfev:>8}{r.njev:>6}{r.nlu:>6}"
                  f"{dt:>9.3f}", flush=True)
    print()


def consistent_yp0(pr):
    """y'(0) for the transistor amplifier: M y' = f and the differentiated
    algebraic combinations N^T (f_y y' + f_t) = 0 (N: left null space of M)."""
    f, M, y0 = pr["fun"], pr["mass"], pr["y0"]
    t0 = pr["t_span"][0]
    n = y0.size
    f0 = f(t0, y0)
    J = np.empty((n, n))
    for j in range(n):
        d = 1e-7 * max(1.0, abs(y0[j]))
        e = np.zeros(n)
        e[j] = d
        J[:, j] = (f(t0, y0 + e) - f(t0, y0 - e)) / (2 * d)
    dt = 1e-9
    ft = (f(t0 + dt, y0) - f(t0 - dt, y0)) / (2 * dt)
    u, s, _ = np.linalg.svd(M)
    N = u[:, s < s[0] * 1e-12]
    A = np.vstack([M, N.T @ J])
    b = np.concatenate([f0, -N.T @ ft])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def radau5_tol(tol):
    """RADAU5's internal tolerance for a user tolerance (see solve_dae)."""
    return 0.1 * tol ** (2.0 / 3.0)


def vs_ida(tols):
    from sksundae.ida import IDA

    print("== vs SUNDIALS IDA (scikit-sundae) on the transistor amplifier, index 1 ==")
    print("   IDA run at the user tol and at RADAU5's internal tol' = 0.1 tol^(2/3)")
    pr = tp.transistor()
    f, M = pr["fun"], pr["mass"]
    yp0 = consistent_yp0(pr)

    def resfn(t, y, yp, res):
        res[:] = M @ yp - f(t, y)

    def ida(tol):
        solver = IDA(resfn, rtol=tol, atol=tol, max_num_steps=200000)
        ri, dt = timed(lambda: solver.solve(np.array(pr["t_span"]), pr["y0"], yp0))
        return (tp.mescd(ri.y[-1], pr["ref"], tol, tol) if ri.success else float("nan")), dt

    print(f"{'tol':>8}{'mescd':>7}{'t ours':>8} |{'ida':>6}{'t ida':>8}{'ratio':>7} |"
          f"{'ida@tol_':>9}{'t':>8}{'ratio':>7}")
    for tol in tols:
        with np.errstate(over="ignore"):
            r, t_o = timed(lambda: solve_dae(f, pr["t_span"], pr["y0"], mass=M,
                                             rtol=tol, atol=tol), repeat=2)
            s_i, t_i = ida(tol)
            s_j, t_j = ida(radau5_tol(tol))
        s_o = tp.mescd(r.y[:, -1], pr["ref"], tol, tol) if r.success else float("nan")
        print(f"{tol:>8.0e}{s_o:>7.2f}{t_o:>8.3f} |{s_i:>6.2f}{t_i:>8.3f}{t_o / t_i:>7.2f} |"
              f"{s_j:>9.2f}{t_j:>8.3f}{t_o / t_j:>7.2f}", flush=True)
    print("   (mescd of IDA@tol_ is measured against the user tol's atol/rtol = 1)")
    print()


def vs_scipy_radau(tols):
    from scipy.integrate import solve_ivp

    print("== vs scipy solve_ivp(method='Radau') on Van der Pol eps = 1e-6 (ODE) ==")
    print("   scipy run at the user tol and at RADAU5's internal tol' = 0.1 tol^(2/3)")
    y0 = np.array([2.0, 0.0])

    def sp(tol):
        rs, dt = timed(lambda: solve_ivp(vdp, (0.0, 2.0), y0, method="Radau", rtol=tol,
                                         atol=tol, jac=vdp_jac), repeat=3)
        return tp.mescd(rs.y[:, -1], VDP_REF, 1.0, 1.0), dt, rs.t.size - 1

    print(f"{'tol':>8}{'mescd':>7}{'t ours':>8}{'steps':>6} |{'scipy':>6}{'t':>8}{'ratio':>7}"
          f"{'steps':>6} |{'sp@tol_':>8}{'t':>8}{'ratio':>7}{'steps':>6}")
    for tol in tols:
        r, t_o = timed(lambda: solve_dae(vdp, (0.0, 2.0), y0, mass=[1.0, 1.0], rtol=tol,
                                         atol=tol, jac=vdp_jac), repeat=3)
        s_o = tp.mescd(r.y[:, -1], VDP_REF, tol, tol)
        s_s, t_s, n_s = sp(tol)
        s_t, t_t, n_t = sp(radau5_tol(tol))
        print(f"{tol:>8.0e}{s_o:>7.2f}{t_o:>8.3f}{r.nsteps:>6} |{s_s:>6.2f}{t_s:>8.3f}"
              f"{t_o / t_s:>7.2f}{n_s:>6} |{s_t:>8.2f}{t_t:>8.3f}{t_o / t_t:>7.2f}{n_t:>6}",
              flush=True)
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tolerances 1e-4, 1e-6, 1e-8 only")
    args = ap.parse_args()
    tols = [1e-4, 1e-6, 1e-8] if args.quick else [10.0 ** -k for k in range(4, 11)]
    work_precision(tols)
    # IDA needs > 10 s below 1e-8 on the transistor (274k residuals at 1e-8)
    vs_ida([t for t in tols if t >= 1e-8])
    vs_scipy_radau(tols)


if __name__ == "__main__":
    main()
