"""Figures: ``flow.png`` = contours of v over the cross-section and the wall profile v_wall(z)
in linear and semi-log axes (with the centre-line profile and the fitted creeping tail)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def flow_figure(scene, data: dict, path):
    x, z, v = data["x"], data["z"], data["v"]
    prof, s = data["profiles"], data["scalars"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), gridspec_kw={"width_ratios": [1.3, 1, 1]})
    ax = axes[0]
    vmax = max(float(v.max()), 1e-300)
    levels = np.linspace(0, vmax, 21)
    cs = ax.contourf(x, z, v, levels=levels, cmap="viridis")
    ax.contour(x, z, v, levels=levels[1::4], colors="w", linewidths=0.5)
    ax.set_ylim(z[-1], 0)
    ax.set_aspect("equal")
    ax.set_xlabel("x / d")
    ax.set_ylabel("z / d (depth)")
    ax.set_title(f"v / sqrt(Gd), theta = {scene.theta_deg:g} deg")
    fig.colorbar(cs, ax=ax, shrink=0.8)
    zz = prof["z"]
    for ax, log in ((axes[1], False), (axes[2], True)):
        ax.plot(prof["v_wall"], zz, "C0-", label="v_wall (x = 1 d)")
        ax.plot(prof["v_center"], zz, "C1--", label="v_center (x = W/2)")
        ax.set_ylim(zz[-1], 0)
        ax.set_ylabel("z / d")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("v / sqrt(Gd)")
    axes[1].legend(loc="lower right", fontsize=8)
    ax = axes[2]
    ax.set_xscale("log")
    both = np.concatenate([prof["v_center"], prof["v_wall"]])
    positive = both[both > 0]
    if positive.size:
        ax.set_xlim(max(positive.min(), vmax * 1e-16) * 0.5, vmax * 2)
    lam, win = s.get("lambda"), s.get("lambda_window")
    if lam and win:
        zf = np.linspace(win[0], win[1], 50)
        v0 = np.interp(win[0], zz, prof["v_center"])
        ax.plot(v0 * np.exp(-(zf - win[0]) / lam), zf, "k:", lw=2,
                label=f"fit: lambda = {lam:.3g} d")
        ax.legend(loc="lower left", fontsize=8)
    ax.set_xlabel("v / sqrt(Gd) (log)")
    fig.suptitle(f"W = {scene.geometry.W:g} d, H = {scene.geometry.H:g} d, "
                 f"walls: {scene.effects.walls}, Q* = {s['Q_star']:.4g}, v_max = {s['v_max']:.4g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
