"""Field-split study: which split of the (v, g) Jacobian works, and why the presets fail on W = 142.

    python runs/bench/split_study.py [--cases w19_0.25,w142_1]

For each case the steady problem is solved (lu, semismooth wall rows, the rows the field-split
presets use), the Jacobian is assembled at the solution, and one linear system J x = b with a
known random x is solved by every configuration of ``CONFIGS``, side by side in the same
process. The rows are scaled by 1 / (sum of |terms| of the row), the scaling of ngfpetsc's
convergence criterion: the g rows of a creeping tail are 1e-20 and smaller, and without it a
Krylov residual norm sees only the flowing layer.

Reported per configuration: FGMRES iterations to a relative (scaled) residual of 1e-8, the
relative error of x against the known solution, and setup and solve times. The configurations
with exact (LU) block solves separate the two questions "is the split good?" and "is the AMG
good on each block?". Writes ``runs/bench/results/split_study.{json,md}`` atomically.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "runs" / "paper"
OUT = ROOT / "runs" / "bench" / "results"

CASES = {
    "w19_0.25": (PAPER / "fig2_theta28.0.toml", ["geometry.spacing=0.25"]),
    "w19_0.125": (PAPER / "fig2_theta28.0.toml", []),
    "w142_1": (PAPER / "fig3_w142_theta23.7.toml", ["geometry.spacing=1.0"]),
}

_KRYLOV = {"ksp_type": "fgmres", "ksp_gmres_restart": 300, "ksp_rtol": 1e-8,
           "ksp_atol": 1e-50, "ksp_max_it": 300}
_FS = dict(_KRYLOV, pc_type="fieldsplit", fieldsplit_v_ksp_type="preonly",
           fieldsplit_g_ksp_type="preonly")
_LU = {"fieldsplit_v_pc_type": "lu", "fieldsplit_v_pc_factor_mat_solver_type": "mumps",
       "fieldsplit_g_pc_type": "lu", "fieldsplit_g_pc_factor_mat_solver_type": "mumps"}
_AMG = {"fieldsplit_v_pc_type": "hypre", "fieldsplit_g_pc_type": "python",
        "fieldsplit_g_pc_python_type": "ngfpetsc.amg.PyAMGPC"}
_SCHUR = {"pc_fieldsplit_type": "schur", "pc_fieldsplit_schur_fact_type": "full",
          "pc_fieldsplit_schur_precondition": "selfp"}

CONFIGS = {
    "lu (MUMPS)": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    "additive, exact blocks": dict(_FS, pc_fieldsplit_type="additive", **_LU),
    "multiplicative, exact blocks": dict(_FS, pc_fieldsplit_type="multiplicative", **_LU),
    "symmetric mult., exact blocks": dict(_FS, pc_fieldsplit_type="symmetric_multiplicative",
                                          **_LU),
    "Schur full selfp, exact blocks": dict(_FS, **_SCHUR, **_LU),
    "additive, hypre + pyamg": dict(_FS, pc_fieldsplit_type="additive", **_AMG),
    "multiplicative, hypre + pyamg": dict(_FS, pc_fieldsplit_type="multiplicative", **_AMG),
    "multiplicative, gamg + pyamg": dict(_FS, pc_fieldsplit_type="multiplicative",
                                         **dict(_AMG, fieldsplit_v_pc_type="gamg")),
    "Schur full selfp, hypre + pyamg": dict(_FS, **_SCHUR, **_AMG),
    "whole system ILU(1)": dict(_KRYLOV, pc_type="ilu", pc_factor_levels=1),
}


def jacobian_at_solution(path: Path, sets: list[str]):
    from petsc4py import PETSc
    from ngfpetsc import solver
    from ngfpetsc.scene import load_scene
    sc = load_scene(path, sets + ["solver.complementarity=semismooth"])
    t0 = time.perf_counter()
    sol = solver.solve(sc, verbose=False)
    if not sol.converged:
        raise RuntimeError(f"{path.name} {sets}: {sol.reason}")
    p = sol.problem
    J = p.grid.da.createMatrix()
    p.jacobian(None, sol.X, J, J)
    J.assemble()
    pt, _ = p.evaluate(sol.X)
    D = sol.X.duplicate()
    D.getArray()[:] = 1.0 / np.maximum(pt.owned_rows(pt.R_abs).ravel(), np.finfo(float).tiny)
    J.diagonalScale(L=D)
    g = pt.g[pt.own]
    info = {"dofs": sol.grid.dofs, "solve_s": time.perf_counter() - t0,
            "g_min": float(g.min()), "g_max": float(g.max())}
    return J, info, PETSc


def run_config(J, PETSc, opts: dict) -> dict:
    from ngfpetsc.options import OptionsScope
    n0, n1 = J.getOwnershipRange()
    xs = J.createVecRight()
    xs.setArray(np.random.default_rng(0).standard_normal(n1 - n0))
    b = J.createVecLeft()
    J.mult(xs, b)
    with OptionsScope(opts, prefix="study_"):
        ksp = PETSc.KSP().create(J.getComm())
        ksp.setOptionsPrefix("study_")
        ksp.setOperators(J, J)
        ksp.setFromOptions()
        pc = ksp.getPC()
        if pc.getType() == "fieldsplit":
            m = (n1 - n0) // 2
            pc.setFieldSplitIS(("v", PETSc.IS().createStride(m, n0, 2)),
                               ("g", PETSc.IS().createStride(m, n0 + 1, 2)))
        ksp.setFromOptions()
        x = b.duplicate()
        t0 = time.perf_counter()
        ksp.setUp()
        t1 = time.perf_counter()
        ksp.solve(b, x)
        t2 = time.perf_counter()
    x.axpy(-1.0, xs)
    out = {"its": ksp.getIterationNumber(), "reason": int(ksp.getConvergedReason()),
           "rel_error": x.norm() / xs.norm(), "setup_s": t1 - t0, "solve_s": t2 - t1}
    ksp.destroy()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="w19_0.25,w142_1")
    a = ap.parse_args()
    import petsc4py
    petsc4py.init([sys.argv[0]])
    from ngfpetsc.output import atomic_path
    OUT.mkdir(parents=True, exist_ok=True)
    record = {}
    for case in a.cases.split(","):
        path, sets = CASES[case]
        J, info, PETSc = jacobian_at_solution(path, sets)
        print(f"{case}: {info['dofs']} unknowns, g from {info['g_min']:.1e} to "
              f"{info['g_max']:.2g} (solved in {info['solve_s']:.1f} s)", flush=True)
        rows = {}
        for name, opts in CONFIGS.items():
            r = run_config(J, PETSc, opts)
            rows[name] = r
            print(f"  {name:34s} its {r['its']:4d}  reason {r['reason']:3d}  "
                  f"error {r['rel_error']:.1e}  setup {r['setup_s']:.2f} s  "
                  f"solve {r['solve_s']:.2f} s", flush=True)
        record[case] = {"info": info, "configs": rows}
        J.destroy()
    with atomic_path(OUT / "split_study.json") as tmp:
        tmp.write_text(json.dumps(record, indent=2) + "\n")
    lines = ["| case | configuration | FGMRES its | converged | rel. error | setup s | solve s |",
             "|---|---|---|---|---|---|---|"]
    for case, rec in record.items():
        for name, r in rec["configs"].items():
            lines.append(f"| {case} | {name} | {r['its']} | {'yes' if r['reason'] > 0 else 'no'} "
                         f"| {r['rel_error']:.1e} | {r['setup_s']:.2f} | {r['solve_s']:.2f} |")
    with atomic_path(OUT / "split_study.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT / 'split_study.json'} and split_study.md")


if __name__ == "__main__":
    main()
