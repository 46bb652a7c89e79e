"""Regenerate the paper's figures from scratch into docs/figures/ (one command).

    python runs/paper/figures.py [--only fig2,fig3,fig4,fig5] [--quick]

* fig2: W = 19, H = 20, 0.125 d, theta = 26.1 and 28.0 deg (``runs/paper/fig2_theta*.toml``):
  v contours of the steady form; v_wall(z) linear and semi-log for the steady form, the
  dynamic form (TS to 1000 t_0) and the local rheology (A = 0, ``local_eps`` = 1e-4, same
  grid; if it did not converge, the grid twice as coarse is tried and the label says so).
* fig3: W = 142, H = 140, 0.5 d (``--quick``: 1 d), Q* = 4.4, 15, 40 and 91 with theta found
  by flow-rate control (``runs/paper/fig3_w142_Q*.toml``): log10 v contours for 4.4 and 91,
  v_wall(z) and v_surf(x) for all four.
* fig4: tan(theta) against Q' and v'_max against Q' for W = 19 (0.25 d, H = 20, theta from 22
  to 30 deg) and W = 142 (1 d, H = 140, 21.75 to 26 deg), warm-started sweeps, with the four
  0.5 d flow-rate-controlled W = 142 runs of fig3 as markers; the largest differences between
  the two curves go to figures.json (``fig4_collapse``).
* fig5: h/d and lambda/d against Q' for W = 19 (the fig4 sweep, and lambda again with H = 60,
  where the floor is far from the fit window); lambda/d against W/d for W = 12, 19, 38, 71, 142
  at 1 d, 24 deg, H = max(60, W), with a fitted power law (and its standard error) and the
  W^(1/4) reference.

``--quick`` uses 0.25 d for fig2, 1 d for fig3 and three W = 142 angles for fig4. Progress and the total time are printed; the numbers behind
every figure go to ``docs/figures/figures.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FIG = ROOT / "docs" / "figures"
sys.path.insert(0, str(ROOT))


def savefig(fig, path: Path, dpi: int):
    from ngfpetsc.output import savefig as save_atomic
    save_atomic(fig, path, dpi)


def solve_scene(scene, X0=None):
    from ngfpetsc.output import collect
    from ngfpetsc.solver import solve
    sol = solve(scene, X0=X0, verbose=False)
    if not sol.converged:
        raise RuntimeError(f"{scene.name}: {sol.reason}")
    return sol, collect(sol)


def cutoff_depth(z, v_wall, ratio: float = 1e-6):
    """First depth where v_wall falls below ratio times its top value (None if it never does)."""
    below = np.flatnonzero(v_wall < ratio * v_wall[0])
    return float(z[below[0]]) if below.size else None


def fig2_comparisons(runs: dict) -> dict:
    """The numbers docs/validation.md quotes: steady against dynamic on v_wall, and the depths at
    which each model's v_wall drops below 1e-4 and 1e-6 of its surface value (the local
    cut-off; the regularised local law leaves a creep floor near 1e-6)."""
    out = {}
    st = runs.get("steady NGF")
    dyn = next((d for k, d in runs.items() if k.startswith("dynamic")), None)
    if st is not None and dyn is not None:
        a, b = st["profiles"]["v_wall"], dyn["profiles"]["v_wall"]
        out["dynamic_vs_steady_max_abs_diff_v_wall_over_max"] = float(np.max(np.abs(b - a)) / a.max())
        out["dynamic_vs_steady_Q_star_rel_diff"] = dyn["scalars"]["Q_star"] / st["scalars"]["Q_star"] - 1
    for k, d in runs.items():
        for ratio in (1e-4, 1e-6):   # 1e-4: above the local law's creep floor (about 1e-6)
            out[f"depth_v_wall_below_{ratio:.0e}_of_surface [{k}]"] = cutoff_depth(
                d["profiles"]["z"], d["profiles"]["v_wall"], ratio)
    return out


def fig2(quick: bool, record: dict):
    import matplotlib.pyplot as plt
    from ngfpetsc.scene import load_scene
    sp = 0.25 if quick else 0.125
    for angle in ("26.1", "28.0"):
        base = load_scene(ROOT / "runs" / "paper" / f"fig2_theta{angle}.toml",
                          [f"geometry.spacing={sp}"])
        runs = {}
        local = {"effects.rheology": "local", "material.A": None}
        for label, sets in (("steady NGF", {}),
                            ("dynamic NGF (1000 t_0)", {"effects.form": "dynamic"}),
                            (f"local rheology (eps = {base.effects.local_eps:g})", local)):
            t0 = time.perf_counter()
            try:
                sol, d = solve_scene(base.replace(**sets) if sets else base)
            except RuntimeError as exc:         # plot what converged, say what did not
                if not label.startswith("local"):
                    print(f"  fig2 theta = {angle}: {label}: not converged ({exc}); left out",
                          flush=True)
                    continue
                print(f"  fig2 theta = {angle}: {label}: not converged ({exc}); trying "
                      f"{2 * sp:g} d", flush=True)
                label += f", {2 * sp:g} d"
                try:
                    sol, d = solve_scene(base.replace(**dict(sets, **{"geometry.spacing": 2 * sp})))
                except RuntimeError as exc2:
                    print(f"  fig2 theta = {angle}: {label}: not converged ({exc2}); left out",
                          flush=True)
                    continue
            d["scalars"]["wall_time_s"] = round(time.perf_counter() - t0, 2)
            d["scalars"]["newton_total"] = int(sol.snes_its_total)
            runs[label] = d
            print(f"  fig2 theta = {angle}: {label}: Q* = {d['scalars']['Q_star']:.5g} "
                  f"({time.perf_counter() - t0:.1f} s)", flush=True)
        st = runs["steady NGF"]
        fig, ax = plt.subplots(1, 3, figsize=(13, 4.2))
        X, Z = np.meshgrid(st["x"], st["z"])
        cs = ax[0].contourf(X, Z, st["v"], levels=20, cmap="viridis")
        ax[0].contour(X, Z, st["v"], levels=10, colors="k", linewidths=0.4)
        ax[0].invert_yaxis()
        ax[0].set(xlabel="x / d", ylabel="z / d (depth)", title=f"steady NGF, v, theta = {angle} deg")
        fig.colorbar(cs, ax=ax[0])
        for label, d in runs.items():
            z, vw = d["profiles"]["z"], d["profiles"]["v_wall"]
            ax[1].plot(vw, z, label=label)
            ax[2].semilogx(np.where(vw > 0, vw, np.nan), z, label=label)
        for a in ax[1:]:
            a.invert_yaxis()
            a.set(xlabel="v_wall = v(x = 1 d) / sqrt(G d)", ylabel="z / d")
            a.legend(fontsize=8)
            a.grid(alpha=0.3)
        ax[2].set_xlim(left=1e-8)
        fig.tight_layout()
        savefig(fig, FIG / f"fig2_theta{angle}.png", 110)
        plt.close(fig)
        rec = {k: runs[k]["scalars"] for k in runs}
        rec["comparisons"] = fig2_comparisons(runs)
        record[f"fig2_theta{angle}"] = rec


FIG3_TARGETS = ("4.4", "15", "40", "91")


def fig3(quick: bool, record: dict):
    import matplotlib.pyplot as plt
    from ngfpetsc.flow_control import solve_flow_rate
    from ngfpetsc.output import collect
    from ngfpetsc.scene import load_scene
    sp = 1.0 if quick else 0.5
    runs = {}
    for q in FIG3_TARGETS:
        sc = load_scene(ROOT / "runs" / "paper" / f"fig3_w142_Q{q}.toml",
                        [f"geometry.spacing={sp}"])
        t0 = time.perf_counter()
        try:
            sol = solve_flow_rate(sc, verbose=True)
            if not sol.converged:
                raise RuntimeError(sol.reason)
        except Exception as exc:       # NoFlowError or a failed solve: plot the others
            print(f"  fig3 Q* = {q}: not reached ({exc}); left out", flush=True)
            continue
        d = collect(sol)
        d["scalars"]["control"] = {k: sol.control[k] for k in
                                   ("theta_deg", "iterations", "solves_on_scene_grid")}
        d["scalars"]["wall_time_s"] = time.perf_counter() - t0
        runs[q] = d
        print(f"  fig3 Q* = {q}: theta = {sol.control['theta_deg']:.4f} deg, "
              f"Q* = {d['scalars']['Q_star']:.6g}, {sol.control['iterations']} solves "
              f"({sol.control['solves_on_scene_grid']} on {sp:g} d), "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    if not runs:
        return
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    shown = [q for q in (FIG3_TARGETS[0], FIG3_TARGETS[-1]) if q in runs]
    for k, q in enumerate(shown):
        d = runs[q]
        X, Z = np.meshgrid(d["x"], d["z"])
        cs = ax[0, k].contourf(X, Z, np.log10(np.maximum(d["v"], 1e-30)), levels=24,
                               cmap="viridis")
        ax[0, k].invert_yaxis()
        th = d["scalars"]["control"]["theta_deg"]
        ax[0, k].set(xlabel="x / d", ylabel="z / d",
                     title=f"log10 v, Q* = {q} (theta = {th:.3f} deg)")
        fig.colorbar(cs, ax=ax[0, k])
    for q, d in runs.items():
        pr = d["profiles"]
        th = d["scalars"]["control"]["theta_deg"]
        ax[1, 0].semilogx(np.where(pr["v_wall"] > 0, pr["v_wall"], np.nan), pr["z"],
                          label=f"Q* = {q} ({th:.2f} deg)")
        ax[1, 1].plot(pr["x"], pr["v_surf"], label=f"Q* = {q}")
    ax[1, 0].invert_yaxis()
    ax[1, 0].set(xlabel="v_wall = v(x = 1 d)", ylabel="z / d")
    ax[1, 1].set(xlabel="x / d", ylabel="v_surf = v(x, 0)")
    for a in ax[1]:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.suptitle(f"W = 142 d, H = 140 d, {sp:g} d grid, flow-rate control")
    fig.tight_layout()
    savefig(fig, FIG / "fig3.png", 100)
    plt.close(fig)
    record["fig3"] = {q: d["scalars"] for q, d in runs.items()}


LAMBDA_WINDOWS = (5.0, 10.0, 20.0)


def power_fit(ws, ls) -> dict | None:
    """Least-squares l = exp(c) w^p over the points with l given (at least 3): the exponent p,
    its standard error, c, and the points used; None with fewer points."""
    pts = [(w, l) for w, l in zip(ws, ls) if l]
    if len(pts) < 3:
        return None
    w, lam = zip(*pts)
    (p, c), cov = np.polyfit(np.log(w), np.log(lam), 1, cov=True)
    return {"W": list(w), "lambda": list(lam), "exponent": float(p),
            "stderr": float(np.sqrt(cov[0, 0])), "log_prefactor": float(c)}


def lambda_by_window(d: dict, H: float) -> dict:
    """lambda fitted over [z_top, z_top + L] (L of LAMBDA_WINDOWS, floor margin kept), with
    z_top the top of the creeping zone (the start of the default window): how much the decay
    length depends on the window, i.e. how far the tail is from exponential."""
    lo = (d["scalars"].get("lambda_window") or [None])[0]
    if lo is None:
        return {}
    z, vc = d["profiles"]["z"], d["profiles"]["v_center"]
    floor = H - max(3.0, 0.1 * H)
    out = {}
    for L in LAMBDA_WINDOWS:
        sel = (z >= lo) & (z <= min(lo + L, floor)) & (vc > 0)
        if sel.sum() >= 3 and lo + L <= floor:
            out[f"{L:g}"] = float(-1.0 / np.polyfit(z[sel], np.log(vc[sel]), 1)[0])
    return out


def theta_sweep(W: float, spacing: float, thetas, H: float = 20.0):
    from ngfpetsc.scene import scene_from_dict
    rows, X = [], None
    for th in thetas:
        sc = scene_from_dict({"geometry": {"W": W, "H": H, "spacing": spacing},
                              "control": {"theta_deg": th}})
        t0 = time.perf_counter()
        sol, d = solve_scene(sc, X0=X)
        X = sol.X
        s = d["scalars"]
        rows.append({"theta_deg": th, **{k: s[k] for k in ("Q_star", "Q_prime", "v_max",
                                                            "v_max_prime", "h_flow", "lambda")},
                     "lambda_by_window": lambda_by_window(d, H)})
        print(f"  sweep W = {W:g}: theta = {th} -> Q* = {s['Q_star']:.4g}, lambda = {s['lambda']} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return rows


W19_THETAS = [30.0, 29.0, 28.0, 27.0, 26.0, 25.0, 24.0, 23.0, 22.5, 22.0]
W142_THETAS = [26.0, 25.0, 24.0, 23.5, 23.0, 22.5, 22.0, 21.75]


def collapse(a: list[dict], b: list[dict]) -> dict:
    """Largest differences between two Fig. 4 curves over their common range of Q'.

    tan(theta) and ln v'_max of curve b are interpolated linearly in ln Q' onto the points of
    curve a that lie inside b's range of Q'."""
    qa = np.log([r["Q_prime"] for r in a])
    qb = np.log([r["Q_prime"] for r in b])
    order = np.argsort(qb)
    inside = (qa >= qb.min()) & (qa <= qb.max())
    if not inside.any():
        return {}
    ta = np.tan(np.radians([r["theta_deg"] for r in a]))[inside]
    tb = np.interp(qa[inside], qb[order], np.tan(np.radians([r["theta_deg"] for r in b]))[order])
    va = np.log([r["v_max_prime"] for r in a])[inside]
    vb = np.interp(qa[inside], qb[order], np.log([r["v_max_prime"] for r in b])[order])
    return {"Q_prime_range": [float(np.exp(qa[inside].min())), float(np.exp(qa[inside].max()))],
            "points": int(inside.sum()),
            "max_abs_diff_tan_theta": float(np.max(np.abs(ta - tb))),
            "max_rel_diff_tan_theta": float(np.max(np.abs(ta / tb - 1))),
            "max_rel_diff_v_max_prime": float(np.max(np.abs(np.exp(va - vb) - 1)))}


def fig4_5(record: dict, quick: bool):
    import matplotlib.pyplot as plt
    rows = theta_sweep(19.0, 0.25, W19_THETAS)
    deep = theta_sweep(19.0, 0.5, W19_THETAS, H=60.0)       # lambda away from the floor
    wide = theta_sweep(142.0, 1.0, W142_THETAS[::3] if quick else W142_THETAS, H=140.0)
    record["sweep_w19"], record["sweep_w19_H60"], record["sweep_w142"] = rows, deep, wide
    record["fig4_collapse"] = collapse(rows, wide)
    fig3 = record.get("fig3")
    if fig3 is None:
        path = FIG / "figures.json"
        fig3 = json.loads(path.read_text()).get("fig3", {}) if path.exists() else {}
    fig3 = [v for v in fig3.values() if "control" in v]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for label, rr, style in (("W = 19, 0.25 d", rows, "o-"), ("W = 142, H = 140, 1 d", wide, "s-")):
        Qp = [r["Q_prime"] for r in rr]
        ax[0].semilogx(Qp, [math.tan(math.radians(r["theta_deg"])) for r in rr], style, label=label)
        ax[1].loglog(Qp, [r["v_max_prime"] for r in rr], style, label=label)
    if fig3:
        Qp = [r["Q_prime"] for r in fig3]
        ax[0].semilogx(Qp, [math.tan(math.radians(r["control"]["theta_deg"])) for r in fig3],
                       "k^", label="W = 142, 0.5 d (Fig. 3 runs)")
        ax[1].loglog(Qp, [r["v_max_prime"] for r in fig3], "k^", label="W = 142, 0.5 d (Fig. 3)")
    ax[0].set(xlabel="Q' = Q* / W^(5/2)", ylabel="tan(theta)")
    ax[1].set(xlabel="Q'", ylabel="v'_max = v_max / W^(3/2)")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.tight_layout()
    savefig(fig, FIG / "fig4.png", 110)
    plt.close(fig)
    # fig5 a: h and lambda against Q'
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].semilogx([r["Q_prime"] for r in rows], [r["h_flow"] for r in rows], "o-",
                   label="h / d (H = 20)")
    for label, rr, style in (("lambda / d (H = 20)", rows, "s--"), ("lambda / d (H = 60)", deep, "s-")):
        ax[0].semilogx([r["Q_prime"] for r in rr],
                       [r["lambda"] if r["lambda"] else np.nan for r in rr], style, label=label)
    lam = np.array([r["lambda"] for r in deep if r["lambda"]])
    record["lambda_vs_Q_W19_H60"] = {"mean": float(lam.mean()),
                                     "relative_spread": float((lam.max() - lam.min()) / lam.mean())}
    ax[0].set(xlabel="Q'", title="W = 19")
    # fig5 b: lambda against W
    widths = [12.0, 19.0, 38.0, 71.0, 142.0]
    lw, lw_rows = [], []
    for W in widths:          # H = max(60, W): every fit window lies well above the floor
        r = theta_sweep(W, 1.0, [24.0], H=max(60.0, W))[0]
        lw.append(r["lambda"])
        lw_rows.append(r)
    record["lambda_vs_W"] = {"W": widths, "lambda": lw, "theta_deg": 24.0, "spacing": 1.0,
                             "H": [max(60.0, w) for w in widths]}
    by_window = record["lambda_vs_W"]["by_window"] = {}
    for L in LAMBDA_WINDOWS:       # the exponent's dependence on the fit window
        fit = power_fit(widths, [r["lambda_by_window"].get(f"{L:g}") for r in lw_rows])
        if fit:
            by_window[f"{L:g}"] = {k: fit[k] for k in ("W", "lambda", "exponent", "stderr")}
    fit = power_fit(widths, lw)
    if fit:
        p, c = fit["exponent"], fit["log_prefactor"]
        record["lambda_vs_W"]["fit_exponent"] = p
        record["lambda_vs_W"]["fit_exponent_stderr"] = fit["stderr"]
        ww = np.geomspace(min(widths), max(widths), 50)
        ax[1].loglog(ww, np.exp(c) * ww**p, "-", label=f"fit: W^{p:.2f}")
        ax[1].loglog(ww, fit["lambda"][0] * (ww / fit["W"][0]) ** 0.25, "--", label="W^(1/4)")
    ax[1].loglog(widths, lw, "o", label="NGF, 24 deg, 1 d")
    ax[1].set(xlabel="W / d", ylabel="lambda / d")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.tight_layout()
    savefig(fig, FIG / "fig5.png", 110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="fig2,fig3,fig4,fig5")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    FIG.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    record: dict = {}
    todo = set(a.only.split(","))
    path = FIG / "figures.json"
    old = json.loads(path.read_text()) if path.exists() else {}

    timing = {"mode": "quick" if a.quick else "full", "ranks": 1}
    whole = todo >= {"fig2", "fig3", "fig4", "fig5"}
    # wall time per figure group (one process, this machine); a partial run (--only) keeps
    # the record of the last whole run and files its own times apart
    record["timing_s" if whole else "timing_s_partial"] = timing

    def save():                   # after every figure: a later failure keeps what was made
        from ngfpetsc.output import atomic_path
        old.update(record)        # --only keeps the numbers of the other figures
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(old, indent=2, default=float) + "\n")

    for name, make in (("fig2", lambda: fig2(a.quick, record)),
                       ("fig3", lambda: fig3(a.quick, record)),
                       ("fig4,fig5", lambda: fig4_5(record, a.quick))):
        if todo & set(name.split(",")):
            t1 = time.perf_counter()
            print(f"{name}: started", flush=True)
            make()
            timing[name] = round(time.perf_counter() - t1, 1)
            save()
            print(f"{name}: done in {time.perf_counter() - t1:.0f} s "
                  f"(total {time.perf_counter() - t0:.0f} s)", flush=True)
    if whole:
        timing["total"] = round(time.perf_counter() - t0, 1)
        save()
    print(f"figures written to {FIG} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    from ngfpetsc import interrupt
    interrupt.install()     # Ctrl-C stops at the next Newton step (the files written stay whole)
    try:
        main()
    except KeyboardInterrupt:
        print("figures: interrupted (Ctrl-C); the figures written so far are complete",
              file=sys.stderr)
        sys.exit(130)
