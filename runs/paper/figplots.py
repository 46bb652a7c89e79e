"""One function per figure in docs/figures (fig2 and one per angle, fig3, fig4, fig5), each
drawn from a cache and its record with the panels of ``figpanels``; ``plot_group`` draws the
figures of one group in the paper's style."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from figcache import load_cache
from figcommon import FIG, FIG3_TARGETS, LOCAL_CELLS
from ngfpetsc.quantities import floor_margin_depth
from figpanels import (ANGLE, ISOLINE_NOTE, MODEL, Q_STYLE, STYLE, angle_handles, draw_v_wall,
                       floor_line, model_handles, panel_field, panel_letter, proxy, save,
                       stick_depth, stick_handle, style_depth_axis)
from figrecords import (coarse_point, corrected_local_sweep, cutoff_depth, gci_abs, gci_bar,
                        grid_corrected_local, old_record, window_fit)


def fig2_local_note(c: dict) -> str:
    """The label of the local-rheology grid when it differs from the figure's spacing."""
    sps = {run["spacing"][0] for a in c["angles"].values() for run in a["runs"].values()
           if run["kind"] == "local"}
    return "" if sps <= {c["spacing"]} else f" ({', '.join(f'{s:g}' for s in sorted(sps))} d)"


def fig2_profile_panels(ax_lin, ax_log, c: dict, angles) -> list:
    """(c) linear and (d) semi-log v_wall(z) of every model at ``angles``; returns the legend
    handles (line style: model; colour: angle)."""
    floor, local_corrections = None, []
    for angle in angles:
        for run in c["angles"][angle]["runs"].values():
            m = MODEL[run["kind"]]
            color, lw = ANGLE[angle]["color"], m.get("lw", 1.2)
            corrected = grid_corrected_local(run) if run["kind"] == "local" else None
            if run["kind"] == "local":
                local_corrections.append(corrected)
            for ax, log in ((ax_lin, False), (ax_log, True)):
                if corrected:       # the run's own grid thin, the corrected part over it
                    draw_v_wall(ax, run, log, color, m["ls"], 0.7, alpha=0.6)
                    draw_v_wall(ax, corrected, log, color, m["ls"], lw, stick=False)
                else:
                    draw_v_wall(ax, run, log, color, m["ls"], lw,
                                stick_bar=gci_abs(run.get("error_estimate"), "stick_depth"))
            if run["kind"] == "local":
                floor = run["wall_slip_delta"]
    H = next(iter(c["angles"][angles[0]]["runs"].values()))["H"]
    style_depth_axis(ax_lin, H, False)
    style_depth_axis(ax_log, H, True)
    ax_lin.set_xlim(left=0)
    ax_log.set_xlim(1e-7, 5)
    if floor:
        floor_line(ax_log, floor)
        ax_log.text(floor * 1.3, 0.98 * H, r"creep floor $100\,\varepsilon^2$",
                    rotation=90, fontsize=7, color="0.35", ha="left", va="bottom")
    kinds = [k for k in MODEL if any(r["kind"] == k for a in angles
                                     for r in c["angles"][a]["runs"].values())]
    handles = model_handles(kinds)
    if local_corrections and all(local_corrections):
        fine = local_corrections[0]["grid_correction"]["spacings"][0]
        handles[-1].set_label(handles[-1].get_label() + rf", grid-corrected (thin: ${fine:g}\,d$)")
    elif "local" in kinds and fig2_local_note(c):
        handles[-1].set_label(handles[-1].get_label() + fig2_local_note(c))
    return handles + angle_handles(angles) + [stick_handle()]


def fig2_bar_note(c: dict) -> str:
    """The caption's line on the steady NGF's stick/slip bar, naming the grids it came from
    ('' where no run has an estimate: ``--quick`` on a grid without coarser levels)."""
    est = [r.get("error_estimate") for a in c["angles"].values() for r in a["runs"].values()
           if r["kind"] == "steady"]
    spacings = next((e["spacings"][1:] for e in est if e and "spacings" in e), None)
    if not spacings:
        return ""
    grids = " and ".join(f"${sp[0]:g}$" for sp in spacings)
    return ("\n" + r"Bar on the steady NGF's stick/slip boundary: its grid-convergence index "
            rf"(from {grids}$\,d$)")


def fig2_figure(c: dict, path: Path):
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(6.9, 6.6))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.0, 1.0], hspace=0.32, wspace=0.32)
    angles = [a for a in ANGLE if a in c["angles"] and "steady NGF" in c["angles"][a]["runs"]]
    for k, angle in enumerate(angles):
        ax = fig.add_subplot(gs[0, k])
        panel_field(fig, ax, c["angles"][angle]["runs"]["steady NGF"])
        ax.set_title(rf"steady NGF, $\theta = {angle}^\circ$")
        panel_letter(ax, "ab"[k])
    ax_lin, ax_log = fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])
    ax_lin.legend(handles=fig2_profile_panels(ax_lin, ax_log, c, angles), loc="lower right")
    panel_letter(ax_lin, "c")
    panel_letter(ax_log, "d")
    fig.text(0.5, 0.035, rf"$W = 19d$, $H = 20d$, grid ${c['spacing']:g}\,d$. " + ISOLINE_NOTE
             + r"; $v_{\rm wall} = v(x = d, z)$." + fig2_bar_note(c), ha="center", va="top",
             fontsize=8)
    save(fig, path)


def fig2_angle_figure(c: dict, angle: str, path: Path):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(9.0, 3.1),
                           gridspec_kw={"wspace": 0.38, "width_ratios": [1.3, 1.0, 1.0]})
    panel_field(fig, ax[0], c["angles"][angle]["runs"]["steady NGF"])
    ax[0].set_title(rf"steady NGF, $\theta = {angle}^\circ$")
    handles = fig2_profile_panels(ax[1], ax[2], c, [angle])
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=5,
               columnspacing=1.2)
    for a, letter in zip(ax, "abc"):
        panel_letter(a, letter)
    save(fig, path)


def plot_fig2(c: dict):
    fig2_figure(c, FIG / "fig2.png")
    for angle in c["angles"]:
        if "steady NGF" in c["angles"][angle]["runs"]:
            fig2_angle_figure(c, angle, FIG / f"fig2_theta{angle}.png")


def q_label(q: str, run: dict) -> str:
    th = run["scalars"]["control"]["theta_deg"]
    return rf"$Q^* = {q}$ ($\theta = {th:.2f}^\circ$)"


def flowing_depth(runs: dict) -> float:
    """Depth (a multiple of 10 d) over which every v_wall falls to 1 % of its surface value,
    deep enough to show every stick/slip boundary."""
    deepest = 0.0
    for run in runs.values():
        d = cutoff_depth(run["profiles"]["z"], run["profiles"]["v_wall"], 1e-2)
        deepest = max(deepest, d or run["H"], stick_depth(run) or 0.0)
    return min(10.0 * math.ceil(deepest / 10.0 + 1e-9), max(r["H"] for r in runs.values()))


LOG_CLIP = 1e-8
"""The semi-log v_wall panels end at this fraction of the largest v_wall: below it the tail is
straight (the same decay, decade after decade) and carries nothing new."""


def fig3_bar_note(runs: dict) -> str:
    """The caption's line on the bars, with v_max's largest relative GCI (too small to see);
    '' where no run has an estimate (``--quick``: 1 d has no coarser grid)."""
    rel = [((r.get("error_estimate") or {}).get("v_max") or {}).get("rel") for r in runs.values()]
    rel = [x for x in rel if x is not None]
    if not rel:
        return ""
    return ("\n" + r"Bars: grid-convergence index (the angle solved again on $2h$) of the "
            rf"stick/slip depth and of $v_{{\max}}$ in (d) (at most ${100 * max(rel):.2g}\,\%$)")


def fig3_figure(c: dict, path: Path):
    import matplotlib.pyplot as plt
    import matplotlib.ticker as mt
    runs = c["runs"]
    fig = plt.figure(figsize=(6.9, 6.4))
    gs = fig.add_gridspec(2, 6, height_ratios=[1.05, 1.0], hspace=0.36, wspace=1.4)
    shown = [q for q in (FIG3_TARGETS[0], FIG3_TARGETS[-1]) if q in runs]
    for k, q in enumerate(shown):
        ax = fig.add_subplot(gs[0, 3 * k:3 * k + 3])
        panel_field(fig, ax, runs[q])
        ax.set_title(q_label(q, runs[q]))
        panel_letter(ax, "ab"[k])
    # the paper's panel letters: (c) v_wall linear, (d) v_surf(x), (e) v_wall semi-log
    ax_lin, ax_surf, ax_log = (fig.add_subplot(gs[1, 2 * k:2 * k + 2]) for k in range(3))
    z_flow = flowing_depth(runs)
    for q, run in runs.items():
        col, ls, _ = Q_STYLE[q]
        est = run.get("error_estimate")
        bar = gci_abs(est, "stick_depth")
        draw_v_wall(ax_lin, run, False, col, ls, stick_bar=bar)
        draw_v_wall(ax_log, run, True, col, ls, stick_bar=bar)
        pr = run["profiles"]
        ax_surf.plot(pr["x"], pr["v_surf"], color=col, ls=ls, label=q_label(q, run))
        v_max = run["scalars"]["v_max"]
        ax_surf.errorbar([0.5 * run["W"]], [v_max], yerr=[gci_bar(est, "v_max", v_max)],
                         fmt="none", ecolor=col, elinewidth=0.8)     # within the line: no caps
    W, H = next(iter(runs.values()))["W"], next(iter(runs.values()))["H"]
    style_depth_axis(ax_lin, z_flow, False)
    ax_lin.set_xlim(left=0)
    v_top = max(float(np.max(r["profiles"]["v_wall"])) for r in runs.values())
    z_clip = max(cutoff_depth(r["profiles"]["z"], r["profiles"]["v_wall"], LOG_CLIP * v_top
                              / float(np.max(r["profiles"]["v_wall"]))) or H for r in runs.values())
    style_depth_axis(ax_log, min(H, 10.0 * math.ceil(z_clip / 10.0)), True)
    ax_log.set_xlim(LOG_CLIP * v_top, 2.0 * v_top)     # the decades that carry information
    ax_log.xaxis.set_major_locator(mt.LogLocator(numticks=6))
    ax_surf.set(xlabel=r"$x/d$", ylabel=r"$v_{\rm surf}/\sqrt{Gd}$", xlim=(0, W))
    ax_surf.set_ylim(bottom=0)
    ax_surf.set_xticks([0.0, 0.25 * W, 0.5 * W, 0.75 * W, W])      # walls, quarters, centre
    ax_surf.set_xticklabels(["0", "", f"{0.5 * W:g}", "", f"{W:g}"])
    handles = [proxy(color=Q_STYLE[q][0], ls=Q_STYLE[q][1], label=q_label(q, runs[q]))
               for q in runs]
    fig.legend(handles=handles + [stick_handle()], loc="lower center", ncol=3,
               bbox_to_anchor=(0.5, -0.005), columnspacing=1.2)
    for a, letter in zip((ax_lin, ax_surf, ax_log), "cde"):
        panel_letter(a, letter)
    fig.text(0.5, 0.0, rf"$W = 142d$, $H = 140d$, grid ${c['spacing']:g}\,d$, $\theta$ by "
             r"flow-rate control to the flow rate $Q^* = \frac{1}{W}\int v\,dx\,dz\,/\,"
             r"(d^2\sqrt{Gd})$." + "\n" + ISOLINE_NOTE + r"; (e) down to $10^{-8}$ of the "
             r"largest $v_{\rm wall}$." + fig3_bar_note(runs), ha="center", va="top", fontsize=8)
    fig.subplots_adjust(bottom=0.17, top=0.96, left=0.09, right=0.98)
    save(fig, path)


def plot_fig3(c: dict):
    if c["runs"]:
        fig3_figure(c, FIG / "fig3.png")


def tan_deg(th):
    return np.tan(np.radians(th))


def fig4_curves(c: dict, fig3: dict | None) -> list:
    """(label, Q', tan theta, v'_max, style, Q' bar or None, v'_max bar or None) for every
    curve of fig4. The NGF bars are grid-convergence indices (``ngfpetsc.error_estimate``):
    W = 19 at every angle (0.25 d with 0.5 and 1 d), the Fig. 3 runs (0.5 d with 1 d), and the
    W = 142, 1 d sweep's own at the Fig. 3 angles (their 1 d values,
    ``figrecords.coarse_point``). Each local-rheology curve on its grid (thin) and, where the
    cache has its coarse sweep, grid-corrected over the angles whose two grids are in the
    asymptotic range (``figrecords.corrected_local_sweep``), with Q''s GCI as the bar."""
    def cols(rows):
        return ([r["Q_prime"] for r in rows], tan_deg([r["theta_deg"] for r in rows]),
                [r["v_max_prime"] for r in rows])

    def bars(rows):
        return [[gci_bar(r.get("error_estimate"), k, r[k]) for r in rows]
                for k in ("Q_prime", "v_max_prime")]
    runs = list(fig3.values()) if fig3 else []
    tt = tan_deg([r["control"]["theta_deg"] for r in runs])
    w19, wide, note, extra = c["sweep_w19"], c["sweep_w142"], "", []
    if any(r.get("error_estimate") for r in runs):
        # the 1 d sweep's own bars, at its values for the fig. 3 angles (on the dashed curve)
        (q1, qe), (v1, ve) = (zip(*(coarse_point(r.get("error_estimate"), k, 142.0)
                                    for r in runs)) for k in ("Q_prime", "v_max_prime"))
        note = gci_note(q1, qe, v1, ve, word="error")
        note = note and note + " at the fig. 3 angles"
        extra = [(None, q1, tt, v1, dict(color="#D55E00", ls="none"), qe, ve)]
    out = [(r"NGF, $W = 19d$ ($0.25\,d$" + gci_note(*ngf_bar_values(w19, bars(w19))) + ")",
            *cols(w19), dict(color="#0072B2", ls="-"), *bars(w19)),
           (r"NGF, $W = 142d$ ($1\,d$" + note + ")", *cols(wide),
            dict(color="#D55E00", ls=(0, (5, 2))), None, None)] + extra
    if runs:
        out.append((r"NGF, $W = 142d$ ($0.5\,d$, fig. 3 runs"
                    + gci_note(*ngf_bar_values(runs, bars(runs))) + ")",
                    [r["Q_prime"] for r in runs], tt, [r["v_max_prime"] for r in runs],
                    dict(color="k", ls="none", marker="^", ms=5), *bars(runs)))
    return out + local_curves(c["local"], cols)


def ngf_bar_values(rows: list, errs: list) -> tuple:
    """(Q', its bars, v'_max, its bars) of rows and their ``bars``: ``gci_note``'s arguments."""
    return [r["Q_prime"] for r in rows], errs[0], [r["v_max_prime"] for r in rows], errs[1]


def local_curves(loc: dict, cols) -> list:
    """Fig. 4's local-rheology curves (``fig4_curves``' tuples)."""
    out = []
    for W, st in (("19", dict(color="#009E73", ls=(0, (1, 1.3)), lw=1.5)),
                  ("142", dict(color="#CC79A7", ls=(0, (5, 1.5, 1, 1.5)), lw=1.2))):
        if not loc[W]["rows"]:
            continue
        corrected = corrected_local_sweep(loc[W])
        rows = [r for r in (corrected or {}).get("rows", []) if r["corrected"]]
        if rows:
            thin = dict(st, lw=0.7, alpha=0.6)
            out.append((rf"local, $W = {W}d$, {LOCAL_CELLS} cells across", *cols(loc[W]["rows"]),
                        thin, None, None))
            out.append((rf"local, $W = {W}d$, grid-corrected ({LOCAL_CELLS}, "
                        rf"{LOCAL_CELLS // 2} cells; bar: GCI)", *cols(rows), st,
                        [r["Q_prime_gci"] for r in rows], None))
        else:
            out.append((rf"local, $W = {W}d$ (${loc[W]['spacing'][0]:.2g}\,d$, "
                        rf"{LOCAL_CELLS} cells across)", *cols(loc[W]["rows"]), st, None, None))
    return out


def largest_rel(values, bars) -> float | None:
    """The largest bar relative to its value (bars that are nan: none drawn), None if none."""
    rel = [e / x for e, x in zip(bars or [], values) if np.isfinite(e) and x]
    return max(rel) if rel else None


def gci_note(q, qerr, v, verr, word: str = "GCI") -> str:
    """'; GCI <= a % in Q', b % in v'_max' for a curve's bars (values q, v of Q' and v'_max
    with their bars; ``word`` names what the bars are), '' without bars."""
    rq, rv = largest_rel(q, qerr), largest_rel(v, verr)
    if rq is None:
        return ""
    note = rf"; {word} $\leq {100 * rq:.2g}\,\%$ in $Q'$"
    return note + (rf", ${100 * rv:.2g}\,\%$ in $v'_{{\max}}$" if rv is not None else "")


def fig4_figure(c: dict, fig3: dict | None, path: Path):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(6.9, 3.2), gridspec_kw={"wspace": 0.3})
    for label, qp, tt, vm, st, qerr, verr in fig4_curves(c, fig3):
        ax[0].plot(qp, tt, label=label or "_", **st)
        ax[1].plot(qp, vm, label=label or "_", **st)
        if qerr is not None:    # NGF bars without caps: mostly narrower than the line
            caps = 0.0 if label is None or label.startswith("NGF") else 2.0
            for a, y, yerr in ((ax[0], tt, None), (ax[1], vm, verr)):
                a.errorbar(qp, y, xerr=qerr, yerr=yerr, fmt="none", ecolor=st["color"],
                           elinewidth=0.8, capsize=caps)
    ax[0].set_xscale("log")
    ax[1].set_xscale("log")
    ax[1].set_yscale("log")
    ax[0].set(xlabel=r"$Q' = Q^*/(W/d)^{5/2}$", ylabel=r"$\tan\theta$")
    ax[1].set(xlabel=r"$Q' = Q^*/(W/d)^{5/2}$",
              ylabel=r"$v'_{\max} = v_{\max}/(\sqrt{Gd}\,(W/d)^{3/2})$")
    for a, letter in zip(ax, "ab"):
        panel_letter(a, letter)
    handles, labels = ax[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, bbox_to_anchor=(0.5, -0.01),
               columnspacing=1.5)
    fig.subplots_adjust(bottom=0.36, top=0.93, left=0.09, right=0.98)
    save(fig, path)


def fig5_Q_panel(ax, c: dict, err: dict | None = None):
    """(a): h and lambda against Q'; ``err``: lambda's grid error at the angle the grid study
    solved (``figrecords.lambda_point_error``), drawn as a bar on the H = 60 curve."""
    rows, deep = c["sweep_w19"], c["sweep_w19_H60"]
    q = lambda rr: [r["Q_prime"] for r in rr]                    # noqa: E731
    for key, sym, col, ls in (("h_flow", "h", "#0072B2", "-"),
                              ("lambda", r"\lambda", "#D55E00", (0, (5, 2)))):
        y = [r[key] if r[key] is not None else np.nan for r in rows]
        bars = [gci_bar(r.get("error_estimate"), key, v) for r, v in zip(rows, y)]
        rel = largest_rel(y, bars)
        note = rf"; GCI $\leq {100 * rel:.2g}\,\%$" if rel is not None else ""
        ax.plot(q(rows), y, color=col, ls=ls, label=rf"${sym}/d$ ($H = 20d${note})")
        if rel is not None:     # the sweep's GCI at each angle (0.5 and 1 d again)
            ax.errorbar(q(rows), y, yerr=bars, fmt="none", ecolor=col, elinewidth=0.8)
    ax.plot(q(deep), [r["lambda"] or np.nan for r in deep], color="#009E73", ls=(0, (1, 1.3)),
            lw=1.5, label=r"$\lambda/d$ ($H = 60d$, $0.5\,d$)")
    if err:     # the 0.5 d value's distance from its Richardson limit (lambda_grid.json)
        ax.errorbar([err["Q_prime"]], [err["lambda"]], yerr=[err["abs"]], fmt="none",
                    ecolor="#009E73", capsize=2.5, elinewidth=0.9,
                    label=rf"grid error at ${err['theta_deg']:g}^\circ$ ($0.5\,d$ vs. limit)")
    ax.set_xscale("log")
    ax.set(xlabel=r"$Q'$", ylabel=r"$h/d$, $\lambda/d$", ylim=(0, None))
    ax.legend(loc="upper left")
    ax.set_title(r"$W = 19d$, $0.25\,d$", fontsize=8)


def fig5_W_panel(ax, c: dict, rec: dict):
    import matplotlib.ticker as mt
    rows = c["lambda_vs_W"]["rows"]
    W = np.array(rec["W"])
    ww = np.geomspace(W.min() * 0.9, W.max() * 1.1, 50)
    if "fit_exponent" in rec:
        p, e = rec["fit_exponent"], rec["fit_exponent_stderr"]
        ax.plot(ww, math.exp(rec["fit_log_prefactor"]) * ww**p, color="k", ls="-", lw=0.9,
                label=rf"fit $\propto W^{{{p:.2f} \pm {e:.2f}}}$")
    if "quarter_power_fit" in rec:
        qf = rec["quarter_power_fit"]
        ax.plot(ww, qf["prefactor"] * ww**0.25, color="k", ls=(0, (5, 2.5)), lw=0.9,
                label=rf"${qf['prefactor']:.2f}\,(W/d)^{{1/4}}$ (fitted prefactor)")
    err = rec.get("grid_error")
    if err:     # the 1 d values' distance from their Richardson limit (lambda_grid.json)
        ax.errorbar(W, rec["lambda"], yerr=err["abs"], fmt="o", color="#0072B2", ms=3.5,
                    capsize=2.5, elinewidth=0.9, label=r"$5d$ window; bar: $1\,d$ grid error")
    else:
        ax.plot(W, rec["lambda"], "o", color="#0072B2", ms=5, label=r"$5d$ window (default)")
    for L, mk in (("10", "s"), ("20", "^")):
        lam = [r["lambda_by_window"].get(L, np.nan) for r in rows]
        ax.plot(W, lam, mk, color="0.35", mfc="none", ms=4.5, label=rf"${L}d$ window")
    deep = rec.get("deep", {})
    if deep.get("lambda"):
        lam = [np.nan if v is None else v for v in deep["lambda"]]
        lo, hi = deep["decades"]
        label = ("decay at large depth\n"
                 + rf"($10^{{-{lo}}}$ to $10^{{-{hi}}}$ of $v_c(0)$)")
        if "exponent" in deep:
            label += rf", $\propto W^{{{deep['exponent']:.2f}}}$"
        ax.plot(W, lam, "D", color="#D55E00", mfc="none", ms=4.5, label=label)
    if "lambda_19_range" in rec:
        a, b = rec["lambda_19_range"]
        ax.annotate(rf"$\lambda(19d) = {a:.2f}$ to ${b:.2f}\,d$ by window", xy=(19.0, a),
                    xytext=(0.35, 0.06), textcoords="axes fraction", fontsize=7,
                    arrowprops=dict(arrowstyle="-", color="0.5", lw=0.6))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(mt.FixedLocator(W))
    ax.xaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(mt.NullFormatter())
    ax.yaxis.set_major_locator(mt.FixedLocator([1.5, 2, 3, 4, 5]))
    ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(mt.NullFormatter())
    ax.set(xlabel=r"$W/d$", ylabel=r"$\lambda/d$")
    ax.set_ylim(top=16.0)               # room for the legend above the points
    ax.legend(loc="upper left")
    ax.set_title(rf"NGF, $\theta = {c['lambda_vs_W']['theta_deg']:g}^\circ$, $1\,d$, "
                 r"$H = \max(60d, W)$", fontsize=8)


WIDTH_STYLE = ["-", (0, (5, 2)), (0, (5, 1.5, 1, 1.5)), (0, (1, 1.3)), (0, (8, 2, 1, 2, 1, 2))]
WIDTH_COLOR = ["#0072B2", "#009E73", "#E69F00", "#D55E00", "#CC79A7"]
TAIL_RANGE = (-6.0, 30.0)


def tail_curves(c: dict):
    """(W, z - z_top, ln(v_c / v_c(z_top)), window length, fit line or None) per width."""
    out = []
    for r, W in zip(c["lambda_vs_W"]["rows"], c["lambda_vs_W"]["W"]):
        z, vc = r["z"], r["v_center"]
        lo, hi = r["lambda_window"]
        keep = (vc > 0) & (z <= floor_margin_depth(r["H"]))
        lv0 = np.interp(lo, z[keep], np.log(vc[keep]))
        fit = window_fit(z, vc, (lo, hi))
        line = None
        if fit:
            zz = np.array([lo, hi])
            line = (zz - lo, fit[1] + fit[0] * zz - lv0)
        out.append((W, z[keep] - lo, np.log(vc[keep]) - lv0, hi - lo, line, z[keep], vc[keep]))
    return out


def fit_slope(line) -> float:
    (s0, s1), (l0, l1) = line
    return (l1 - l0) / (s1 - s0)


def fig5_tail_panels(ax_ln, ax_loc, c: dict):
    curves = tail_curves(c)
    for k, (W, s, lv, L, line, z, vc) in enumerate(curves):
        st = dict(color=WIDTH_COLOR[k], ls=WIDTH_STYLE[k], lw=1.1)
        ax_ln.plot(s, lv, label=rf"$W = {W:g}d$", **st)
        if line is not None:
            ax_ln.plot(*line, color="k", lw=0.7, ls="-", zorder=4)
        local = -1.0 / np.gradient(np.log(vc), z)
        ax_loc.plot(s, np.where(local > 0, local, np.nan), **st)
        if line is not None:                       # the fitted lambda over its window
            ax_loc.plot([0.0, L], [-1.0 / fit_slope(line)] * 2, color="k", lw=0.9, zorder=4)
    L = curves[0][3] if curves else 5.0
    for ax in (ax_ln, ax_loc):
        ax.axvspan(0.0, L, color="0.85", zorder=0, lw=0)
        ax.set_xlim(*TAIL_RANGE)
        ax.set_xlabel(r"$(z - z_{\rm top})/d$")
    ax_ln.text(0.5 * L, 1.0, "fit\nwindow", ha="center", va="top", fontsize=7,
               transform=ax_ln.get_xaxis_transform())
    ax_ln.set_ylim(-16, 4)
    ax_ln.set_ylabel(r"$\ln\,[v_{\rm center}(z)/v_{\rm center}(z_{\rm top})]$")
    ax_ln.legend(loc="lower left")
    ax_loc.set_ylim(0, 8)
    ax_loc.set_title(r"local decay length (styles as in (c)); black: fitted $\lambda$",
                     fontsize=8, loc="left")
    ax_loc.set_ylabel(r"$-(\mathrm{d}\ln v_{\rm center}/\mathrm{d}z)^{-1}/d$")
    ax_ln.plot([], [], color="k", lw=0.7, label="least-squares line")
    ax_ln.legend(loc="lower left")


def fig5_figure(c: dict, rec: dict, path: Path, rec_Q: dict | None = None):
    """``rec``: the record of lambda against W (panel b); ``rec_Q`` of lambda against Q'."""
    rec_Q = rec_Q or {}
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(6.9, 6.2), gridspec_kw={"hspace": 0.42, "wspace": 0.3})
    fig5_Q_panel(ax[0, 0], c, rec_Q.get("grid_error"))
    fig5_W_panel(ax[0, 1], c, rec)
    fig5_tail_panels(ax[1, 0], ax[1, 1], c)
    ax[1, 0].set_title(r"centre line, $\theta = 24^\circ$; $z_{\rm top}$: top of the creeping zone",
                       fontsize=8, loc="left")
    for a, letter in zip(ax.flat, "abcd"):
        panel_letter(a, letter)
    fig.subplots_adjust(top=0.95, bottom=0.08, left=0.09, right=0.98)
    save(fig, path)


def plot_fig45(c: dict, rec: dict):
    fig3 = load_cache("fig3")
    fig3_scalars = ({q: dict(r["scalars"], error_estimate=r.get("error_estimate"))
                     for q, r in fig3["runs"].items()} if fig3 else old_record().get("fig3", {}))
    fig3_scalars = {q: s for q, s in fig3_scalars.items() if "control" in s} or None
    fig4_figure(c, fig3_scalars, FIG / "fig4.png")
    fig5_figure(c, rec["lambda_vs_W"], FIG / "fig5.png", rec.get("lambda_vs_Q_W19_H60"))


def plot_group(group: str, c: dict, rec: dict):
    import matplotlib.pyplot as plt
    with plt.rc_context(STYLE):
        if group == "fig2":
            plot_fig2(c)
        elif group == "fig3":
            plot_fig3(c)
        else:
            plot_fig45(c, rec)
