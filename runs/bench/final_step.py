"""The linear tolerance of a Newton step that can end the solve, side by side in one run.

    python runs/bench/final_step.py     # -> runs/bench/results/final_step.{json,md} (~2 min)

A step from a pointwise error e <= w sqrt(tol) solves its Krylov system to
min(ksp_rtol, s tol / e) (``newton.FinalStepTolerance``; s = ``-ngf_final_step_safety``,
w = ``newton.FINAL_STEP_WINDOW``). Configurations: the rule off (s = 0: GMRES to the preset's
1e-4 on every step) and s = 0.1 with the windows w = 10, 3 and 2 (the window set in-process,
one solve after the other in this process). Cases: cold solves on one rank, the default
preset, the paper's grids and a few around them. Reported per case and configuration: the
Newton steps and Krylov iterations of the scene's grid's last stage and its pointwise error at
the end, the Newton steps of the whole solve, and Q* (which must agree to the tolerance). The
times are one process's, one after the other, and only an indication.
"""
from __future__ import annotations

import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
FIG2 = ROOT / "runs" / "paper" / "fig2_theta28.0.toml"
FIG3 = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
CASES = [   # (label, scene, --set assignments)
    ("W19 0.125 d 28 deg", FIG2, ["geometry.spacing=0.125"]),
    ("W19 0.125 d 26.1 deg", FIG2, ["geometry.spacing=0.125", "control.theta_deg=26.1"]),
    ("W19 0.0625 d 28 deg", FIG2, ["geometry.spacing=0.0625"]),
    ("W40 0.5 d 28 deg", FIG2, ["geometry.W=40", "geometry.spacing=0.5"]),
    ("W142 1 d 23.7 deg", FIG3, ["geometry.spacing=1"]),
    ("W142 0.5 d 23.7 deg", FIG3, []),
    ("W142 0.5 d 22 deg", FIG3, ["control.theta_deg=22"]),
    ("W142 0.25 d 23.7 deg", FIG3, ["geometry.spacing=0.25"]),
]
CONFIGS = [("off", 0.0, None), ("w = 10", 0.1, 10.0), ("w = 3", 0.1, 3.0), ("w = 2", 0.1, 2.0)]


def main():
    from petsc4py import PETSc
    from ngfpetsc import newton, solver
    from ngfpetsc.output import write_json_and_markdown
    from ngfpetsc.scene import load_scene
    opts = PETSc.Options()
    default_window = newton.FINAL_STEP_WINDOW
    rows = []
    try:
        for label, scene, sets in CASES:
            sc = load_scene(scene, sets)
            for name, safety, window in CONFIGS:
                opts.setValue("ngf_final_step_safety", str(safety))
                newton.FINAL_STEP_WINDOW = default_window if window is None else window
                t0 = time.perf_counter()
                sol = solver.solve(sc, verbose=False)
                seconds = time.perf_counter() - t0
                last = sol.levels[-1]
                row = {"case": label, "config": name, "converged": sol.converged,
                       "last_newton": last["snes_its"], "last_krylov": last["ksp_its"],
                       "last_pointwise": last["pointwise_error"],
                       "newton_total": sum(lv["snes_its"] for lv in sol.levels),
                       "Q_star": sol.flow_rate(), "seconds": round(seconds, 3)}
                rows.append(row)
                print(f"{label:22s} {name:7s} last stage {row['last_newton']} Newton, "
                      f"{row['last_krylov']} Krylov, pointwise {row['last_pointwise']:.1e}; "
                      f"{row['newton_total']} Newton in all, {seconds:.2f} s", flush=True)
    finally:
        newton.FINAL_STEP_WINDOW = default_window
        opts.delValue("ngf_final_step_safety")
    md = ["# The linear tolerance of the step that can end the solve", "",
          "`python runs/bench/final_step.py`: " + __doc__.split("\n\n")[2].replace("\n", " "),
          "", "| case | config | last stage Newton | Krylov | pointwise at the end | Newton in all "
          "| Q* | seconds |", "|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['case']} | {r['config']} | {r['last_newton']} | {r['last_krylov']} | "
           f"{r['last_pointwise']:.1e} | {r['newton_total']} | {r['Q_star']:.10g} | "
           f"{r['seconds']:.2f} |" for r in rows]
    write_json_and_markdown(RESULTS, "final_step", {"rows": rows}, "\n".join(md) + "\n")
    print(f"-> {RESULTS / 'final_step.md'}")


if __name__ == "__main__":
    main()
