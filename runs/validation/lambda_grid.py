"""lambda against W with its grid error: the exponent on 1, 0.5 and 0.25 d and extrapolated.

    python runs/validation/lambda_grid.py       # about 3 min, one job at a time
    mpiexec -n 2 python runs/validation/lambda_grid.py   # the 15 solves two at a time

The paper's claim "lambda grows roughly like W^(1/4)" was checked on 1 d grids, where lambda
itself carries a grid error of 6 to 10 % (`runs/accuracy/results/w142.md`). Here the Fig. 5
set (W = 12, 19, 38, 71, 142 at 24 deg, H = max(60, W)) is solved on 1, 0.5 and 0.25 d, and
lambda is fitted with ngfpetsc's own window (the centre line, 5 d below z_top,
``quantities.decay_length``). Per width: lambda on each grid and its Richardson limit from
the two finest grids with the observed order of the three (Roache's GCI rule of
``ngfpetsc.error_estimate``: the observed order where the three converge monotonically with
0.5 <= p <= 4, else the design order 2). Then the exponent p of lambda ~ W^p (least squares in
logs, with its standard error) on each grid and on the limits. Writes
``runs/validation/results/lambda_grid.{json,md}``.
"""
from __future__ import annotations

import math

import numpy as np

from results_io import on_first_rank, run, write_results

WIDTHS = (12.0, 19.0, 38.0, 71.0, 142.0)
SPACINGS = (1.0, 0.5, 0.25)
THETA = 24.0


def lam(case, comm=None):
    """lambda and what goes with it for one (W, spacing), a cold solve on ``comm``."""
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.studies import solve_and_collect
    W, spacing = case
    sc = scene_from_dict({"geometry": {"W": W, "H": max(60.0, W), "spacing": spacing},
                          "effects": {"mu_w": 0.32}, "control": {"theta_deg": THETA}})
    r = solve_and_collect(sc, comm=comm)
    s, sol = r.scalars, r.solution
    return {"lambda": s["lambda"], "window": s["lambda_window"], "Q_star": s["Q_star"],
            "newton": sol.snes_its_total, "wall_time_s": round(sol.wall_time_s, 2)}


def limit(values: list[float]) -> dict:
    """Richardson limit of values on 1, 0.5, 0.25 d, with the order rule and the GCI of
    ``ngfpetsc.error_estimate.richardson`` (the 0.25 d value's error band)."""
    from ngfpetsc.error_estimate import richardson
    f1, f2, f3 = values
    gci = richardson([f3, f2, f1], design=2.0)
    order = gci["order"]
    ext = f3 + (f3 - f2) / (2.0**order - 1.0)
    return {"limit": ext, "order": order, "order_source": gci["order_source"],
            "gci_0.25d": gci["abs"], "error_of_1d": f1 / ext - 1.0,
            "error_of_0.5d": f2 / ext - 1.0, "error_of_0.25d": f3 / ext - 1.0}


def exponent(ws, ls) -> dict:
    (p, c), cov = np.polyfit(np.log(ws), np.log(ls), 1, cov=True)
    return {"exponent": float(p), "stderr": float(math.sqrt(cov[0, 0])),
            "prefactor": float(math.exp(c))}


def main():
    """The 15 solves are independent: under ``mpiexec -n N`` N at a time
    (``ngfpetsc.parallel.run_chains``, chains of one solve), rank 0 writes."""
    from ngfpetsc.parallel import run_chains
    cases = [(W, sp) for W in WIDTHS for sp in SPACINGS]
    solved = dict(zip(cases, run_chains(cases, lam)))
    if not on_first_rank():
        return
    rows = []
    for W in WIDTHS:
        row = {"W": W, "H": max(60.0, W)}
        for sp in SPACINGS:
            row[f"{sp:g}"] = solved[(W, sp)]
            print(f"W = {W:g}, {sp:g} d: lambda = {row[f'{sp:g}']['lambda']:.5f}", flush=True)
        row["richardson"] = limit([row[f"{sp:g}"]["lambda"] for sp in SPACINGS])
        rows.append(row)
    fits = {f"{sp:g} d": exponent(WIDTHS, [r[f"{sp:g}"]["lambda"] for r in rows])
            for sp in SPACINGS}
    fits["Richardson limit"] = exponent(WIDTHS, [r["richardson"]["limit"] for r in rows])
    md = ["# lambda against W with its grid error", "",
          f"`python runs/validation/lambda_grid.py`: W = 12 to 142 at {THETA:g} deg, "
          "H = max(60, W), lambda from the centre line 5 d below z_top (ngfpetsc's window), on "
          "1, 0.5 and 0.25 d, and its Richardson limit (order observed from the three, else 2).",
          "", "| W | lambda 1 d | 0.5 d | 0.25 d | limit | order | error of 1 d | error of 0.5 d |",
          "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ri = r["richardson"]
        md.append(f"| {r['W']:g} | {r['1']['lambda']:.5f} | {r['0.5']['lambda']:.5f} | "
                  f"{r['0.25']['lambda']:.5f} | {ri['limit']:.5f} | {ri['order']:.2f} "
                  f"({ri['order_source']}) | {100 * ri['error_of_1d']:+.2f} % | "
                  f"{100 * ri['error_of_0.5d']:+.2f} % |")
    md += ["", "| lambda from | exponent p of lambda ~ W^p | its standard error |",
           "|---|---|---|"]
    for k, f in fits.items():
        md.append(f"| {k} | {f['exponent']:.4f} | {f['stderr']:.4f} |")
    write_results("lambda_grid", {"rows": rows, "fits": fits}, "\n".join(md) + "\n")


if __name__ == "__main__":
    run(main)
