"""Invariance score (issue 13): how far a variant may stray from the reference before the
virtual road's prediction error exceeds the baseline's -- estimated from the profiles and the
surrogate, and measured against a sweep of variants.

Sweep. One vehicle parameter is moved away from the reference in steps (spring rate x0.3..x3,
chassis mass +150..+800 kg, unsprung mass x0.5..x2, ...; :data:`SWEEPS`), each step a variant
overlay of ``config/vehicles/ref.yaml``. Per step and surrogate the study is run as
:func:`roadcalc_ros.core.study.invariance.run_study` does (system AB of the variant driven by the reference's
profiles against the variant's virtual measurement, and the baseline).

Estimate ("the study in miniature on the tire rig", :func:`rig_estimate`). For a variant it uses
what the method has *without* the variant's measurement: its system AB run (the reference's
profiles and the surrogate, the variant's model) gives its spindle motion ``x_AB`` and the
predicted load ``V_AB``. The detailed tire on a rig that imposes ``x_AB`` over the reference's
road gives the load the variant would see at that motion, ``V_tire(x_AB)``. Then, per channel,

    e_VR ~ rms(V_AB - V_tire(x_AB)) / rms(V_tire(x_AB))
    e_BL ~ rms(V_ref - V_tire(x_AB)) / rms(V_tire(x_AB))

(``V_ref`` the reference's measured loads). The rig passes the road where the reference's
wheel was at each time (the profiles belong to those positions; the variant's own drift along
the road is what the study's position alignment removes: without this the rig's Fx error is
0.3-0.6 instead of ~0.01), records through the measurement chain (anti-alias FIR) and envelopes
the road along the measurement's tracks (with the reference's true motion the rig reproduces
its measurement to <= 7e-3 on every channel). It leaves out the feedback of the load error on
the motion (second order). Measured on var1-var7 with the contact surrogate (3 s): Fx, Fz, My
estimated at the measured magnitude (e.g. var1 Fz 0.001 vs 0.002, baseline 0.062 vs 0.062);
Fy, Mx, Mz too pessimistic (~0.14 against ~0.01 measured; a lateral-kinematics floor of the
rig not found yet), the winner called right on 42/42 channel-variants. The score of a sweep (:func:`crossing`): per
side, how far the parameter may move before ``e_VR`` exceeds ``e_BL``, for the estimate and for
the measurement; :func:`plot_sweep` draws both.

Core: numpy only (matplotlib inside :func:`plot_sweep`).
"""
from __future__ import annotations

import copy
import math

import numpy as np

from roadcalc_ros.core.metrics import rms_error
from roadcalc_ros.core.models.tire import DetailedTire

__all__ = ["SWEEPS", "sweep_vehicle", "rig_loads", "rig_estimate", "crossing", "plot_sweep"]

CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

#: sweeps: name -> (label, unit, reference value, values, overlay function)
SWEEPS = {
    "spring": ("spring rate factor", "-", 1.0, (0.3, 0.6, 1.5, 3.0)),
    "mass": ("added chassis mass", "kg", 0.0, (150.0, 400.0, 800.0)),
    "unsprung": ("unsprung mass factor", "-", 1.0, (0.5, 1.5, 2.0)),
}


def sweep_vehicle(ref: dict, sweep: str, value: float) -> dict:
    """The reference vehicle's parameters with one sweep parameter set to ``value``."""
    v = copy.deepcopy(ref)
    v["name"] = f"{sweep}={value:g}"
    if sweep == "spring":
        for ax in ("front", "rear"):
            v["axles"][ax]["spring_rate"] = ref["axles"][ax]["spring_rate"] * value
    elif sweep == "mass":
        v["chassis"]["mass"] = ref["chassis"]["mass"] + value
    elif sweep == "unsprung":
        for ax in ("front", "rear"):
            v["axles"][ax]["unsprung_mass"] = ref["axles"][ax]["unsprung_mass"] * value
            v["axles"][ax]["carrier_inertia"] = [c * value for c in ref["axles"][ax]["carrier_inertia"]]
    else:
        raise ValueError(f"sweep: unknown {sweep!r} (expected {', '.join(SWEEPS)})")
    return v


def rig_loads(tire_params, road, t, pos, vel, acc=None, *, y=None, substeps=4, fir=None):
    """Loads (4, n, 6) of the detailed tire on a rig that imposes the spindle motion
    ``pos, vel`` (4, n, 6) over ``road``; slip states by RK4 with ``substeps`` steps per sample,
    the motion between samples the cubic Hermite interpolant of (pos, vel) (and of (vel, acc)
    for the velocity when ``acc`` is given, else linear), starting in the steady state of the
    first sample. The road is enveloped along the tracks ``y`` (4,) (default: the first
    sample's; a virtual measurement uses the vehicle's static track). ``fir``: the loads are
    recorded at every RK4 step and go through that symmetric (zero-phase) FIR at the step rate,
    decimated to the samples -- the measurement chain of
    :func:`roadcalc_ros.core.virtual.measure.virtual_measurement` with its
    ``antialias_filter(corner, rate * substeps)``; the record is extended by its end values."""
    tire = DetailedTire(tire_params)
    n = t.size
    h = float((t[-1] - t[0]) / (n - 1))
    x = pos[:, :, 0]
    y = pos[:, 0, 1] if y is None else np.asarray(y, dtype=float)
    cache = tire.envelope_cache(road, y, float(x.min()) - 1.0, float(x.max()) + 1.0)
    st = tire.initial_state(4)
    for _ in range(3):                  # steady slip of the first sample
        d = tire.evaluate(t[0], pos[:, 0], vel[:, 0], cache, st).state_dot
        vx = np.abs(vel[:, 0, 0])
        st = st + d * np.array([tire.p.sigma_kappa, tire.p.sigma_alpha]) / vx[:, None]
    S = int(substeps)
    hs = h / S
    rec = np.empty(((n - 1) * S + 1, 4, 6))

    def at(k, th):
        if th == 0.0:
            return pos[:, k], vel[:, k]
        h00, h10 = 2 * th ** 3 - 3 * th ** 2 + 1, th ** 3 - 2 * th ** 2 + th
        h01, h11 = -2 * th ** 3 + 3 * th ** 2, th ** 3 - th ** 2
        p = h00 * pos[:, k] + h10 * h * vel[:, k] + h01 * pos[:, k + 1] + h11 * h * vel[:, k + 1]
        if acc is None:
            v = vel[:, k] + th * (vel[:, k + 1] - vel[:, k])
        else:
            v = h00 * vel[:, k] + h10 * h * acc[:, k] + h01 * vel[:, k + 1] + h11 * h * acc[:, k + 1]
        return p, v

    def ev(pv, s_):
        return tire.evaluate(0.0, pv[0], pv[1], cache, s_, check=False)

    for k in range(n - 1):
        for i in range(S):
            a0, am = at(k, i / S), at(k, (i + 0.5) / S)
            a1 = at(k, (i + 1.0) / S) if i < S - 1 else (pos[:, k + 1], vel[:, k + 1])
            o = ev(a0, st)
            rec[k * S + i] = o.wrench
            k1 = o.state_dot
            k2 = ev(am, st + 0.5 * hs * k1).state_dot
            k3 = ev(am, st + 0.5 * hs * k2).state_dot
            k4 = ev(a1, st + hs * k3).state_dot
            st = st + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    rec[-1] = ev((pos[:, -1], vel[:, -1]), st).wrench
    if fir is None:
        W = rec[::S]
    else:
        fir = np.asarray(fir, dtype=float)
        M = (len(fir) - 1) // 2
        ext = np.concatenate([np.repeat(rec[:1], M, axis=0), rec, np.repeat(rec[-1:], M, axis=0)])
        W = np.zeros((n,) + rec.shape[1:])
        for m, hm in enumerate(fir):                  # y[i] = sum_m h[m] ext[S i + m]
            W += hm * ext[m:m + (n - 1) * S + 1:S]
    return np.ascontiguousarray(W.transpose(1, 0, 2))


def rig_estimate(tire_params, road, t, ref_wrench, ab_pos, ab_vel, ab_wrench, i0=0, i1=None,
                 ab_acc=None, y=None, fir=None, road_x=None, match_means=False):
    """``{channel: (e_VR, e_BL)}`` of one variant, wheel mean (module docstring), over samples
    i0..i1 (the variant's system AB run: ``ab_pos, ab_vel, ab_wrench`` (4, n, 6))."""
    sl = slice(i0, i1)
    if road_x is not None:
        # the profiles belong to the reference's road positions at each time (the study
        # compares there): the rig's wheel passes the road where the reference's did
        ab_pos = np.array(ab_pos, copy=True)
        ab_pos[:, :, 0] = road_x
    Wt = rig_loads(tire_params, road, t, ab_pos, ab_vel, ab_acc, y=y, fir=fir)
    if match_means:
        # the AB motion's absolute height over the road and its spin carry start offsets that
        # the surrogate (zero rest-length springs, its own rolling radius) does not feel but the
        # tire does: one correction of the mean wheel height and spin rate per wheel so that the
        # rig's mean Fz and Fx are the AB run's (tangent stiffness, slip stiffness at V)
        tire = DetailedTire(tire_params)
        p = ab_pos.copy()
        v = ab_vel.copy()
        fz = np.mean(ab_wrench[:, sl, 2], axis=1)
        rho = tire.static_deflection(np.maximum(fz, 1.0))
        kt = tire.p.cz1 + 2 * tire.p.cz2 * rho
        p[:, :, 2] += ((np.mean(Wt[:, sl, 2], axis=1) - fz) / kt)[:, None]
        V = np.mean(np.abs(ab_vel[:, sl, 0]), axis=1)
        re = tire.effective_rolling_radius(rho)
        ck = tire.p.pkx1 * fz                              # slip stiffness ~ pkx1 Fz [N]
        dfx = np.mean(Wt[:, sl, 0], axis=1) - np.mean(ab_wrench[:, sl, 0], axis=1)
        v[:, :, 4] -= (dfx / ck * V / re)[:, None]        # Fx = Ck (omega re - V) / V
        Wt = rig_loads(tire_params, road, t, p, v, ab_acc, y=y, fir=fir)
    out = {}
    for c, ch in enumerate(CHANNELS):
        evr = np.mean([rms_error(Wt[j, sl, c], ab_wrench[j, sl, c]) for j in range(4)])
        ebl = np.mean([rms_error(Wt[j, sl, c], ref_wrench[j, sl, c]) for j in range(4)])
        out[ch] = (float(evr), float(ebl))
    return out


def crossing(values, e_vr, e_bl, ref_value):
    """How far the parameter may move from ``ref_value`` on each side with the virtual road
    still better than the baseline (``e_VR < e_BL``): walking away from the reference over the
    sweep steps, the point where ``e_VR - e_BL`` changes sign, linearly interpolated between the
    two steps around it. Returns ``(low, high)``: per side that point, ``None`` when the
    virtual road loses already at the first step (no tolerance within the sweep's resolution),
    or the last step when it never loses (the score is at least that). The reference value
    itself is skipped (there the baseline is the measurement)."""
    vals = np.asarray(values, dtype=float)
    d = np.asarray(e_vr, dtype=float) - np.asarray(e_bl, dtype=float)
    res = []
    for side in (vals < ref_value, vals > ref_value):
        idx = np.flatnonzero(side)
        if idx.size == 0:
            res.append(None)
            continue
        order = idx[np.argsort(np.abs(vals[idx] - ref_value))]
        if d[order[0]] >= 0:
            res.append(None)
            continue
        hit = None
        for i_prev, i in zip(order[:-1], order[1:]):
            if d[i] >= 0:
                f = d[i_prev] / (d[i_prev] - d[i])
                hit = vals[i_prev] + f * (vals[i] - vals[i_prev])
                break
        res.append(float(vals[order[-1]]) if hit is None else float(hit))
    return tuple(res)


def plot_sweep(path, sweep, values, measured, estimated, *, surrogates=None):
    """One PNG: per channel, e_VR (per surrogate) and e_BL over the sweep parameter, measured
    (solid) and estimated from the rig (dashed).

    ``measured[label][ch] = (e_vr list, e_bl list)``, ``estimated`` alike."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    label, unit, ref_value, _ = SWEEPS[sweep]
    surrogates = list(surrogates or measured)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    colors = {"diagonal": "tab:red", "linear": "tab:red", "nonlinear": "tab:blue",
              "contact": "tab:green"}
    for ax, ch in zip(axes.ravel(), CHANNELS):
        first = surrogates[0]
        ax.plot(values, measured[first][ch][1], "k-o", ms=3, label="baseline (measured)")
        if estimated and first in estimated:
            ax.plot(values, estimated[first][ch][1], "k--", lw=1, label="baseline (rig estimate)")
        for s in surrogates:
            c = colors.get(s, None)
            ax.plot(values, measured[s][ch][0], "-o", ms=3, color=c, label=f"{s} (measured)")
            if estimated and s in estimated:
                ax.plot(values, estimated[s][ch][0], "--", lw=1, color=c,
                        label=f"{s} (rig estimate)")
        ax.axvline(ref_value, color="0.6", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(ch)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(f"{label} [{unit}]")
    axes[0, 0].set_ylabel("RMS error / RMS")
    axes[1, 0].set_ylabel("RMS error / RMS")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Invariance over the {label} sweep: virtual road vs baseline")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
