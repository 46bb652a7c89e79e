"""Solution-strategy study on the wide channel: what the cold start and the multigrid's settings
cost, side by side in one run.

    python runs/bench/strategy_study.py [--part cold,mg] [--timeout 600]

Part ``cold``: W = 142, H = 140, 23.7 deg on the 1 d grid alone (the cold start of every wide
channel solve), default settings against the alternatives tried: lu instead of mg, pseudo-
transient continuation alone, the row-scaled merit alone, extended iterates (mu >= mu_2
allowed), other first pseudo-time steps, a 2 d grid, and continuation in the wall friction
mu_w (solved in this process, each step warm-started from the last).

Part ``mg``: the same scene at 0.5 d (1 d, then 0.5 d), the multigrid preset with other Krylov
tolerances, FGMRES, and other smoother and hierarchy settings; per grid level the Newton and
Krylov iterations and the time.

Each configuration but the mu_w chain is its own ``ngfpetsc run`` process, one at a time.
Writes ``runs/bench/results/strategy_study.{json,md}`` atomically after every configuration.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
OUT = ROOT / "runs" / "bench" / "results"

COLD = [   # (label, arguments) on the 1 d grid
    ("default (mg)", []),
    ("lu", ["--set", "solver.preset=lu"]),
    ("PTC alone", ["-ngf_globalization", "ptc"]),
    ("row-scaled merit alone", ["-ngf_linesearch", "scaled"]),
    ("extended iterates", ["--set", "solver.iterates=extended"]),
    ("PTC dtau0 = 1", ["-ngf_ptc_dtau0", "1"]),
    ("PTC dtau0 = 100", ["-ngf_ptc_dtau0", "100"]),
    ("PTC dtau0 = 1000", ["-ngf_ptc_dtau0", "1000"]),
    ("2 d grid (alone)", ["--set", "geometry.spacing=2"]),
]
MU_W_CHAINS = [[0.16, 0.32], [0.08, 0.16, 0.32]]
MG = [     # (label, arguments) on 0.5 d
    ("default: gmres rtol 1e-4", []),
    ("rtol 1e-8", ["-ksp_rtol", "1e-8"]),
    ("rtol 1e-2", ["-ksp_rtol", "1e-2"]),
    ("Eisenstat-Walker", ["-snes_ksp_ew"]),
    ("fgmres (right preconditioning)", ["-ksp_type", "fgmres"]),
    ("2 smoothing sweeps", ["-gmg_mg_levels_ksp_max_it", "2"]),
    ("coarsest at most 6000 points", ["-pc_gmg_coarse_points", "6000"]),
    ("coarsest at most 400 points", ["-pc_gmg_coarse_points", "400"]),
    ("kaskade cycle", ["-gmg_pc_mg_type", "kaskade"]),
]


def run_one(args: list[str], out: Path, timeout: float) -> dict:
    from ngfpetsc.studies import run_cli
    r = run_cli(["run", SCENE, "--no-plot", "-ngf_quiet"] + args, out, timeout=timeout)
    row = {"exit": r.exit, "wall_s": round(r.seconds, 2)}
    try:
        if r.summary is None:
            raise KeyError("no summary.json")
        s = r.summary["solver"]
        row.update({"converged": s["converged"], "reason": s["reason"],
                    "newton": s["snes_its_total"], "krylov": s["ksp_its_total"],
                    "solve_s": round(s["wall_time_s"], 2),
                    "levels": [[lv["spacing"][0], lv["snes_its"], lv["ksp_its"],
                                round(lv["wall_time_s"], 2)] for lv in s.get("levels", [])]})
    except KeyError:          # no summary.json, or an incomplete one
        row.update({"converged": False,
                    "reason": "timed out" if r.exit is None else "no summary"})
    return row


def mu_w_chain(steps: list[float]) -> dict:
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    base = load_scene(str(SCENE)).replace(**{"geometry.spacing": 1.0})
    X, its, t0, ok = None, 0, time.perf_counter(), True
    per = []
    for mw in steps:
        sol = solve(base.replace(**{"effects.mu_w": mw}), X0=X, verbose=False)
        its += sol.snes_its_total
        per.append([mw, sol.snes_its_total, bool(sol.converged)])
        ok = ok and sol.converged
        X = sol.start_state
    return {"converged": ok, "newton": its, "solve_s": round(time.perf_counter() - t0, 2),
            "steps": per}


def markdown(rows: list[dict]) -> str:
    out = ["| part | configuration | converged | Newton (all levels) | Krylov | solve s | "
           "per level: spacing, Newton, Krylov, s |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lv = "; ".join(f"{a:g} d: {b}, {c}, {d}" for a, b, c, d in r.get("levels", []))
        if "steps" in r:
            lv = "; ".join(f"mu_w {a:g}: {b}" for a, b, _ in r["steps"])
        out.append(f"| {r['part']} | {r['label']} | "
                   f"{'yes' if r.get('converged') else r.get('reason')}"
                   f" | {r.get('newton', '')} | {r.get('krylov', '')} | {r.get('solve_s', '')}"
                   f" | {lv} |")
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="cold,mg")
    ap.add_argument("--timeout", type=float, default=600.0)
    a = ap.parse_args()
    from ngfpetsc.output import atomic_path
    parts = a.part.split(",")
    rows: list[dict] = []
    work = OUT / "runs" / "strategy"

    def save():
        with atomic_path(OUT / "strategy_study.json") as tmp:
            tmp.write_text(json.dumps(rows, indent=2) + "\n")
        with atomic_path(OUT / "strategy_study.md") as tmp:
            tmp.write_text(markdown(rows))

    t0 = time.perf_counter()
    if "cold" in parts:
        for k, (label, args) in enumerate(COLD):
            extra = [] if any("spacing" in x for x in args) else ["--set", "geometry.spacing=1"]
            row = {"part": "cold 1 d", "label": label, **run_one(args + extra, work / f"cold{k}",
                                                                  a.timeout)}
            rows.append(row)
            print(f"cold: {label}: {row.get('reason')} {row.get('newton')} Newton, "
                  f"{row.get('solve_s')} s", flush=True)
            save()
        from petsc4py import PETSc  # noqa: F401  (the chains run in this process)
        for steps in MU_W_CHAINS:
            label = "mu_w continuation " + " -> ".join(f"{x:g}" for x in steps)
            row = {"part": "cold 1 d", "label": label, **mu_w_chain(steps)}
            rows.append(row)
            print(f"cold: {label}: {row['newton']} Newton, {row['solve_s']} s", flush=True)
            save()
    if "mg" in parts:
        for k, (label, args) in enumerate(MG):
            row = {"part": "mg 0.5 d", "label": label, **run_one(args, work / f"mg{k}", a.timeout)}
            rows.append(row)
            print(f"mg: {label}: {row.get('reason')} {row.get('newton')} Newton, "
                  f"{row.get('solve_s')} s", flush=True)
            save()
    print(f"{len(rows)} configurations in {time.perf_counter() - t0:.0f} s -> "
          f"{OUT / 'strategy_study.md'}")


if __name__ == "__main__":
    main()
