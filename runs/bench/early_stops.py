"""Newton iterations saved by stopping early where nothing is lost, side by side in one run.

    python runs/bench/early_stops.py        # -> runs/bench/results/early_stops.{json,md} (~8 min)
    python runs/bench/early_stops.py --from-json   # the table again from the committed json

Three configurations, cold solves on one rank, the default preset:

* ``all stages to 1e-9``: every stage converged to the scene's pointwise 1e-9, and the Newton
  phase left for PTC only by the stall rules (the previous behaviour);
* ``intermediate 3e-3``: the stages that only start the next one (coarser grids, the nodal
  stage before the cell-mean stage) stopped at ``-ngf_intermediate_rtol 3e-3``;
* ``default``: that, and a Newton phase whose first 3 steps were all cut below 1e-2 gives way
  to PTC at once (``newton.DAMPED_START``, ``newton.DAMPED_STEP``).

Cases: W = 19, H = 20, 0.125 d, 28 deg and W = 142, H = 140, 0.5 d, 23.7 deg (the paper's
grids). Each configuration reports its Newton iterations per stage, the time and Q*; the last
stage solves the same equations to 1e-9 in all three, so Q* must agree.

Then the four flow-rate controls of Fig. 3 (``fig3_w142_Q*.toml``: a search on 1 d, secant
steps on 0.5 d; their warm starts from neighbouring angles stop at the intermediate tolerance
too, before their cell-mean stage), each as its own ``ngfpetsc run`` process, with
``-ngf_intermediate_rtol 1e-9`` and with the default: the Newton iterations of every solve of
the control, their seconds, and the final Q* and angle, which must agree.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
CASES = {
    "W19 0.125 d": (ROOT / "runs" / "paper" / "fig2_theta28.0.toml", ["geometry.spacing=0.125"]),
    "W142 0.5 d": (ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml", []),
}
CONTROLS = ("4.4", "15", "40", "91")
CONFIGS = ("all stages to 1e-9", "intermediate 3e-3", "default")


def run(case: str, cfg: str) -> dict:
    from petsc4py import PETSc
    from ngfpetsc import newton, solver
    from ngfpetsc.scene import load_scene

    path, sets = CASES[case]
    opts = PETSc.Options()
    saved = newton.DAMPED_START
    if cfg == "all stages to 1e-9":
        opts.setValue("ngf_intermediate_rtol", "1e-9")
    if cfg != "default":
        newton.DAMPED_START = 10 ** 9          # the rule switched off
    try:
        t = time.perf_counter()
        sol = solver.solve(load_scene(path, sets), verbose=False)
        wall = time.perf_counter() - t
    finally:
        newton.DAMPED_START = saved
        opts.delValue("ngf_intermediate_rtol")
    per = [r["snes_its"] for r in sol.levels]
    return {"case": case, "config": cfg, "converged": sol.converged, "newton": sum(per),
            "per_stage": per, "solve_s": round(wall, 2), "Q_star": sol.flow_rate()}


def control(q: str, tight: bool) -> dict:
    """One flow-rate control of Fig. 3 as its own process; every solve's Newton count."""
    from ngfpetsc.studies import run_cli
    with tempfile.TemporaryDirectory() as out:
        r = run_cli(["run", ROOT / "runs" / "paper" / f"fig3_w142_Q{q}.toml", "--no-plot",
                     "-ngf_quiet"] + (["-ngf_intermediate_rtol", "1e-9"] if tight else []),
                    Path(out) / "o")
    if not r.ok:
        raise RuntimeError(f"control Q* = {q}: exit {r.exit}: {r.last_error}")
    s = r.summary
    h = s["control"]["history"]
    return {"case": f"W142 control Q* = {q}", "config": CONFIGS[0] if tight else "default",
            "converged": s["solver"]["converged"], "newton": sum(x["snes_its"] for x in h),
            "per_stage": [x["snes_its"] for x in h],
            "solve_s": round(sum(x["wall_time_s"] for x in h), 2), "Q_star": s["Q_star"],
            "theta_deg": s["control"]["theta_deg"],
            "first_fine_newton": next(x["snes_its"] for x in h if x["spacing"] == [0.5, 0.5])}


def main(argv=None):
    """Run every case and configuration (one at a time), write the json and the table;
    ``--from-json``: rewrite the table from the committed json without solving."""
    argv = sys.argv[1:] if argv is None else argv
    if "--from-json" in argv:
        write_table(json.loads((RESULTS / "early_stops.json").read_text()))
        return
    rows = []
    for case in CASES:
        for cfg in CONFIGS:
            r = run(case, cfg)
            rows.append(r)
            print(f"{case:12s} {cfg:20s} Newton {r['newton']:3d} {r['per_stage']} "
                  f"{r['solve_s']:6.2f} s  Q* {r['Q_star']:.12f}", flush=True)
    for q in CONTROLS:
        for tight in (True, False):
            r = control(q, tight)
            rows.append(r)
            print(f"{r['case']:22s} {r['config']:20s} Newton {r['newton']:3d} {r['per_stage']} "
                  f"{r['solve_s']:6.2f} s  Q* {r['Q_star']:.10f} theta {r['theta_deg']:.10f}",
                  flush=True)
    from ngfpetsc.output import atomic_path
    with atomic_path(RESULTS / "early_stops.json") as tmp:
        tmp.write_text(json.dumps(rows, indent=1) + "\n")
    write_table(rows)


def write_table(rows: list):
    from ngfpetsc.output import atomic_path
    first = [r["first_fine_newton"] for r in rows if "first_fine_newton" in r]
    md = ["`python runs/bench/early_stops.py`: one rank, default preset, one run (times on this "
          "machine, compare within the table; one timing is good to about +-15 %, repeat.md). "
          "The controls' first 0.5 d solve, from the interpolated 1 d solution, took "
          f"{min(first)} to {max(first)} Newton iterations in this run.", "",
          "| case | configuration | Newton | per stage (control: per solve) | solve s | "
          "time / first row's | Q* | theta deg |",
          "|---|---|---|---|---|---|---|---|"]
    for case in list(CASES) + [f"W142 control Q* = {q}" for q in CONTROLS]:
        base = next(r for r in rows if r["case"] == case)
        for r in (r for r in rows if r["case"] == case):
            theta = f"{r['theta_deg']:.10f}" if "theta_deg" in r else ""
            md.append(f"| {case} | {r['config']} | {r['newton']} | "
                      f"{', '.join(map(str, r['per_stage']))} | {r['solve_s']:.2f} | "
                      f"{r['solve_s'] / base['solve_s']:.2f} | {r['Q_star']:.12f} | {theta} |")
    with atomic_path(RESULTS / "early_stops.md") as tmp:
        tmp.write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
