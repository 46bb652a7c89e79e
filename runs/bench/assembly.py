"""Seconds per residual and per Jacobian evaluation at a converged solution (one rank).

    python runs/bench/assembly.py            # -> runs/bench/results/assembly.{json,md}

Solves each case once, then evaluates the residual and the Jacobian ``--repeat`` times each
near the solution (alternating, so that a slow spell of the machine hits both) and records the
median. To measure another version of the code side by side, import it instead of this
checkout and append its row::

    git worktree add /tmp/old <commit>
    PYTHONPATH=/tmp/old python runs/bench/assembly.py --append

The label of a row is the commit of the ngfpetsc package that was imported. The Jacobian's
Frobenius norm is recorded to show that two versions assemble the same matrix (their
solutions, and so the norms, agree to the Newton tolerance, not to round-off).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
CASES = {
    "w19_0.125": ("runs/paper/fig2_theta28.0.toml", 0.125),
    "w142_0.5": ("runs/paper/fig3_w142_theta23.7.toml", 0.5),
}


def package_commit() -> str:
    import ngfpetsc
    where = Path(ngfpetsc.__file__).resolve().parent
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=where,
                         capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=where,
                           capture_output=True, text=True).stdout.strip()
    return (out.stdout.strip() or "unknown") + ("+changes" if dirty else "")


def measure(case: str, repeat: int) -> dict:
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    path, h = CASES[case]
    sc = load_scene(ROOT / path, [f"geometry.spacing={h}"])
    sol = solve(sc, verbose=False)
    problem = HeapFlowProblem(sc, sol.grid)
    J = sol.grid.da.createMatrix()
    F = sol.X.duplicate()
    X = sol.X
    # residuals at X, Jacobians at a state 1e-9 away: every residual is evaluated afresh
    # (HeapFlowProblem.evaluate reuses the patch of the previous evaluation at the same state)
    Y = X.copy()
    Y.scale(1.0 + 1e-9)
    problem.jacobian(None, Y, J, J)            # the first assembly builds the structure
    t_res, t_jac = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        problem.residual(None, X, F)
        t_res.append(time.perf_counter() - t)
        t = time.perf_counter()
        problem.jacobian(None, Y, J, J)
        t_jac.append(time.perf_counter() - t)
    return {"case": case, "unknowns": X.getSize(), "nonzeros": int(J.getInfo()["nz_used"]),
            "residual_ms": round(1e3 * statistics.median(t_res), 2),
            "jacobian_ms": round(1e3 * statistics.median(t_jac), 2),
            "jacobian_norm": J.norm(), "repeat": repeat}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--repeat", type=int, default=21)
    ap.add_argument("--append", action="store_true", help="add to the existing results")
    args = ap.parse_args(argv)
    out = RESULTS / "assembly.json"
    rows = json.loads(out.read_text()) if args.append and out.exists() else []
    label = package_commit()
    rows = [r for r in rows if r["code"] != label]
    for case in args.cases.split(","):
        r = dict(code=label, **measure(case, args.repeat))
        print(json.dumps(r))
        rows.append(r)
    from ngfpetsc.output import atomic_path
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(rows, indent=1) + "\n")
    md = ["| code | case | unknowns | nonzeros | residual ms | Jacobian ms | Jacobian norm |",
          "|---|---|---|---|---|---|---|"]
    md += [f"| {r['code']} | {r['case']} | {r['unknowns']} | {r['nonzeros']} | "
           f"{r['residual_ms']:.2f} | {r['jacobian_ms']:.2f} | {r['jacobian_norm']:.12e} |"
           for r in sorted(rows, key=lambda r: (r["case"], r["code"]))]
    with atomic_path(RESULTS / "assembly.md") as tmp:
        tmp.write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
