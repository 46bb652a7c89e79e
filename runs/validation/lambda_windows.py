"""The creep decay length lambda as a function of its fit window.

    python runs/validation/lambda_windows.py [--replot]
    mpiexec -n 2 python runs/validation/lambda_windows.py   # its 11 chains two at a time

The creeping tail is not a single exponential, so lambda = -1 / (slope of ln v against z)
depends on where it is fitted. This study fits it over a family of windows and reports, per
window, lambda at W = 19 across flow rates, lambda against W and its power-law exponent:

* solves: W = 12, 19, 38, 71, 142 at 24 deg, 1 d, H = max(60, W) (the Fig. 5 set); W = 19,
  H = 60, 0.5 d at 23 to 30 deg (Q* from about 0.4 to 27: flow-rate independence); and the
  earlier version's set, H = max(20, W) at 1 d, for its "z_top to the floor" window;
* profiles: the centre line v(W/2, z) and the wall profile v(1 d, z) (Jop et al. measured
  lambda at the wall);
* windows by velocity decades below the profile's top value v(0): [10^-a, 10^-(a+2)] for
  a = 2 ... 6 (from just below the flowing layer down to 1e-8), and the windows of fixed length
  L = 5, 10, 20 d below z_top (the top of the creeping zone, where the centre-line mu falls
  below mu_s; 5 d is ``ngfpetsc.quantities``' definition); every window stops
  max(3 d, H / 10) above the floor, whose v = 0 bends the tail;
* per window: lambda(W = 19, 24 deg), the spread of lambda over the W = 19 angles, and the
  least-squares exponent p of lambda ~ W^p with its standard error.

Writes ``runs/validation/results/lambda_windows.{json,md,png}`` and copies the figure to
``docs/figures/lambda_windows.png``.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from ngfpetsc.quantities import decade_window, floor_margin_depth
from results_io import OUT, ROOT, on_first_rank, run, write_results

WIDTHS = (12.0, 19.0, 38.0, 71.0, 142.0)
W19_THETAS = (23.0, 24.0, 25.0, 26.0, 27.0, 28.0, 29.0, 30.0)
DECADES = (2, 3, 4, 5, 6)
LENGTHS = (5.0, 10.0, 20.0)
PROFILES = ("center", "wall")


def solve(W, H, spacing, theta, X0=None, comm=None):
    from ngfpetsc.output import collect
    from ngfpetsc.quantities import interp_x
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.solver import solve as ngf_solve
    sc = scene_from_dict({"geometry": {"W": W, "H": H, "spacing": spacing},
                          "control": {"theta_deg": theta}})
    sol = ngf_solve(sc, X0=X0, verbose=False, comm=comm)
    if not sol.converged:
        raise RuntimeError(f"W = {W:g}, theta = {theta:g}: {sol.reason}")
    d = collect(sol)
    mu_c = interp_x(d["x"], d["mu"], 0.5 * W)
    creeping = np.flatnonzero(mu_c < sc.material.mu_s)
    return sol, {"W": W, "H": H, "spacing": spacing, "theta_deg": theta,
                 "Q_star": d["scalars"]["Q_star"], "z": d["z"],
                 "center": d["profiles"]["v_center"], "wall": d["profiles"]["v_wall"],
                 "z_top": float(d["z"][creeping[0]]) if creeping.size else None}


def fit(z, v, lo, hi) -> float | None:
    """lambda over [lo, hi] (``quantities.decay_length``: None under 3 points or 1 d)."""
    from ngfpetsc.quantities import decay_length
    return decay_length(z, v, (lo, hi))["lambda"]


def windows(run: dict, profile: str) -> dict:
    """name -> (lo, hi) of every window for one solution's profile."""
    z, v = run["z"], run[profile]
    floor = floor_margin_depth(run["H"])
    out = {}
    for a in DECADES:
        w = decade_window(z, v, a, a + 2, run["H"])
        if w is not None:
            out[f"1e-{a}..1e-{a + 2}"] = w
    if run["z_top"] is not None:
        for L in LENGTHS:
            if run["z_top"] + L <= floor:
                out[f"z_top+{L:g}"] = (run["z_top"], run["z_top"] + L)
    return out


def lambdas(run: dict) -> dict:
    return {p: {name: {"window": w, "lambda": fit(run["z"], run[p], *w)}
                for name, w in windows(run, p).items()} for p in PROFILES}


def power_fit(ws, ls):
    """``quantities.power_law_fit`` with the least-squares prefactor of W^(1/4) beside it."""
    from ngfpetsc.quantities import fixed_power_law_fit, power_law_fit
    fit_ = power_law_fit(ws, ls)
    if fit_ is None:
        return None
    quarter = fixed_power_law_fit(fit_["W"], fit_["lambda"])["log_prefactor"]
    return dict(fit_, points=len(fit_["W"]), quarter_log_prefactor=quarter)


def chain(item, comm=None) -> list[dict]:
    """One chain of ``study``: ("width", W, H) a cold solve at 24 deg, 1 d; ("angles",) the
    W = 19, H = 60, 0.5 d sweep, steep to shallow, warm-started. The runs, in order."""
    if item[0] == "width":
        _, W, H = item
        _, r = solve(W, H, 1.0, 24.0, comm=comm)
        print(f"W = {W:g}, H = {H:g}: Q* = {r['Q_star']:.4g}, z_top = {r['z_top']}", flush=True)
        return [r]
    runs, X = [], None
    for th in W19_THETAS[::-1]:
        sol, r = solve(19.0, 60.0, 0.5, th, X0=X, comm=comm)
        X = sol.start_state
        runs.append(r)
        print(f"W = 19, H = 60, theta = {th:g}: Q* = {r['Q_star']:.4g}", flush=True)
    return runs


def study() -> dict | None:
    """The solves as independent chains (``ngfpetsc.parallel.run_chains``: under
    ``mpiexec -n N`` N at a time, the same numbers); the analysis on rank 0 (None elsewhere)."""
    from ngfpetsc.parallel import run_chains
    t0 = time.perf_counter()
    widths = [("width", W, max(60.0, W)) for W in WIDTHS]
    old = [("width", W, max(20.0, W)) for W in WIDTHS]      # the earlier version's depths
    # the long angle chain last: with two groups (blocks of 6 and 5 chains) group 1 gets it
    # with the shallower old layers, group 0 the deeper widths
    n = len(WIDTHS)
    solved = run_chains(widths + old + [("angles",)], chain)
    if not on_first_rank():
        return None
    width_runs = [r[0] for r in solved[:n]]
    old_runs = [r[0] for r in solved[n:2 * n]]
    angle_runs = solved[2 * n]
    lam_w = [lambdas(r) for r in width_runs]
    lam_a = [lambdas(r) for r in angle_runs]
    names = sorted({n for lw in lam_w + lam_a for p in PROFILES for n in lw[p]},
                   key=lambda n: (n.startswith("z_top"), n))
    table = {}
    for p in PROFILES:
        for n in names:
            per_w = [lw[p].get(n, {}).get("lambda") for lw in lam_w]
            per_a = [la[p].get(n, {}).get("lambda") for la in lam_a]
            given = [x for x in per_a if x]
            table[f"{p} {n}"] = {
                "profile": p, "window": n, "lambda_by_W": per_w,
                "lambda_W19_by_theta": per_a,
                "W19_mean": float(np.mean(given)) if given else None,
                "W19_relative_spread": (float((max(given) - min(given)) / np.mean(given))
                                        if len(given) > 1 else None),
                "W19_angles": len(given),
                "fit": power_fit(WIDTHS, per_w)}
    # the earlier version's definition: from z_top down to the floor margin, H = max(20, W)
    old = []
    for r in old_runs:
        floor = floor_margin_depth(r["H"])
        old.append(fit(r["z"], r["center"], r["z_top"], floor) if r["z_top"] is not None else None)
    return {"widths": list(WIDTHS), "theta_W_deg": 24.0, "W19_thetas": list(W19_THETAS),
            "W19_Q_star": [r["Q_star"] for r in angle_runs],
            "table": table, "runs_W": [_profile_record(r) for r in width_runs],
            "earlier_definition": {"H": [r["H"] for r in old_runs], "lambda": old,
                                   "fit": power_fit(WIDTHS, old)},
            "time_s": round(time.perf_counter() - t0, 1)}


def _profile_record(r: dict) -> dict:
    return {k: (r[k].tolist() if isinstance(r[k], np.ndarray) else r[k]) for k in r}


def markdown(res: dict) -> str:
    def f(x, fmt=".2f"):
        return "" if x is None else format(x, fmt)
    lines = ["| profile | window | lambda at W = 12, 19, 38, 71, 142 (24 deg) | exponent p +- se "
             "| W = 19: mean over 23-30 deg (angles) | spread |", "|---|---|---|---|---|---|"]
    for row in res["table"].values():
        fit_ = row["fit"]
        p = f"{fit_['exponent']:.3f} +- {fit_['stderr']:.3f}" if fit_ else ""
        lines.append(f"| {row['profile']} | {row['window']} | "
                     + ", ".join(f(x) for x in row["lambda_by_W"]) + f" | {p} | "
                     f"{f(row['W19_mean'])} ({row['W19_angles']}) | "
                     f"{f(row['W19_relative_spread'], '.1%')} |")
    old = res["earlier_definition"]
    p = old["fit"]
    lines += ["", "Earlier version's definition (centre line, z_top down to the floor margin, "
              "H = max(20, W) = " + ", ".join(f"{h:g}" for h in old["H"]) + "): lambda = "
              + ", ".join(f(x) for x in old["lambda"])
              + (f", exponent {p['exponent']:.3f} +- {p['stderr']:.3f}" if p else "")]
    return "\n".join(lines) + "\n"


def figure(res: dict, path: Path):
    """(a) lambda against W per fit window, with each window's least-squares W^(1/4) line;
    (b) the centre-line tails at 24 deg with the default window shaded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.ticker import FixedLocator, NullLocator, ScalarFormatter
    from ngfpetsc.output import savefig
    from ngfpetsc.plotting import STYLE, panel_letter
    styles = ["o-", "s--", "^-.", "v:", "D-"]
    shown = [n for n in ("center 1e-2..1e-4", "center 1e-4..1e-6", "center 1e-6..1e-8",
                         "center z_top+5", "wall 1e-4..1e-6") if n in res["table"]]
    W = np.array(res["widths"])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 2, figsize=(7.4, 3.4))
        for k, name in enumerate(shown):
            row = res["table"][name]
            lam = np.array([np.nan if x is None else x for x in row["lambda_by_W"]])
            p = row["fit"]
            profile, window = name.split(" ", 1)
            label = (f"{'centre' if profile == 'center' else 'wall'}, "
                     + (r"$z_{top}$ to $z_{top} + 5d$" if window == "z_top+5" else
                        rf"$v$ from $10^{{-{window[3]}}}$ to $10^{{-{window[-1]}}}$")
                     + (rf": $W^{{{p['exponent']:.2f}}}$" if p else ""))
            ax[0].loglog(W, lam, styles[k % len(styles)], color=f"C{k}", label=label,
                         mfc="none")
            if p:
                ww = np.geomspace(W.min(), W.max(), 30)
                ax[0].loglog(ww, np.exp(p["quarter_log_prefactor"]) * ww**0.25, color=f"C{k}",
                             lw=0.6, alpha=0.7)
        for axis, ticks in ((ax[0].xaxis, W), (ax[0].yaxis, [1.5, 2, 3, 4, 5])):
            axis.set_major_locator(FixedLocator(ticks))
            axis.set_major_formatter(ScalarFormatter())
            axis.set_minor_locator(NullLocator())
        ax[0].set(xlabel="$W/d$", ylabel=r"$\lambda/d$")
        handles, labels = ax[0].get_legend_handles_labels()
        handles.append(Line2D([], [], color="0.4", lw=0.6))
        labels.append(r"least-squares $W^{1/4}$ of each")
        ax[0].legend(handles, labels, loc="upper left")
        panel_letter(ax[0], "a")
        for k, r in enumerate(res["runs_W"]):
            z, v = np.array(r["z"]), np.array(r["center"])
            ax[1].semilogy(z, np.where(v > 0, v / v[0], np.nan), styles[k % 5][1:] or "-",
                           color=f"C{k}", label=f"$W = {r['W']:g}d$")
            if r["z_top"] is not None:
                ax[1].axvspan(r["z_top"], r["z_top"] + 5.0, color=f"C{k}", alpha=0.12)
        ax[1].set(xlabel="$z/d$", ylabel=r"$v(W/2, z)/v(W/2, 0)$", ylim=(1e-14, 2))
        handles, labels = ax[1].get_legend_handles_labels()
        handles.append(Patch(color="0.5", alpha=0.25))
        labels.append(r"fit window $z_{top}$ to $z_{top} + 5d$")
        ax[1].legend(handles, labels, loc="upper right")
        ax[1].set_title(r"centre line, $24^\circ$, $1\,d$", loc="left", fontsize=8)
        panel_letter(ax[1], "b")
        fig.tight_layout()
        savefig(fig, path, 160)
        plt.close(fig)


def main():
    if "--replot" in sys.argv:           # redraw from the committed numbers, no solves
        res = json.loads((OUT / "lambda_windows.json").read_text())
        figure(res, OUT / "lambda_windows.png")
        shutil.copyfile(OUT / "lambda_windows.png",
                        ROOT / "docs" / "figures" / "lambda_windows.png")
        return
    res = study()
    if res is None:
        return
    write_results("lambda_windows", res, markdown(res), indent=1)
    figure(res, OUT / "lambda_windows.png")
    shutil.copyfile(OUT / "lambda_windows.png", ROOT / "docs" / "figures" / "lambda_windows.png")
    print(f"lambda_windows: {res['time_s']} s")


if __name__ == "__main__":
    run(main)
