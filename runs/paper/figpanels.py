"""What the figures share in drawing: the matplotlib style and DPI, the line styles, colours
and markers of the models, angles and flow rates, one function per kind of panel (the v field
with its log isolines and stick bars, v_wall(z) curves with the stick/slip boundary, depth
axes), the legend proxies, and ``save`` (a png written atomically)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from figrecords import floor_cut_index, wall_record
from ngfpetsc.plotting import STYLE, V_LABEL, field_levels, nice_step, panel_letter  # noqa: F401


DPI = 200
MODEL = {"steady": {"ls": "-", "label": "steady NGF"},
         "dynamic": {"ls": (0, (1, 1.6)), "lw": 1.5, "label": r"dynamic NGF ($t = 1000\,t_0$)"},
         "local": {"ls": (0, (5, 2.5)), "label": "local rheology"}}
ANGLE = {"26.1": {"color": "#0072B2", "marker": "o"}, "28.0": {"color": "#D55E00", "marker": "s"}}
Q_STYLE = {"4.4": ("#0072B2", "-", "o"), "15": ("#009E73", (0, (5, 2)), "s"),
           "40": ("#E69F00", (0, (5, 1.5, 1, 1.5)), "^"), "91": ("#D55E00", (0, (1, 1.3)), "D")}
STICK = {"marker": "D", "ms": 5, "mfc": "none", "mec": "k", "mew": 0.9, "ls": "none", "zorder": 6}
V_WALL_LABEL = r"$v_{\rm wall}/\sqrt{Gd}$"
ISOLINE_NOTE = r"(a), (b): solid isolines at the colour levels, dashed $v/\sqrt{Gd} = 10^{-k}$"
Z_LABEL = r"$z/d$"


def stick_depth(run: dict) -> float | None:
    rec = wall_record(run["walls"])
    return rec["boundary_depth"] if rec else None


def panel_field(fig, ax, run: dict):
    """Linear contours of v, depth downwards, colour bar with round ticks, dashed isolines
    v = 10^-k; the sticking part of both side walls as a thick black bar."""
    import matplotlib.ticker as mt
    from mpl_toolkits.axes_grid1 import make_axes_locatable
    x, z, v = run["x"], run["z"], run["v"].astype(float)
    W, H = run["W"], run["H"]
    levels, ticks = field_levels(float(v.max()))
    X, Z = np.meshgrid(x, z)
    cf = ax.contourf(X, Z, v, levels=levels, cmap="viridis")
    ax.contour(X, Z, v, levels=levels[1:], colors="w", linewidths=0.35, alpha=0.8)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    depth_ticks(ax, H)
    ax.set_aspect("equal")
    ax.set(xlabel=r"$x/d$", ylabel=Z_LABEL)
    cax = make_axes_locatable(ax).append_axes("right", size="5%", pad=0.08)
    cb = fig.colorbar(cf, cax=cax, ticks=ticks)
    cb.ax.set_title(V_LABEL, fontsize=8, pad=4, loc="left")
    cb.ax.tick_params(labelsize=7.5, direction="out", right=True)
    cb.ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    log_isolines(ax, X, Z, v, levels[1])
    zs = stick_depth(run)
    if zs is not None:
        for xw in (0.0, W):
            ax.plot([xw, xw], [zs, H], color="k", lw=3.0, solid_capstyle="butt", clip_on=False,
                    zorder=5)
        ax.text(0.03 * W, 0.5 * (zs + H), "stick", rotation=90, color="w", fontsize=7,
                ha="left", va="center")
    return cf


def log_isolines(ax, X, Z, v, step_linear: float):
    """Dashed isolines v = 10^-k below the first linear level (k a multiple of 1, 2, 4, 5, 10
    or 20, at most six of them), labelled at x = 0.7 W: the creeping bulk, invisible on the
    linear colour scale."""
    if not (v > 0).any():
        return
    top = math.floor(math.log10(step_linear) - 1e-9)
    bottom = math.ceil(math.log10(float(v[v > 0].min())))
    span = top - bottom
    if span < 1:
        return
    step = next(k for k in (1, 2, 4, 5, 10, 20) if span / k < 6)
    exps = [e for e in range(top, bottom - 1, -1) if e % step == 0]
    if not exps:
        return
    lv = np.log10(np.maximum(v, 1e-300))
    cs = ax.contour(X, Z, lv, levels=sorted(exps), colors="0.85", linewidths=0.6,
                    linestyles=[(0, (3, 2))])
    i_lab = int(np.argmin(np.abs(X[0] - 0.7 * X[0, -1])))     # labels at x = 0.7 W
    places = [(X[0, i_lab], float(np.interp(-e, -lv[:, i_lab], Z[:, 0]))) for e in sorted(exps)
              if lv[:, i_lab].min() < e < lv[:, i_lab].max()]
    places = [p for p in places if p[1] < 0.96 * Z[-1, 0]]     # no label on the floor
    ax.clabel(cs, fmt=lambda e: rf"$10^{{{int(round(e))}}}$", fontsize=6.5, inline=True,
              inline_spacing=2, manual=places)


def v_wall_curve(run: dict):
    """(z, v_wall) with the local law's curve cut where it reaches its creep floor, and the
    point (v_wall, z) of the stick/slip boundary or None."""
    z, vw = run["profiles"]["z"], run["profiles"]["v_wall"]
    zs = stick_depth(run)
    stick = None if zs is None else (float(np.interp(zs, z, vw)), zs)
    cut = floor_cut_index(run)
    if cut is not None:
        z, vw = z[:cut], vw[:cut]
    return z, vw, stick


def draw_v_wall(ax, run: dict, log: bool, color, ls, lw=1.2, alpha=1.0, stick=True,
                stick_bar: float | None = None):
    """v_wall(z) as a line (model curves carry no markers: in the paper's figures symbols are
    measurements) and (``stick``) the stick/slip boundary, with ``stick_bar`` (d) as a bar in
    depth; the local law's curve ends with a bar where it was cut at the creep floor."""
    z, vw, boundary = v_wall_curve(run)
    vv = np.where(vw > 0, vw, np.nan) if log else vw
    ax.plot(vv, z, color=color, ls=ls, lw=lw, alpha=alpha)
    if stick and boundary is not None and (boundary[0] > 0 or not log):
        ax.plot([boundary[0]], [boundary[1]], **STICK)
        if stick_bar is not None and np.isfinite(stick_bar):
            ax.errorbar([boundary[0]], [boundary[1]], yerr=[stick_bar], fmt="none", ecolor="k",
                        elinewidth=0.8, capsize=2.5, zorder=6)
    if floor_cut_index(run) is not None and vv.size:    # the cut end of the local curve
        ax.plot([vv[-1]], [z[-1]], marker="|", color=color, ms=7, mew=1.2, ls="none",
                alpha=alpha)


def depth_ticks(ax, H: float):
    """Depth ticks at a round step (5 d for H = 20, 20 d for H = 140)."""
    import matplotlib.ticker as mt
    ax.yaxis.set_major_locator(mt.MultipleLocator(nice_step(H, 6)))
    ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))


def style_depth_axis(ax, H: float, log: bool):
    ax.set_ylim(H, 0)
    depth_ticks(ax, H)
    ax.set_ylabel(Z_LABEL)
    ax.set_xlabel(V_WALL_LABEL)
    if log:
        ax.set_xscale("log")


def proxy(**kw):
    from matplotlib.lines import Line2D
    return Line2D([], [], **kw)


def model_handles(kinds) -> list:
    return [proxy(color="k", ls=MODEL[k]["ls"], lw=MODEL[k].get("lw", 1.2), label=MODEL[k]["label"])
            for k in kinds]


def angle_handles(angles) -> list:
    return [proxy(color=ANGLE[a]["color"], ls="-", label=rf"$\theta = {a}^\circ$")
            for a in angles]


def stick_handle():
    return proxy(**dict(STICK, label="stick/slip boundary on the wall"))


def floor_line(ax, floor: float):
    ax.axvline(floor, color="0.55", lw=0.8, ls=(0, (4, 2, 1, 2)), zorder=0)


def save(fig, path: Path):
    import matplotlib.pyplot as plt
    from ngfpetsc.output import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png", bbox_inches="tight", pad_inches=0.04)
    plt.close(fig)
