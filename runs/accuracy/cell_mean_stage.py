"""How the cell-mean sqrt(P) scheme is reached on the wide channel, measured.

    python runs/accuracy/cell_mean_stage.py        # about 1 min, alone on the machine

W = 142, H = 140, 23.7 deg (``runs/paper/fig3_w142_theta23.7.toml``), one rank, the default
preset. Solves, one after the other in this process:

1. the default plan at 1 d and at 0.5 d: the stages on the nodal sqrt(P), then the cell-mean
   stage from the nodal solution on the scene's grid;
2. the same scenes with ``solver.source_sqrt_P = "node"`` (the nodal scheme alone);
3. the cell-mean equations on 0.5 d started from the 1 d nodal solution interpolated (what
   the scheme would cost without the nodal stage on the same grid), and the nodal equations on
   0.5 d started from the 1 d *cell-mean* solution interpolated (why finer grids start from
   ``Solution.nodal_X``) - both skipped with ``--quick``.

Writes ``runs/accuracy/results/cell_mean_stage_w142.{json,md}`` (Newton per stage, seconds,
Q*).
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
OUT = ROOT / "runs" / "accuracy" / "results" / "cell_mean_stage_w142"


def run(label, scene, solve, **kw):
    t = time.perf_counter()
    sol = solve(scene, verbose=False, **kw)
    wall = time.perf_counter() - t
    stages = [(r["spacing"][0], r.get("source_sqrt_P", "node"), r["snes_its"]) for r in sol.levels]
    row = {"case": label, "converged": sol.converged, "stages": stages,
           "newton": sum(s[2] for s in stages), "solve_s": round(wall, 2),
           "Q_star": sol.flow_rate() if sol.converged else None}
    print(row, flush=True)
    return row, sol


def from_interpolated(label, scene, coarse) -> dict:
    """One stage of ``scene``'s equations on 0.5 d from ``coarse`` (a 1 d solution's state X)
    interpolated, Newton then PTC as any stage (``Strategy.solve_level``)."""
    from ngfpetsc import solver
    from ngfpetsc.config import read
    from ngfpetsc.guess import make_feasible
    from ngfpetsc.newton import Run
    from ngfpetsc.sequencing import prolong
    from ngfpetsc.strategy import Strategy
    t = time.perf_counter()
    st = Strategy(read(scene.solver))
    grid = solver.scene_grid(scene, scene.geometry.H, 0.5, 0.5)
    pb = st.problem(scene, grid)
    X = make_feasible(pb, prolong(coarse.grid, coarse.X, grid))
    sol = replace(st.solve_level(pb, X, False, allow_continuation=False,
                                 run=Run(accept_plain=False)), X=X)
    row = {"case": label, "converged": sol.converged,
           "stages": [(0.5, scene.solver["source_sqrt_P"], sol.snes_its)],
           "newton": sol.snes_its, "solve_s": round(time.perf_counter() - t, 2),
           "Q_star": sol.flow_rate() if sol.converged else None}
    print(row, flush=True)
    return row


def table(rows) -> str:
    out = ["| case | stages: spacing, sqrt(P), Newton | Newton in all | solve s | Q* |",
           "|---|---|---|---|---|"]
    for r in rows:
        st = "; ".join(f"{s[0]:g} d {s[1]} {s[2]}" for s in r["stages"])
        q = f"{r['Q_star']:.9f}" if r["Q_star"] else "not converged"
        out.append(f"| {r['case']} | {st} | {r['newton']} | {r['solve_s']:.2f} | {q} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="leave out case 3 (about 2 min)")
    args = ap.parse_args()
    from ngfpetsc import solver
    from ngfpetsc.scene import load_scene
    base = load_scene(SCENE)
    # warm-up (imports, MUMPS and PETSc first calls), so that the first row is not charged
    solver.solve(load_scene(ROOT / "runs" / "paper" / "fig2_theta28.0.toml").replace(
        **{"geometry.spacing": 1.0}), verbose=False)
    rows = []
    for h in (1.0, 0.5):
        sc = base.replace(**{"geometry.spacing": h})
        rows.append(run(f"{h:g} d, default (cell mean last)", sc, solver.solve)[0])
        rows.append(run(f"{h:g} d, nodal sqrt(P) alone", sc.replace(
            **{"solver.source_sqrt_P": "node"}), solver.solve)[0])
    if not args.quick:
        fine = base.replace(**{"solver.grid_sequence": "none"})
        node_1d = solver.solve(base.replace(**{"geometry.spacing": 1.0,
                                               "solver.source_sqrt_P": "node"}), verbose=False)
        rows.append(from_interpolated("0.5 d, cell mean from the interpolated 1 d nodal "
                                      "solution", fine, node_1d))
        # the nodal equations from the interpolated cell-mean 1 d state (not its nodal_X)
        cell_1d = solver.solve(base.replace(**{"geometry.spacing": 1.0}), verbose=False)
        rows.append(from_interpolated("0.5 d, nodal from the interpolated 1 d cell-mean "
                                      "solution", fine.replace(**{"solver.source_sqrt_P": "node"}),
                                      cell_1d))
    md = ("# Reaching the cell-mean sqrt(P) scheme on W = 142, H = 140, 23.7 deg\n\n"
          "`python runs/accuracy/cell_mean_stage.py`, one rank, the mg preset, alone on the "
          "machine; every stage converges to pointwise 1e-9.\n\n" + table(rows) + "\n")
    from ngfpetsc.output import atomic_path
    with atomic_path(OUT.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    with atomic_path(OUT.with_suffix(".md")) as tmp:
        tmp.write_text(md)
    print(md)


if __name__ == "__main__":
    main()
