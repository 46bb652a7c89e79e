"""The local rheology's regularisation study: does the result depend on eps as eps -> 0?

    python runs/paper/local_eps.py [--spacing 0.25] [--theta 28.0] [--eps 1.6e-3,...,5e-5]
    python runs/paper/local_eps.py --replot     # the figure again from the committed json

The local law (``effects.rheology = "local"``, A = 0) is solved with the smoothed kink
``s = ((mu - mu_s) + sqrt((mu - mu_s)^2 + eps^2)) / 2`` in the bulk and the smoothed Coulomb
wall law, viscous below the slip velocity 100 eps^2 (docs/model.md). Both change the solution
by O(eps^2), so the differences of Q* between successive eps (halved each time) should shrink
by 4. For each eps the script prints and writes Q*, v_max, the depth where v_wall falls below
1e-6 of its surface value, the difference from the next smaller eps and the observed order
``log2(d_k / d_{k+1})``; the last row's distance from the Richardson value (order 2) is the
regularisation error left at the smallest eps. Results go to ``runs/validation/results/
local_eps.{json,md}`` and the semi-log v_wall profiles to ``docs/figures/local_eps.png``.
W = 19, H = 20 (the Fig. 2 scene). About 4 min at 0.25 d.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

DEFAULT_EPS = (1.6e-3, 8e-4, 4e-4, 2e-4, 1e-4, 5e-5)


OUT = ROOT / "runs" / "validation" / "results"
FIGURE = ROOT / "docs" / "figures" / "local_eps.png"


def solve_all(spacing: float, theta: float, eps_list: list[float]) -> list[dict]:
    """One solve per eps (largest first): a row each, with the v_wall profile."""
    from figrecords import cutoff_depth
    from ngfpetsc.scene import load_scene
    from ngfpetsc.studies import solve_and_collect
    rows = []
    for k, eps in enumerate(eps_list):
        sc = load_scene(ROOT / "runs" / "paper" / "fig2_theta28.0.toml",
                        ["effects.rheology=local", f"geometry.spacing={spacing}",
                         f"control.theta_deg={theta}", f"effects.local_eps={eps}"])
        r = solve_and_collect(sc, require=False)
        sol, d = r.solution, r.data
        row = {"eps": eps, "converged": sol.converged, "newton_its": sol.snes_its_total,
               "time_s": r.seconds}
        if sol.converged:
            z, vw = d["profiles"]["z"], d["profiles"]["v_wall"]
            row.update(Q_star=d["scalars"]["Q_star"], v_max=d["scalars"]["v_max"],
                       cutoff_depth_1e6=cutoff_depth(z, vw), min_g=d["bounds"]["min_g"],
                       z=[float(x) for x in z], v_wall=[float(x) for x in vw])
        rows.append(row)
        print(f"  eps {k + 1}/{len(eps_list)} = {eps:.3g}: "
              + (f"Q* = {row['Q_star']:.7f}, cut-off {row['cutoff_depth_1e6']} d, "
                 if sol.converged else f"NOT CONVERGED ({sol.reason}), ")
              + f"{row['newton_its']} Newton its, {row['time_s']:.1f} s", flush=True)
    return rows


def summarize(rows: list[dict], spacing: float, theta: float, seconds: float) -> dict:
    """Differences to the next eps, observed orders, the Richardson value at eps = 0."""
    ok = [r for r in rows if r["converged"]]
    for a, b in zip(ok, ok[1:]):
        a["dQ_to_next"] = a["Q_star"] - b["Q_star"]
    for a, b in zip(ok, ok[1:]):
        if "dQ_to_next" in b and b["dQ_to_next"] != 0:
            a["observed_order"] = math.log(abs(a["dQ_to_next"] / b["dQ_to_next"])) \
                / math.log(a["eps"] / b["eps"])
    summary = {"spacing": spacing, "theta_deg": theta, "rows": rows, "total_time_s": seconds}
    if len(ok) >= 2:
        e1, e2 = ok[-2]["eps"], ok[-1]["eps"]
        q1, q2 = ok[-2]["Q_star"], ok[-1]["Q_star"]
        q0 = q2 + (q2 - q1) * e2**2 / (e1**2 - e2**2)       # Richardson, order 2 in eps
        summary["Q_star_extrapolated"] = q0
        summary["regularisation_error_at_smallest_eps"] = abs(q2 - q0) / abs(q0)
    return summary


def markdown(summary: dict) -> str:
    lines = ["| eps | Q* | Q*(eps) - Q*(next eps) | observed order | cut-off depth (1e-6) | "
             "Newton its | time (s) |", "|---|---|---|---|---|---|---|"]
    for r in summary["rows"]:
        if not r["converged"]:
            lines.append(f"| {r['eps']:.3g} | not converged | | | | {r['newton_its']} | "
                         f"{r['time_s']:.1f} |")
            continue
        lines.append(f"| {r['eps']:.3g} | {r['Q_star']:.7f} | "
                     f"{r.get('dQ_to_next', float('nan')):.3e} | "
                     f"{r.get('observed_order', float('nan')):.2f} | {r['cutoff_depth_1e6']} | "
                     f"{r['newton_its']} | {r['time_s']:.1f} |")
    return "\n".join(lines) + "\n"


def figure(summary: dict, path: Path):
    """(a) the semi-log v_wall profiles per eps, (b) the change of Q* per halving of eps
    against eps with the slope-2 line of an O(eps^2) regularisation."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ngfpetsc.output import savefig
    from ngfpetsc.plotting import STYLE, panel_letter
    ok = [r for r in summary["rows"] if r["converged"]]
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 2, figsize=(7.2, 3.0))
        for r in ok:
            vw = np.array(r["v_wall"])
            ax[0].semilogx(np.where(vw > 0, vw, np.nan), r["z"],
                           label=rf"$\varepsilon = {r['eps']:.3g}$")
        ax[0].invert_yaxis()
        ax[0].set(xlabel=r"$v_{\rm wall}/\sqrt{Gd}$", ylabel=r"$z/d$")
        ax[0].set_xlim(left=1e-10)
        ax[0].legend(loc="lower left")
        ax[0].set_title(rf"local rheology, $W = 19d$, ${summary['spacing']:g}\,d$, "
                        rf"${summary['theta_deg']:g}^\circ$", fontsize=8)
        panel_letter(ax[0], "a")
        pairs = [(r["eps"], abs(r["dQ_to_next"])) for r in ok if "dQ_to_next" in r]
        if pairs:
            e, dq = np.array(pairs).T
            ax[1].loglog(e, dq, "o-", mfc="none",
                         label=r"$|Q^*(\varepsilon) - Q^*(\varepsilon/2)|$")
            ax[1].loglog(e, dq[-1] * (e / e[-1])**2, "k--", lw=0.8,
                         label=r"$\propto \varepsilon^2$")
            ax[1].set(xlabel=r"$\varepsilon$", ylabel=r"change of $Q^*$")
            from matplotlib.ticker import NullFormatter
            ax[1].xaxis.set_minor_formatter(NullFormatter())
            ax[1].legend(loc="upper left")
            panel_letter(ax[1], "b")
        fig.tight_layout()
        savefig(fig, path)
        plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spacing", type=float, default=0.25, help="grid spacing in d (0.25)")
    ap.add_argument("--theta", type=float, default=28.0, help="inclination in deg (28)")
    ap.add_argument("--eps", default=",".join(f"{e:g}" for e in DEFAULT_EPS),
                    help="comma-separated local_eps values, halved from one to the next")
    ap.add_argument("--replot", action="store_true",
                    help="redraw the figure from runs/validation/results/local_eps.json")
    args = ap.parse_args(argv)
    if args.replot:
        figure(json.loads((OUT / "local_eps.json").read_text()), FIGURE)
        return
    from ngfpetsc.output import write_json_and_markdown
    t_all = time.perf_counter()
    rows = solve_all(args.spacing, args.theta,
                     sorted((float(e) for e in args.eps.split(",")), reverse=True))
    summary = summarize(rows, args.spacing, args.theta, time.perf_counter() - t_all)
    md = markdown(summary)
    write_json_and_markdown(OUT, "local_eps", summary, md, indent=2)
    print(md)
    if "Q_star_extrapolated" in summary:
        print(f"Q* extrapolated to eps = 0: {summary['Q_star_extrapolated']:.7f}; the smallest eps "
              f"is {summary['regularisation_error_at_smallest_eps']:.2e} from it (relative)")
    figure(summary, FIGURE)
    print(f"total {summary['total_time_s']:.0f} s")


if __name__ == "__main__":
    from ngfpetsc import interrupt
    interrupt.run_script(main, "nothing written")
