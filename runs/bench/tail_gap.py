"""How far the cold start's creeping tail lies from the solution's, column by column.

    python runs/bench/tail_gap.py        # about 30 s; counts and fields, no timings

For the cold 1 d level of W = 142, H = 140 (the angles of ``cold_start.py``) the nodal
equations are solved on the 1 d grid, and ln g of the solution and of the column guess
(``guess.initial_guess``, the start of that level) are compared at the wall column (x = 0),
at x = 10 d and on the centre line, over depth. A Newton step in ln g lowers ln g by at most
about one e-fold on a row linear in g (docs/numerics.md, "The e-fold bound"), so the gap
between the start's ln g and the solution's at the wall's floor node, where the PTC's largest
decreases sit (``cold_path.py``), is a lower bound on the number of PTC steps of the level
spent there. Writes ``runs/bench/results/tail_gap.{json,md}``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
ANGLES = (21.7, 23.7, 24.0)
DEPTHS = (19.5, 39.5, 59.5, 79.5, 99.5, 119.5, 139.5)   # node depths of the 1 d grid (d)
X_INNER = 10.0                                           # a column near the wall (d)


def ln_g(grid, X) -> np.ndarray:
    """ln g (the fluidity in the code's units: lengths in d, times in sqrt(d / gravity)) on
    every node of the full width, shape (z, x) (``Grid.gather``, a mirrored half reflected)."""
    from ngfpetsc.grid import G
    return grid.gather(X, to_all=True)[..., G]


def measure(theta: float) -> dict:
    """The nodal solution and the column guess of the cold 1 d level at ``theta`` (deg): ln g
    of each at the wall column, at x = X_INNER and on the centre line, at the DEPTHS, and the
    gaps (start minus solution, e-folds) at the floor node."""
    from ngfpetsc.guess import initial_guess
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    # the nodal equations: what the cold 1 d level of a finer solve solves
    sc = load_scene(SCENE, ["geometry.spacing=1.0", f"control.theta_deg={theta}",
                            "solver.source_sqrt_P=node", "solver.stress_ratio=node"])
    sol = solve(sc, verbose=False)
    if not sol.converged:
        raise RuntimeError(f"{theta} deg: {sol.reason}")
    grid = sol.grid
    solution = ln_g(grid, sol.X)
    start = ln_g(grid, initial_guess(HeapFlowProblem(sc, grid)))
    z, x = grid.z, grid.x
    cols = {"wall": 0, "x10": int(np.argmin(abs(x - X_INNER))),
            "centre": int(np.argmin(abs(x - 0.5 * grid.W)))}
    rows = []
    for depth in DEPTHS:
        j = int(np.argmin(abs(z - depth)))
        rows.append({"z": float(z[j]),
                     **{f"solution_{k}": round(float(solution[j, i]), 2) for k, i in cols.items()},
                     **{f"start_{k}": round(float(start[j, i]), 2) for k, i in cols.items()}})
    floor = rows[-1]
    return {"theta_deg": theta, "newton": sol.snes_its_total,
            "gap_wall_floor": round(floor["start_wall"] - floor["solution_wall"], 2),
            "gap_centre_floor": round(floor["start_centre"] - floor["solution_centre"], 2),
            "depths": rows}


def markdown(results: list) -> str:
    """The result file's text: one table per angle."""
    md = ["# The cold start's tail against the solution's (W = 142, H = 140, 1 d)", "",
          "`python runs/bench/tail_gap.py`: ln g of the nodal solution at the wall column "
          "(x = 0), at x = 10 d and on the centre line, and of the column guess that starts "
          "the cold level at the wall column (the same in every column there), by depth. "
          "`gap`: the start's ln g minus the solution's at the floor node (z = 139.5 d) of "
          "the same column, in e-folds.", ""]
    for r in results:
        md += [f"## {r['theta_deg']:g} deg (Newton steps of the whole solve: {r['newton']}; "
               f"gap at the wall's floor {r['gap_wall_floor']:g}, at the centre's "
               f"{r['gap_centre_floor']:g})", "",
               "| z (d) | solution, wall | solution, x = 10 d | solution, centre | start |",
               "|---|---|---|---|---|"]
        md += [f"| {d['z']:g} | {d['solution_wall']:.2f} | {d['solution_x10']:.2f} | "
               f"{d['solution_centre']:.2f} | {d['start_wall']:.2f} |" for d in r["depths"]]
        md.append("")
    return "\n".join(md)


def main():
    """Measure every angle and write ``tail_gap.{json,md}``."""
    from ngfpetsc.output import write_json_and_markdown
    results = []
    for theta in ANGLES:
        results.append(measure(theta))
        r = results[-1]
        print(f"{theta:g} deg: gap at the wall's floor {r['gap_wall_floor']:g} e-folds, "
              f"at the centre's {r['gap_centre_floor']:g}", flush=True)
    write_json_and_markdown(RESULTS, "tail_gap", results, markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
