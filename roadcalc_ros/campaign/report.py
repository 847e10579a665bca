"""The campaign's outputs (DESIGN.md, ``campaign``): ``results.csv`` (one pass of each event),
``summary.csv`` (the schedule's totals, sum of repeats x pseudo-damage), ``report.md`` with the
damage-ratio heat map (``damage_ratio.png``), the events' share of the total damage, Theorem 2
per event and the validation against measured variant drives, and ``campaign.json`` (settings,
tasks, where they ran, timings, failures). Every file is written to a temporary name and moved
into place. Numbers in the CSV files are printed with 17 significant digits (exact round trip):
the same computation gives byte-identical files wherever it ran.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from roadcalc_ros.campaign.cache import write_text_atomic
from roadcalc_ros.campaign.tasks import CHANNELS, WHEELS

__all__ = ["collect", "write_outputs"]


def _g(x) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.17g}"


def collect(campaign, tasks) -> dict:
    """Records by (event, vehicle) and the events whose every vehicle finished."""
    sims = {(t.event, t.variant): t.record for t in tasks if t.kind == "simulate" and t.state == "ok"}
    vals = {(t.event, t.variant): t.record for t in tasks if t.kind == "validate" and t.state == "ok"}
    names = [v.name for v in campaign.vehicles]
    complete = [e for e in campaign.events if all((e.name, v) in sims for v in names)]
    return {"sims": sims, "vals": vals, "complete": complete, "vehicles": names}


def results_csv(campaign, data) -> str:
    lines = ["event,variant,wheel,channel,pseudo_damage,rms"]
    for e in campaign.events:
        for v in data["vehicles"]:
            rec = data["sims"].get((e.name, v))
            if rec is None:
                continue
            m = rec["metrics"]
            for j, w in enumerate(WHEELS):
                for c, ch in enumerate(CHANNELS):
                    lines.append(f"{e.name},{v},{w},{ch},{_g(m['pseudo_damage'][j][c])},"
                                 f"{_g(m['rms'][j][c])}")
    return "\n".join(lines) + "\n"


def totals(campaign, data) -> dict:
    """vehicle -> (4, 6) nested lists of sum over the complete events of repeats x D."""
    out = {}
    for v in data["vehicles"]:
        tot = [[0.0] * 6 for _ in range(4)]
        for e in data["complete"]:
            d = data["sims"][(e.name, v)]["metrics"]["pseudo_damage"]
            for j in range(4):
                for c in range(6):
                    tot[j][c] += e.repeats * d[j][c]
        out[v] = tot
    return out


def summary_csv(campaign, data, tot) -> str:
    lines = ["variant,wheel,channel,total_damage"]
    for v in data["vehicles"]:
        for j, w in enumerate(WHEELS):
            for c, ch in enumerate(CHANNELS):
                lines.append(f"{v},{w},{ch},{_g(tot[v][j][c])}")
    return "\n".join(lines) + "\n"


def _ratio(a, b):
    return a / b if b > 0 else math.nan


def heat_map(campaign, tot, path: Path) -> bool:
    """damage_ratio.png: variant x (wheel, channel), total damage relative to the reference car's
    simulated total, log colour scale centred on 1."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import TwoSlopeNorm

    ref = campaign.reference.name
    variants = [v.name for v in campaign.variants]
    R = np.array([[_ratio(tot[v][j][c], tot[ref][j][c]) for j in range(4) for c in range(6)]
                  for v in variants])
    L = np.log10(np.where(R > 0, R, np.nan))
    lim = max(float(np.nanmax(np.abs(L))) if np.isfinite(L).any() else 0.0, 0.05)
    fig, ax = plt.subplots(figsize=(12, 0.6 * len(variants) + 2.0))
    im = ax.imshow(L, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim), aspect="auto")
    ax.set_xticks(range(24), [f"{w}\n{ch}" for w in WHEELS for ch in CHANNELS], fontsize=7)
    ax.set_yticks(range(len(variants)), variants)
    for i in range(len(variants)):
        for k in range(24):
            if np.isfinite(R[i, k]):
                dark = abs(L[i, k]) > 0.6 * lim
                ax.text(k, i, f"{R[i, k]:.2f}", ha="center", va="center", fontsize=6,
                        color="white" if dark else "black")
    for x in (5.5, 11.5, 17.5):
        ax.axvline(x, color="k", lw=0.8)
    cb = fig.colorbar(im, ax=ax, pad=0.01)
    cb.set_label("log10 damage ratio")
    ax.set_title(f"Schedule's pseudo-damage relative to {ref} (k = {campaign.k:g})")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return True


def _fmt(x, spec=".3f"):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def theorem2(campaign, data) -> dict:
    """Per event: largest |D(reference AB) / D(measured) - 1| over the forces and the torques."""
    out = {}
    ref = campaign.reference.name
    for e in campaign.events:
        rec = data["sims"].get((e.name, ref))
        if rec is None or "measured" not in rec:
            continue
        sim, meas = rec["metrics"]["pseudo_damage"], rec["measured"]["pseudo_damage"]
        dev = [[abs(_ratio(sim[j][c], meas[j][c]) - 1.0) for c in range(6)] for j in range(4)]
        out[e.name] = {"forces": max(dev[j][c] for j in range(4) for c in range(3)),
                       "torques": max(dev[j][c] for j in range(4) for c in range(3, 6)),
                       "deviation": dev}
    return out


def report_md(campaign, tasks, data, tot, info: dict, figure: str | None) -> str:
    ref = campaign.reference.name
    L = [f"# Durability campaign: {campaign.path.name}", ""]
    n_ran = sum(1 for t in tasks if t.record and t.record.get("ran"))
    n_cached = sum(1 for t in tasks if t.state == "ok" and not t.record.get("ran"))
    failed = [t for t in tasks if t.state == "failed"]
    skipped = [t for t in tasks if t.state == "skipped"]
    L += [f"{len(campaign.events)} events of the reference car **{ref}** "
          f"(surrogate `{campaign.surrogate_source}`), {len(campaign.variants)} variants; "
          f"pseudo-damage D = Σ nᵢ·Sᵢᵏ over the ASTM E1049 rainflow ranges, k = {campaign.k:g}, "
          f"the first {campaign.skip:g} s of each drive left out (start transient).", "",
          f"{len(tasks)} tasks on {info['where']}: {n_ran} ran, {n_cached} from the cache, "
          f"{len(failed)} failed, {len(skipped)} not run; {info['wall']:.1f} s wall.", ""]
    if failed or skipped:
        L += ["## Failures", ""]
        for t in failed:
            L.append(f"- **event {t.event}**" + (f", vehicle {t.variant}" if t.variant else "")
                     + f" ({t.name}): {t.error}")
        for t in skipped:
            L.append(f"- {t.name}: {t.error}")
        missing = [e.name for e in campaign.events if e not in data["complete"]]
        if missing:
            L.append("")
            L.append(f"The totals below leave out the event(s) {', '.join(missing)}: "
                     f"they are incomplete.")
        L.append("")
    if not data["complete"]:
        L += ["No event finished for every vehicle: no totals.", ""]
        return "\n".join(L) + "\n"

    L += ["## Schedule totals relative to the reference car", "",
          f"Σ repeats × D of each variant divided by that of **{ref}** driven by the same "
          f"profiles (system AB), per wheel and channel:", ""]
    L.append("| variant | wheel | " + " | ".join(CHANNELS) + " |")
    L.append("|---|---|" + "---|" * 6)
    for v in campaign.variants:
        for j, w in enumerate(WHEELS):
            L.append(f"| {v.name} | {w} | " + " | ".join(
                _fmt(_ratio(tot[v.name][j][c], tot[ref][j][c])) for c in range(6)) + " |")
    L.append("")
    if figure:
        L += [f"![damage ratio heat map]({figure})", ""]
    L += ["## Events' share of the total damage", "",
          f"Share of each event (repeats × D) in the schedule's total of **{ref}**, per channel "
          f"(mean over the four wheels):", ""]
    L.append("| event | repeats | " + " | ".join(CHANNELS) + " |")
    L.append("|---|---|" + "---|" * 6)
    for e in data["complete"]:
        d = data["sims"][(e.name, ref)]["metrics"]["pseudo_damage"]
        shares = [sum(_ratio(e.repeats * d[j][c], tot[ref][j][c]) for j in range(4)) / 4
                  for c in range(6)]
        L.append(f"| {e.name} | {e.repeats:g} | " + " | ".join(_fmt(100 * s, ".1f") + " %"
                                                             for s in shares) + " |")
    L.append("")
    t2 = theorem2(campaign, data)
    if t2:
        L += ["## Theorem 2 per event", "",
              f"System AB of {ref} driven by its own profiles against the measured loads: largest "
              f"|D ratio − 1| over wheels (the paper's Theorem 2 says 0 up to the numerics).", "",
              "| event | forces | torques |", "|---|---|---|"]
        for name, r in t2.items():
            L.append(f"| {name} | {r['forces']:.2e} | {r['torques']:.2e} |")
        L.append("")
    if data["vals"]:
        L += ["## Validation against measured variant drives", "",
              "Damage ratio D/D(measured) and relative RMS error of the prediction (variant "
              "driven by the virtual road, system AB) and of the baseline (the reference's "
              "measured loads reused); closer to 1 / to 0 is better.", ""]
        for (ev, v), rec in sorted(data["vals"].items()):
            m = rec["metrics"]
            better = sum(1 for j in range(4) for c in range(6)
                         if abs(m["damage_ratio_prediction"][j][c] - 1)
                         < abs(m["damage_ratio_baseline"][j][c] - 1))
            L += [f"### {v} on {ev}", "",
                  f"Measured drive `{rec['measured_bag']}`, compared at "
                  f"{'equal road position' if rec['aligned'] == 'position' else 'equal time'} "
                  f"({rec['samples']} samples). Prediction closer to the measured damage than "
                  f"the baseline in {better} of 24 wheel/channel pairs.", "",
                  "| wheel | channel | D ratio prediction | D ratio baseline | RMS error prediction "
                  "| RMS error baseline |", "|---|---|---|---|---|---|"]
            for j, w in enumerate(WHEELS):
                for c, ch in enumerate(CHANNELS):
                    L.append(f"| {w} | {ch} | {_fmt(m['damage_ratio_prediction'][j][c])} | "
                             f"{_fmt(m['damage_ratio_baseline'][j][c])} | "
                             f"{_fmt(m['rms_error_prediction'][j][c])} | "
                             f"{_fmt(m['rms_error_baseline'][j][c])} |")
            L.append("")
    L += ["## Files", "",
          "`results.csv` (event, variant, wheel, channel, pseudo_damage, rms of one pass; rms is "
          "the load's own RMS in N or N·m), `summary.csv` (Σ repeats × pseudo_damage over the "
          "complete events), `campaign.json` (settings, tasks, timings).", ""]
    return "\n".join(L) + "\n"


def campaign_json(campaign, tasks, data, info) -> dict:
    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return clean({
        "spec": str(campaign.path),
        "reference": {"vehicle": campaign.reference.name, "source": campaign.reference.source,
                      "surrogate": campaign.surrogate_source},
        "variants": [{"name": v.name, "source": v.source} for v in campaign.variants],
        "events": [{"name": e.name, "bag": str(e.bag), "repeats": e.repeats,
                    "speed_kmh": e.speed_kmh,
                    "validation": {k: str(p) for k, p in e.validation.items()}}
                   for e in campaign.events],
        "metrics": {"k": campaign.k, "skip": campaign.skip},
        "where": info["where"], "wall": info["wall"], "cache": info["cache"],
        "code_digest": info["code"],
        "counts": {"tasks": len(tasks),
                   "ran": sum(1 for t in tasks if t.record and t.record.get("ran")),
                   "cached": sum(1 for t in tasks if t.state == "ok" and not t.record.get("ran")),
                   "failed": sum(1 for t in tasks if t.state == "failed"),
                   "skipped": sum(1 for t in tasks if t.state == "skipped")},
        "tasks": [{"name": t.name, "kind": t.kind, "event": t.event, "variant": t.variant,
                   "state": t.state, "error": t.error,
                   **({k: t.record.get(k) for k in ("key", "ran", "wall", "cpu", "worker")}
                      if t.record else {})} for t in tasks],
        "theorem2": {k: {"forces": v["forces"], "torques": v["torques"]}
                     for k, v in theorem2(campaign, data).items()},
        "complete_events": [e.name for e in data["complete"]],
    })


def write_outputs(campaign, tasks, out_dir, info: dict) -> list[str]:
    """Write every output file into ``out_dir``; returns their names."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = collect(campaign, tasks)
    tot = totals(campaign, data)
    names = []
    write_text_atomic(out / "results.csv", results_csv(campaign, data))
    names.append("results.csv")
    write_text_atomic(out / "summary.csv", summary_csv(campaign, data, tot))
    names.append("summary.csv")
    figure = None
    if data["complete"]:
        heat_map(campaign, tot, out / "damage_ratio.png")
        figure = "damage_ratio.png"
        names.append(figure)
    write_text_atomic(out / "report.md", report_md(campaign, tasks, data, tot, info, figure))
    names.append("report.md")
    write_text_atomic(out / "campaign.json",
                      json.dumps(campaign_json(campaign, tasks, data, info), indent=1,
                                 allow_nan=False) + "\n")
    names.append("campaign.json")
    return names
