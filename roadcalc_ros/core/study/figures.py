"""Figures of the invariance study in the spirit of M. Burger, Multibody Syst. Dyn. 2013, Figs. 3-8.

* ``fig3a_road_fl.png``: true road height under the front-left wheel centre vs the vertical
  virtual profile u_z (means removed, as the paper's Fig. 3a), each surrogate.
* ``fig4_profiles_fl.png``: the six components of the front-left profile (Fig. 4).
* ``fig5_forces_ref_fl.png``: front-left forces of the reference vehicle, measurement vs
  system AB (Theorem 2, Fig. 5).
* ``fig6_forces_<variant>_fl.png`` (one per variant, Figs. 6-8): front-left forces of a variant,
  virtual measurement vs system AB (virtual road) vs the baseline (reference loads reused).

matplotlib with the Agg backend, imported inside the functions (plotting is optional for the
rest of the core). The functions take arrays and write one PNG each.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

__all__ = ["plot_road_vs_profile", "plot_profiles", "plot_forces", "study_figures",
           "profile_figures", "force_figures", "force_figure"]

_DOF = ("u_x [mm]", "u_y [mm]", "u_z [mm]", "u_rx [mrad]", "u_ry [mrad]", "u_rz [mrad]")
_FORCES = ("Fx [kN]", "Fy [kN]", "Fz [kN]")


#: resolution of the PNGs [dpi]
DPI = 110


def _figure(nrows=1, ncols=1, **kw):
    """A figure on its own Agg canvas (no pyplot: nothing global to close, its import spared)
    at the PNG's resolution, so the layout pass and the drawing share one renderer and its
    text metrics; ``(fig, axes)`` as ``plt.subplots``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figsize = kw.pop("figsize")
    fig = Figure(figsize=figsize)       # its own dpi 100 for the layout, as pyplot's figures
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kw)


def _save(fig, path):
    """The PNG to ``path`` (a file name or a binary file object); zlib level 1: the same pixels
    as the default level 6, encoded several times faster (files ~10 % larger)."""
    fig.savefig(path, format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    return Path(path) if isinstance(path, (str, os.PathLike)) else path


def _window(t, t_show):
    """Index slice of the ``t_show = (t0, t1)`` window (None: all)."""
    if t_show is None:
        return slice(None)
    i0, i1 = np.searchsorted(t, t_show[0]), np.searchsorted(t, t_show[1], side="right")
    return slice(int(i0), int(max(i1, i0 + 2)))


def plot_road_vs_profile(path, t, road_height, profiles_z, *, t_show=None, title=""):
    """Fig. 3a: true road vs vertical profile (means removed).

    Parameters
    ----------
    path : str or Path, output PNG
    t : (n,) [s]
    road_height : (n,) true road under the wheel centre [m]
    profiles_z : dict label -> (n,) vertical profile u_z [m]
    t_show : (t0, t1), optional, time window shown
    """
    sl = _window(t, t_show)
    fig, ax = _figure(figsize=(9, 4))
    ax.plot(t[sl], 1e3 * (road_height[sl] - road_height[sl].mean()), "k-", lw=1.2,
            label="true road under wheel centre")
    for style, (lab, uz) in zip(("r--", "b:", "g-."), profiles_z.items()):
        ax.plot(t[sl], 1e3 * (uz[sl] - uz[sl].mean()), style, lw=1.0, label=f"u_z ({lab})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("height, mean removed [mm]")
    ax.set_title(title or "front left: true road vs vertical virtual profile")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_profiles(path, t, profile, *, t_show=None, title="", other=None):
    """Fig. 4: the six components of one wheel's profile.

    Parameters
    ----------
    profile : (n, 6) [m, rad]; ``u_x`` and ``u_ry`` are shown relative to their linear trend
        (they carry the distance travelled and the wheel's spin angle); ``other`` : optional (label, (n, 6)) drawn dashed
    """
    sl = _window(t, t_show)
    fig, axes = _figure(3, 2, figsize=(10, 7), sharex=True)

    def prep(u, j):
        y = u[sl, j].copy()
        if j in (0, 4):  # remove the travel / rolling angle (linear trend)
            tt = t[sl]
            y = y - np.polyval(np.polyfit(tt, y, 1), tt)
        return 1e3 * y

    for j, ax in enumerate(axes.T.ravel()):
        ax.plot(t[sl], prep(profile, j), "b-", lw=0.9, label="linear" if other else None)
        if other is not None:
            ax.plot(t[sl], prep(other[1], j), "r--", lw=0.8, label=other[0])
        ax.set_ylabel(_DOF[j] + (" (detrended)" if j in (0, 4) else ""), fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    if other is not None:
        axes[0, 0].legend(fontsize=8)
    fig.suptitle(title or "front left: virtual road profile, six components")
    fig.tight_layout()
    return _save(fig, path)


def plot_forces(path, t, curves, *, t_show=None, title=""):
    """Figs. 5-8: Fx, Fy, Fz of one wheel, several curves.

    Parameters
    ----------
    curves : dict label -> (n, 6) loads [N, N m] (first: the measurement, solid black)
    """
    sl = _window(t, t_show)
    fig, axes = _figure(3, 1, figsize=(9, 7), sharex=True)
    styles = ("k-", "r--", "b:", "g-.", "m--")
    for j, ax in enumerate(axes):
        for style, (lab, w) in zip(styles, curves.items()):
            ax.plot(t[sl], 1e-3 * w[sl, j], style, lw=1.0, label=lab)
        ax.set_ylabel(_FORCES[j])
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def _default_window(result, t_show):
    """``t_show``, default 1.5 s from the end of the skipped start, clipped."""
    t = result.t
    if t_show is None:
        t0 = max(result.skip, t[0])
        t_show = (t0, min(t0 + 1.5, t[-1]))
    return t_show


def _png(plot, *args, **kw) -> bytes:
    buf = io.BytesIO()
    plot(buf, *args, **kw)
    return buf.getvalue()


def profile_figures(result, *, t_show=None) -> list:
    """``[(file name, PNG bytes)]`` of the figures of the reference's inversion (Figs. 3a, 4):
    they need ``t``, ``skip``, ``surrogates``, ``profiles`` and ``road_height`` only."""
    t = result.t
    t_show = _default_window(result, t_show)
    labels = result.surrogates
    fl = 0
    out = []
    if result.road_height is not None:
        out.append(("fig3a_road_fl.png", _png(
            plot_road_vs_profile, t, result.road_height[fl],
            {s: result.profiles[s][fl, :, 2] for s in labels}, t_show=t_show,
            title="front left: true road vs vertical profile u_z (means removed)")))
    other = (labels[1], result.profiles[labels[1]][fl]) if len(labels) > 1 else None
    out.append(("fig4_profiles_fl.png", _png(
        plot_profiles, t, result.profiles[labels[0]][fl], t_show=t_show, other=other,
        title="front left: virtual road profile (six components)")))
    return out


def force_figure(result, vehicle, index=0, *, t_show=None):
    """``(file name, PNG bytes)`` of one vehicle's loads figure: Fig. 5 for ``ref``, else
    ``fig{6 + index}_forces_<vehicle>_fl.png`` (``index``: the variant's place among the
    variants); of ``result`` it reads ``t``, ``skip``, ``surrogates``, the front-left (index 0)
    ``measured`` of ``ref`` and ``vehicle`` and ``simulated[label][vehicle]``."""
    t = result.t
    t_show = _default_window(result, t_show)
    labels = result.surrogates
    fl = 0
    if vehicle == "ref":
        curves = {"measurement (ref)": result.measured["ref"][fl]}
        curves.update({f"system AB, {s}": result.simulated[s]["ref"][fl] for s in labels})
        return ("fig5_forces_ref_fl.png", _png(
            plot_forces, t, curves, t_show=t_show,
            title="front left, reference vehicle: measured vs simulated (Theorem 2)"))
    v = vehicle
    curves = {f"virtual measurement ({v})": result.measured[v][fl]}
    curves.update({f"virtual road, {s}": result.simulated[s][v][fl] for s in labels})
    curves["baseline (ref loads)"] = result.measured["ref"][fl]
    return (f"fig{6 + index}_forces_{v}_fl.png", _png(
        plot_forces, t, curves, t_show=t_show,
        title=f"front left, {v}: virtual measurement vs virtual-road simulation vs "
              "baseline"))


def force_figures(result, *, t_show=None) -> list:
    """``[(file name, PNG bytes)]`` of the loads figures (Figs. 5-8): ``measured`` and
    ``simulated`` of the front-left wheel (index 0) besides ``t``, ``skip``, ``surrogates``."""
    variants = [v for v in result.measured if v != "ref"]
    return [force_figure(result, "ref", t_show=t_show)] + [
        force_figure(result, v, i, t_show=t_show) for i, v in enumerate(variants)]


def study_figures(result, out_dir, *, t_show=None, rendered=None) -> list:
    """All figures of a :class:`roadcalc_ros.core.study.invariance.StudyResult` into ``out_dir``.

    ``t_show``: time window (default: 1.5 s from the end of the skipped start, clipped).
    ``rendered``: ``[(file name, PNG bytes)]`` of :func:`profile_figures` and
    :func:`force_figures` made elsewhere (roadcalc study's background process), written as they
    are. Returns the file names written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if rendered is None:
        rendered = profile_figures(result, t_show=t_show) + force_figures(result, t_show=t_show)
    for name, png in rendered:
        (out / name).write_bytes(png)
    return [name for name, _ in rendered]
