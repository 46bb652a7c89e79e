"""Why the first Newton steps of a stage are short: the start and its exact Newton step.

    python runs/bench/refine_start.py [--coarse 0.5 --fine 0.25 --cold 1] [--theta 22.94]
        # -> runs/bench/results/refine_start.{json,md}   (about 2 min)
        #    (with --theta: refine_start_theta<deg>.{json,md}, the scene at that angle)

W = 142, H = 140, 23.7 deg (``runs/paper/fig3_w142_theta23.7.toml``), two starts:

* refined: the nodal solution on the coarse spacing interpolated to the fine grid exactly as
  the grid sequence does (``sequencing.prolong`` + ``guess.make_feasible``, the fine stage's
  nodal equations);
* cold: the column guess (``guess.initial_guess``) on the ``--cold`` spacing.

and, for the cold start, the first iterations of pseudo-transient continuation (what the
solver falls back to there): after k iterations from the guess, the rows with pointwise error
above 0.5 by depth band, and ln g at the deepest node of the centre line. The guess floors g
at 1e-12 max g below about 85 d; the solution's tail lies far below that floor. In ln g, with
the fluidity equation linear in g, a Newton step moves a node towards the linear prediction
g_lin as ln g + (g_lin - g) / g, which is never less than ln g - 1 (for g_lin > 0): a floor
above the solution comes down by at most a factor e per iteration.

For each start, by depth band: the rows whose pointwise error (|F_i| over the sum of |terms|
of the row) exceeds 0.1, each band's share of the unscaled ||F||^2, the largest |delta ell| and
|delta ln g| of the full Newton step, and how many nodes the step puts at mu >= mu_2 at step
lengths 1, 1/2, ..., 1/16, and at which depths. The pre-check (``linesearch.MeritLineSearch``)
halves a step until no node has mu >= mu_2, for the whole grid at once.

The Newton step is the exact solution of the row-scaled system (D J) s = D F, D = 1 / (sum of
|J_ij| of each row), by SuperLU. The unscaled system is also solved, for its largest |delta
ln g| only: its rows span 1e-23 to 1e3 (the fluidity rows scale with g), SuperLU's partial
pivoting then loses the tail rows to round-off, and that "step" (ln g changed by up to 1e10
in the tail) is an artefact, not the Newton step. (An earlier version of this study reported
it as the tail's Jacobian being nearly singular; the scaled solve shows it is not.)
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
BANDS = [(0.0, 2.0), (2.0, 10.0), (10.0, 30.0), (30.0, 60.0), (60.0, 80.0), (80.0, 100.0),
         (100.0, 1e9)]
ALPHAS = (1.0, 0.5, 0.25, 0.125, 0.0625)


def band_name(a: float, b: float) -> str:
    return f"z >= {a:g} d" if b > 1e8 else f"{a:g} <= z < {b:g} d"


def step_study(problem, X) -> dict:
    """The start X of ``problem`` and its exact Newton step, by depth band (module docstring)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    grid = problem.grid
    p, _ = problem.evaluate(X)
    err = problem.row_errors(p)
    R = p.owned_rows(p.R)
    ny, nx = err.shape[:2]
    z = grid.z[:ny]
    in_band = [(z >= a) & (z < b) for a, b in BANDS]
    total = float(np.sum(R ** 2))
    J = grid.da.createMatrix()
    problem.jacobian(None, X, J, J)
    ai, aj, av = J.getValuesCSR()
    A = sp.csr_matrix((av, aj, ai))
    F = X.duplicate()
    problem.residual(None, X, F)
    f = F.getArray().copy()
    D = 1.0 / np.asarray(abs(A).sum(axis=1)).ravel()
    t = time.perf_counter()
    step = spl.spsolve((sp.diags(D) @ A).tocsc(), D * f)
    t_lu = time.perf_counter() - t
    rel_res = float(np.linalg.norm(D * (A @ step - f)) / np.linalg.norm(D * f))
    unscaled = spl.spsolve(A.tocsc(), f).reshape(ny, nx, 2)
    step = step.reshape(ny, nx, 2)
    trials = []
    for alpha in ALPHAS:
        T = X.copy()
        T.getArray()[:] = X.getArray() - alpha * step.ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (problem.patch(T).mu / problem.material.mu_2).reshape(ny, nx)
        rows = np.nonzero(~(ratio < 1.0))[0]
        trials.append({"alpha": alpha, "nodes_mu_ge_mu2": int(rows.size),
                       "by_band": [int(np.sum(m[rows])) for m in in_band]})
    bands = []
    for (a, b), m in zip(BANDS, in_band):
        bands.append({"band": band_name(a, b),
                      "v_rows_err_gt_0.1": int(np.sum(err[m, :, 0] > 0.1)),
                      "g_rows_err_gt_0.1": int(np.sum(err[m, :, 1] > 0.1)),
                      "share_of_F2_v": round(float(np.sum(R[m, :, 0] ** 2)) / total, 4),
                      "share_of_F2_g": round(float(np.sum(R[m, :, 1] ** 2)) / total, 6),
                      "max_abs_dell": float(np.abs(step[m, :, 0]).max()),
                      "max_abs_dlng": float(np.abs(step[m, :, 1]).max()),
                      "max_abs_dlng_unscaled_lu": float(np.abs(unscaled[m, :, 1]).max())})
    return {"unknowns": X.getSize(), "pointwise_error": float(err.max()),
            "norm_F": float(np.sqrt(total)), "scaled_relative_residual": rel_res,
            "bands": bands, "trials": trials, "lu_s": round(t_lu, 2)}


PTC_ITERATIONS = (0, 4, 8, 12, 16, 20, 24)


def ptc_trace(problem) -> list[dict]:
    """Rows with pointwise error > 0.5 by band, and ln g at the deepest centre node, after k
    PTC iterations from the column guess (``PTC_ITERATIONS``)."""
    from ngfpetsc import config
    from ngfpetsc.grid import G
    from ngfpetsc.guess import initial_guess
    from ngfpetsc.newton import Run
    from ngfpetsc.strategy import Strategy

    strategy = Strategy(config.read(problem.scene.solver))
    z = problem.grid.z
    out = []
    for k in PTC_ITERATIONS:
        X = initial_guess(problem)
        if k:
            strategy.solve_phase(problem, X, False, Run(phase="ptc", max_it=k))
        p, _ = problem.evaluate(X)
        err = problem.row_errors(p)
        ny = err.shape[0]
        bad = [[int(np.sum(err[(z[:ny] >= a) & (z[:ny] < b), :, f] > 0.5)) for a, b in BANDS]
               for f in (0, 1)]
        lng = X.getArray().reshape(err.shape)[-1, -1, G]
        out.append({"k": k, "v_rows_err_gt_0.5": bad[0], "g_rows_err_gt_0.5": bad[1],
                    "ln_g_deepest_centre": float(lng), "pointwise_error": float(err.max())})
        X.destroy()
    return out


def study(coarse: float, fine: float, cold: float, theta: float | None = None) -> dict:
    from petsc4py import PETSc
    from ngfpetsc.guess import initial_guess, make_feasible
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.scene import load_scene
    from ngfpetsc.sequencing import prolong
    from ngfpetsc.solver import scene_grid, solve, start_scene

    angle = [] if theta is None else [f"control.theta_deg={theta}"]

    def problem_on(spacing):
        scene = start_scene(load_scene(SCENE, [f"geometry.spacing={spacing}"] + angle))
        g = scene.geometry
        return HeapFlowProblem(scene, scene_grid(scene, g.H, g.dx, g.dz, PETSc.COMM_WORLD))

    sol = solve(load_scene(SCENE, [f"geometry.spacing={coarse}"] + angle), verbose=False)
    Xc = sol.nodal_X if sol.nodal_X is not None else sol.X
    fine_pb = problem_on(fine)
    refined = step_study(fine_pb, make_feasible(fine_pb, prolong(sol.grid, Xc, fine_pb.grid)))
    cold_pb = problem_on(cold)
    return {"coarse": coarse, "fine": fine, "cold": cold,
            "refined": refined, "cold_start": step_study(cold_pb, initial_guess(cold_pb)),
            "cold_ptc": ptc_trace(cold_pb)}


def section(title: str, r: dict) -> list[str]:
    md = [f"## {title}", "",
          f"{r['unknowns']} unknowns; pointwise error {r['pointwise_error']:.3g}, ||F|| "
          f"{r['norm_F']:.3g}; the scaled solve's relative residual "
          f"{r['scaled_relative_residual']:.1e}.", "",
          "| depth band | v rows with error > 0.1 | g rows with error > 0.1 | share of ||F||^2 "
          "(v rows) | share (g rows) | max abs(delta ell) | max abs(delta ln g) | "
          "max abs(delta ln g), unscaled LU (round-off) |",
          "|---|---|---|---|---|---|---|---|"]
    md += [f"| {b['band']} | {b['v_rows_err_gt_0.1']} | {b['g_rows_err_gt_0.1']} | "
           f"{b['share_of_F2_v']:.3f} | {b['share_of_F2_g']:.2e} | {b['max_abs_dell']:.3g} | "
           f"{b['max_abs_dlng']:.3g} | {b['max_abs_dlng_unscaled_lu']:.3g} |"
           for b in r["bands"]]
    md += ["", "| step length | nodes at mu >= mu_2 | " +
           " | ".join(band_name(a, b) for a, b in BANDS) + " |",
           "|---|---|" + "---|" * len(BANDS)]
    md += [f"| {t['alpha']:g} | {t['nodes_mu_ge_mu2']} | " +
           " | ".join(str(n) for n in t["by_band"]) + " |" for t in r["trials"]]
    return md + [""]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--coarse", type=float, default=0.5)
    ap.add_argument("--fine", type=float, default=0.25)
    ap.add_argument("--cold", type=float, default=1.0)
    ap.add_argument("--theta", type=float, default=None, help="the angle (default the scene's)")
    args = ap.parse_args(argv)
    r = study(args.coarse, args.fine, args.cold, args.theta)
    name = "refine_start" if args.theta is None else f"refine_start_theta{args.theta:g}"
    angle = 23.7 if args.theta is None else args.theta
    from ngfpetsc.output import atomic_path
    with atomic_path(RESULTS / f"{name}.json") as tmp:
        tmp.write_text(json.dumps(r, indent=1) + "\n")
    cmd = "python runs/bench/refine_start.py" + \
        ("" if args.theta is None else f" --coarse {args.coarse:g} --fine {args.fine:g} "
                                       f"--theta {args.theta:g}")
    md = [f"W = 142, H = 140, {angle:g} deg: the exact Newton step (row-scaled LU) of two starts "
          f"(`{cmd}`).", ""]
    md += section(f"Refined: the {r['coarse']:g} d nodal solution interpolated to "
                  f"{r['fine']:g} d", r["refined"])
    md += section(f"Cold: the column guess on {r['cold']:g} d", r["cold_start"])
    md += [f"## Cold: pseudo-transient continuation from the column guess on {r['cold']:g} d",
           "", "Rows with pointwise error > 0.5 (v rows / g rows) by depth band after k PTC "
           "iterations, and ln g at the deepest node of the centre line.", "",
           "| k | pointwise error | " + " | ".join(band_name(a, b) for a, b in BANDS) +
           " | ln g at (W/2, H - dz/2) |", "|---|---|" + "---|" * (len(BANDS) + 1)]
    md += [f"| {t['k']} | {t['pointwise_error']:.3g} | " +
           " | ".join(f"{a} / {b}" for a, b in zip(t["v_rows_err_gt_0.5"],
                                                   t["g_rows_err_gt_0.5"])) +
           f" | {t['ln_g_deepest_centre']:.2f} |" for t in r["cold_ptc"]]
    text = "\n".join(md) + "\n"
    with atomic_path(RESULTS / f"{name}.md") as tmp:
        tmp.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
