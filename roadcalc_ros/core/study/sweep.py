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
predicted load ``V_AB``; the reference's AB run ``x_AB,ref`` and step 1's motion of the
reference ``x_1``. The detailed tire on a rig gives the load *change* the variant's change of
motion ``d = x_AB - x_AB,ref`` causes on the reference's motion, and with it the variant's load

    V_var ~ V_ref + V_tire(x_1 + d) - V_tire(x_1)

(``V_ref`` the reference's measured loads), then per channel

    e_VR ~ rms(V_AB - V_var) / rms(V_var),    e_BL ~ rms(V_ref - V_var) / rms(V_var).

The rig passes the road where the reference's wheel was at each time (the profiles belong to
those positions; the variant's own drift along the road is what the study's position alignment
removes), records through the measurement chain (anti-alias FIR) and envelopes the road along
the measurement's tracks (with the reference's true motion the rig reproduces its measurement to
<= 7e-3 on every channel). Only differences of rig runs enter: imposing the AB motion itself
(the first form) made the lateral estimate ~10x pessimistic (Fy, Mx, Mz ~0.14 against ~0.01
measured): the unguided AB run wanders from the true motion in heading by up to 1e-4 rad, which
the tire feels as a slip angle and the surrogate, inverted along that motion, does not
(:func:`rig_estimate`). It leaves out the feedback of the load error on the motion (second
order). The score of a sweep (:func:`crossing`): per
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

__all__ = ["SWEEPS", "sweep_vehicle", "sweep_variants", "rig_loads", "rig_estimate",
           "evaluate_sweeps", "sweep_markdown", "crossing", "plot_sweep"]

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
                 ab_acc=None, y=None, fir=None, base=None, ab_ref=None, base_loads=None):
    """``{channel: (e_VR, e_BL)}`` of one variant, wheel mean (module docstring), over samples
    i0..i1 (the variant's system AB run: ``ab_pos, ab_vel, ab_wrench`` (4, n, 6)).

    Without ``base``: the rig imposes the AB run's motion (x: as given) and its loads stand for
    the variant's, ``e = rms(V_AB - V_rig) / rms(V_rig)`` (the first form; see below).

    With ``base = (pos, vel)``, the reference's motion as the method knows it (step 1's), and
    ``ab_ref = (pos, vel)``, the reference's own system AB run: the rig estimates the *change*
    of the load, ``V_var ~ V_ref + V_rig(base + d) - V_rig(base)`` with the variant's change of
    motion ``d = ab - ab_ref`` (along the road, x, the reference's positions: the study
    compares there), so that whatever the rig gets wrong about the absolute motion cancels.
    Measured why (3 s, contact surrogate): the unguided AB run and step 1 each wander from the
    true motion in heading by up to 1e-4 rad, a slip angle the tire turns into Fy ~ 6 N against
    an Fy RMS of 25-43 N, which the surrogate does not feel (its profiles were inverted along
    that motion); imposing the absolute motion gave the reference itself Fy, Mx, Mz errors of
    0.25-0.29 on the rig (the lateral estimate ~10x pessimistic), 0.02 with the heading alone
    replaced by the measured one. ``base_loads``: ``V_rig(base)`` if already computed (it is
    the same for every variant and surrogate)."""
    sl = slice(i0, i1)
    ab_pos = np.array(ab_pos, dtype=float, copy=True)
    ab_vel = np.array(ab_vel, dtype=float, copy=True)
    ref_wrench = np.asarray(ref_wrench, dtype=float)
    if base is not None and ab_ref is not None:
        bp, bv = (np.asarray(a, dtype=float) for a in base)
        ab_pos = bp + (ab_pos - np.asarray(ab_ref[0], dtype=float))
        ab_vel = bv + (ab_vel - np.asarray(ab_ref[1], dtype=float))
        ab_pos[:, :, 0] = bp[:, :, 0]
        Wb = rig_loads(tire_params, road, t, bp, bv, y=y, fir=fir) if base_loads is None \
            else np.asarray(base_loads, dtype=float)
        Wt = ref_wrench + (rig_loads(tire_params, road, t, ab_pos, ab_vel, ab_acc, y=y,
                                     fir=fir) - Wb)
    elif base is not None or ab_ref is not None:
        raise ValueError("rig_estimate: base and ab_ref go together")
    else:
        Wt = rig_loads(tire_params, road, t, ab_pos, ab_vel, ab_acc, y=y, fir=fir)
    out = {}
    for c, ch in enumerate(CHANNELS):
        evr = np.mean([rms_error(Wt[j, sl, c], ab_wrench[j, sl, c]) for j in range(4)])
        ebl = np.mean([rms_error(Wt[j, sl, c], ref_wrench[j, sl, c]) for j in range(4)])
        out[ch] = (float(evr), float(ebl))
    return out


def sweep_variants(ref: dict, names) -> dict:
    """``{vehicle name: parameters}`` of every step of the sweeps ``names`` (ref not included)."""
    out = {}
    for name in names:
        if name not in SWEEPS:
            raise ValueError(f"sweep: unknown {name!r} (expected {', '.join(SWEEPS)})")
        for v in SWEEPS[name][3]:
            veh = sweep_vehicle(ref, name, v)
            out[veh["name"]] = veh
    return out


def evaluate_sweeps(result, names, tire_params, road, *, y=None, fir=None, estimate=True,
                    progress=None):
    """Measured and estimated errors of every sweep step, and the scores.

    ``result``: a :class:`~roadcalc_ros.core.study.invariance.StudyResult` over ``ref`` and the
    vehicles of :func:`sweep_variants` ``(ref, names)``; ``y, fir``: the rig's tracks and
    measurement chain (:func:`rig_loads`). Returns ``{"sweeps": {name: {"values", "measured",
    "estimated", "score"}}, "points": n, "wins": {label: n}, "right": {label: n}}``:
    ``measured[label][ch] = (e_VR list, e_BL list)`` wheel means over the sweep's values (the
    reference's e_VR is its Theorem-2 error, e_BL 0), ``estimated`` alike from the rig
    (:func:`rig_estimate`, ``None`` without ``estimate``), ``score[label][ch] = {"measured":
    (low, high), "estimated": (low, high)}`` (:func:`crossing`); ``wins``: channel-points where
    the virtual road beats the baseline (measured), ``right``: where the estimate calls it so.
    """
    say = progress or (lambda s: None)
    wheels = ("fl", "fr", "rl", "rr")
    labels = list(result.surrogates)
    i0, i1 = result.info["metric_samples"]
    out = {"sweeps": {}, "points": 0, "wins": {s: 0 for s in labels},
           "right": {s: 0 for s in labels}}
    base = result.step1_motion
    base_loads = rig_loads(tire_params, road, result.t, *base, y=y, fir=fir) if estimate else None
    for name in names:
        label, unit, ref_value, values = SWEEPS[name]
        vals = sorted((ref_value,) + tuple(values))
        meas = {s: {ch: ([], []) for ch in CHANNELS} for s in labels}
        est = {s: {ch: ([], []) for ch in CHANNELS} for s in labels} if estimate else None
        for v in vals:
            vname = "ref" if v == ref_value else f"{name}={v:g}"
            for s in labels:
                m = result.metrics[s][vname]
                e = {ch: (float(np.mean([m["virtual_road"][w][ch]["rms_error"] for w in wheels])),
                          0.0 if vname == "ref" else
                          float(np.mean([m["baseline"][w][ch]["rms_error"] for w in wheels])))
                     for ch in CHANNELS}
                ee = e
                if vname != "ref":
                    out["wins"][s] += sum(e[ch][0] < e[ch][1] for ch in CHANNELS)
                    if estimate:
                        pos, vel = result.motion[s][vname]
                        ee = rig_estimate(tire_params, road, result.t, result.measured["ref"],
                                          pos, vel, result.simulated[s][vname], i0, i1, y=y,
                                          fir=fir, base=base, ab_ref=result.motion[s]["ref"],
                                          base_loads=base_loads)
                        out["right"][s] += sum((e[ch][0] < e[ch][1]) == (ee[ch][0] < ee[ch][1])
                                               for ch in CHANNELS)
                        say(f"  rig estimate {s} {vname}: " + ", ".join(
                            f"{ch} {ee[ch][0]:.3f}/{ee[ch][1]:.3f}" for ch in CHANNELS))
                for ch in CHANNELS:
                    meas[s][ch][0].append(e[ch][0])
                    meas[s][ch][1].append(e[ch][1])
                    if estimate:
                        est[s][ch][0].append(ee[ch][0])
                        est[s][ch][1].append(ee[ch][1])
            if vname != "ref":
                out["points"] += len(CHANNELS)
        score = {s: {ch: {"measured": crossing(vals, *meas[s][ch], ref_value),
                          "estimated": (crossing(vals, *est[s][ch], ref_value) if estimate
                                        else None)}
                     for ch in CHANNELS} for s in labels}
        out["sweeps"][name] = {"label": label, "unit": unit, "values": vals, "measured": meas,
                               "estimated": est, "score": score}
    return out


def sweep_markdown(report) -> list:
    """Markdown lines of :func:`evaluate_sweeps`' report."""
    def f(c):
        return "n/a" if c is None else "..".join("none" if x is None else f"{x:g}" for x in c)

    lines = ["## Invariance score (sweeps)", "",
             "Per sweep, surrogate and channel: how far the parameter may move from the "
             "reference (low..high) with the virtual road still beating the baseline (the "
             "reference's loads reused), measured and estimated from the profiles and the "
             "surrogate on the tire rig (core/study/sweep.py); none: lost at the first step.", ""]
    for name, rep in report["sweeps"].items():
        labels = list(rep["score"])
        lines += [f"### {rep['label']} [{rep['unit']}]: {', '.join(f'{v:g}' for v in rep['values'])}",
                  "", "| channel | " + " | ".join(f"{s} measured (estimated)" for s in labels) + " |",
                  "|---|" + "---|" * len(labels)]
        for ch in CHANNELS:
            lines.append(f"| {ch} | " + " | ".join(
                f"{f(rep['score'][s][ch]['measured'])} ({f(rep['score'][s][ch]['estimated'])})"
                for s in labels) + " |")
        lines.append("")
    n = report["points"]
    for s in report["wins"]:
        lines.append(f"- {s}: the virtual road beats the baseline at {report['wins'][s]}/{n} "
                     f"channel-points (measured); the rig estimate calls {report['right'][s]}/{n} "
                     "of them right")
    lines.append("")
    return lines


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

    def pos(v):                     # log axes: the baseline's 0 at the reference not drawn
        a = np.asarray(v, dtype=float)
        return np.where(a > 0, a, np.nan)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    colors = {"diagonal": "tab:red", "linear": "tab:red", "nonlinear": "tab:blue",
              "contact": "tab:green"}
    for ax, ch in zip(axes.ravel(), CHANNELS):
        first = surrogates[0]
        ax.plot(values, pos(measured[first][ch][1]), "k-o", ms=3, label="baseline (measured)")
        if estimated and first in estimated:
            ax.plot(values, pos(estimated[first][ch][1]), "k--", lw=1,
                    label="baseline (rig estimate)")
        for s in surrogates:
            c = colors.get(s, None)
            ax.plot(values, pos(measured[s][ch][0]), "-o", ms=3, color=c, label=f"{s} (measured)")
            if estimated and s in estimated:
                ax.plot(values, pos(estimated[s][ch][0]), "--", lw=1, color=c,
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
