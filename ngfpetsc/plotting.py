"""Figures: ``flow.png`` of every run, and the style the paper figures share (``runs/paper``).

``flow.png``: (a) contours of v over the cross-section, colour bar at round ticks; (b) the wall
and centre-line profiles v(z); (c) the same in semi-log axes over the eight decades below the
maximum, with the fitted creeping tail. A static scene (tan(theta) <= mu_s) gets one panel
that says so.
"""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {"font.family": "STIXGeneral", "mathtext.fontset": "stix", "font.size": 9,
         "axes.labelsize": 9, "axes.titlesize": 9, "legend.fontsize": 8,
         "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.2,
         "lines.markersize": 4, "axes.linewidth": 0.6, "xtick.direction": "in",
         "ytick.direction": "in", "xtick.top": True, "ytick.right": True,
         "xtick.major.width": 0.6, "ytick.major.width": 0.6, "legend.frameon": False,
         "legend.handlelength": 2.6, "axes.grid": False}
"""matplotlib rc of every figure of the project (flow.png and runs/paper)."""
V_LABEL = r"$v/\sqrt{Gd}$"
DECADES = 8
"""The semi-log panel of flow.png spans this many decades below the maximum velocity."""


def nice_step(vmax: float, n: int) -> float:
    """A round step (1, 2, 2.5, 5 x 10^k) that splits [0, vmax] into at most about n parts.

    >>> nice_step(5.3, 12), nice_step(140.0, 6)
    (0.5, 25.0)
    """
    raw = vmax / n
    mag = 10.0 ** math.floor(math.log10(raw))
    return next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw * 0.999)


def field_levels(vmax: float) -> tuple[np.ndarray, np.ndarray]:
    """Contour levels at a round step from 0 past vmax, and colour-bar ticks on every other."""
    step = nice_step(vmax, 12)
    levels = np.arange(0.0, vmax + step, step)
    return levels, levels[::2]


def panel_letter(ax, letter: str):
    ax.text(-0.02, 1.015, f"({letter})", transform=ax.transAxes, ha="right", va="bottom",
            fontsize=10)


def flow_figure(scene, data: dict, path):
    """Write flow.png of one run (``data``: ``output.collect``) to ``path``."""
    with plt.rc_context(STYLE):
        if not float(data["v"].max()) > 0.0:
            fig = _static_figure(scene)
        else:
            fig = _flow_panels(scene, data)
        fig.savefig(path, dpi=110, format="png")
        plt.close(fig)


def _title(scene) -> str:
    g = scene.geometry
    return (rf"$W = {g.W:g}\,d$, $H = {g.H:g}\,d$, $\theta = {scene.theta_deg:g}^\circ$, "
            f"walls: {scene.effects.walls}, spacing {g.dx:g} x {g.dz:g} d")


def _static_figure(scene):
    m = scene.material
    fig, ax = plt.subplots(figsize=(5.0, 2.4))
    ax.set_axis_off()
    ax.text(0.5, 0.55, "no flow", ha="center", va="center", fontsize=16,
            transform=ax.transAxes)
    ax.text(0.5, 0.3, rf"$\tan\theta = {math.tan(scene.theta):.4f} \leq \mu_s = {m.mu_s:g}$: "
            "no part of the layer yields, v = 0", ha="center", va="center",
            transform=ax.transAxes)
    fig.suptitle(_title(scene), fontsize=9)
    return fig


def _flow_panels(scene, data: dict):
    import matplotlib.ticker as mt
    from mpl_toolkits.axes_grid1 import make_axes_locatable
    x, z, v = data["x"], data["z"], data["v"]
    prof, s = data["profiles"], data["scalars"]
    H, W = scene.geometry.H, scene.geometry.W
    fig, axes = plt.subplots(1, 3, figsize=(11.5, 4.0),
                             gridspec_kw={"width_ratios": [1.5, 1, 1]})
    ax = axes[0]
    levels, ticks = field_levels(float(v.max()))
    cf = ax.contourf(x, z, v, levels=levels, cmap="viridis")
    ax.contour(x, z, v, levels=levels[1:], colors="w", linewidths=0.35, alpha=0.8)
    ax.set(xlim=(0, W), ylim=(H, 0), xlabel=r"$x/d$", ylabel=r"$z/d$")
    ax.set_aspect("equal")
    cax = make_axes_locatable(ax).append_axes("right", size="5%", pad=0.08)
    cb = fig.colorbar(cf, cax=cax, ticks=ticks)
    cb.ax.set_title(V_LABEL, fontsize=8, pad=4, loc="left")
    cb.ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    zz = prof["z"]
    vmax = float(v.max())
    for ax, log in ((axes[1], False), (axes[2], True)):
        ax.plot(prof["v_wall"], zz, "C0-", label=r"$v_{\rm wall}$ ($x = d$)")
        ax.plot(prof["v_center"], zz, "C1--", label=r"$v_{\rm centre}$ ($x = W/2$)")
        ax.set(ylim=(H, 0), ylabel=r"$z/d$", xlabel=V_LABEL)
        ax.yaxis.set_major_locator(mt.MultipleLocator(nice_step(H, 6)))
        ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    axes[1].set_xlim(0, 1.05 * vmax)
    ax = axes[2]
    ax.set_xscale("log")
    ax.set_xlim(vmax * 10.0 ** -DECADES, vmax * 2)
    lam, win = s.get("lambda"), s.get("lambda_window")
    if lam and win:
        zf = np.linspace(win[0], win[1], 50)
        v0 = np.interp(win[0], zz, prof["v_center"])
        ax.plot(v0 * np.exp(-(zf - win[0]) / lam), zf, "k:", lw=2,
                label=rf"fit: $\lambda = {lam:.3g}\,d$")
    for ax, letter in zip(axes, "abc"):
        panel_letter(ax, letter)
    handles = [h for a in axes[1:] for h in a.get_legend_handles_labels()[0]]
    labels = [lb for a in axes[1:] for lb in a.get_legend_handles_labels()[1]]
    keep = [k for k, lb in enumerate(labels) if lb not in labels[:k]]
    fig.legend([handles[k] for k in keep], [labels[k] for k in keep], loc="lower center",
               ncol=len(keep), bbox_to_anchor=(0.62, 0.0))
    fig.suptitle(_title(scene) + rf"; $Q^* = {s['Q_star']:.4g}$, "
                 rf"$v_{{\max}} = {s['v_max']:.4g}$", fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig
