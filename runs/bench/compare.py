"""The benchmark against an earlier committed run of it, configuration by configuration.

    python runs/bench/compare.py --against <commit>   # -> runs/bench/results/compare.{json,md}

Reads ``runs/bench/results/bench.json`` of the working tree and of ``<commit>`` and lists, for
every configuration in both, the ratio now / then of the solve time and of the logged events.
The events of the ``lu`` runs that are pure PETSc (``PCSetUp``, ``KSPSolve``: the MUMPS
factorisations and solves of the same matrices, to round-off) tell how fast the machine itself
ran then and now; the Python events (``ngfResidual``, ``ngfJacobian``) show the code's changes
on top of that. Where the Newton counts differ, the machine's speed is the lu runs' PCSetUp
per Newton step (one MUMPS factorisation each, of the same matrices' sizes and patterns).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
EVENTS = ("solve_s", "PCSetUp", "KSPSolve", "ngfJacobian", "ngfResidual")


def key(r: dict) -> tuple:
    return r["grid"], r["preset"], r["ranks"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", required=True, help="commit of the earlier bench.json")
    args = ap.parse_args(argv)
    then_text = subprocess.run(["git", "show", f"{args.against}:runs/bench/results/bench.json"],
                               cwd=ROOT, capture_output=True, text=True, check=True).stdout
    then = {key(r): r for r in json.loads(then_text)}
    now = {key(r): r for r in json.loads((RESULTS / "bench.json").read_text())}
    rows = []
    for k in now:
        if k not in then or not (now[k]["converged"] and then[k]["converged"]):
            continue
        a, b = now[k], then[k]
        row = {"grid": k[0], "preset": k[1], "ranks": k[2],
               "newton_then": b["newton_total"], "newton_now": a["newton_total"]}
        for e in EVENTS:
            if a.get(e) and b.get(e):
                row[e] = round(a[e] / b[e], 3)
        rows.append(row)
    lu = [r for r in rows if r["preset"] == "lu" and "PCSetUp" in r]
    machine = [r["PCSetUp"] for r in lu if r["newton_then"] == r["newton_now"]]
    per_step = [r["PCSetUp"] * r["newton_then"] / r["newton_now"] for r in lu]
    summary = {"against": args.against,
               "lu_PCSetUp_ratio_median": round(statistics.median(machine), 3) if machine else None,
               "lu_runs": len(machine),
               "lu_PCSetUp_per_newton_ratio_median":
                   round(statistics.median(per_step), 3) if per_step else None,
               "lu_runs_per_newton": len(per_step)}
    from ngfpetsc.output import atomic_path
    with atomic_path(RESULTS / "compare.json") as tmp:
        tmp.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    md = [f"Now / then (`bench.json` of {args.against}); lu runs with the same Newton count: "
          f"median PCSetUp ratio {summary['lu_PCSetUp_ratio_median']} over "
          f"{summary['lu_runs']} runs; all lu runs: median ratio of PCSetUp per Newton step "
          f"{summary['lu_PCSetUp_per_newton_ratio_median']} over "
          f"{summary['lu_runs_per_newton']} runs (the machine's own speed).", "",
          "| grid | preset | ranks | Newton then | Newton now | " + " | ".join(EVENTS) + " |",
          "|---|---|---|---|---|" + "---|" * len(EVENTS)]
    for r in rows:
        md.append(f"| {r['grid']} | {r['preset']} | {r['ranks']} | {r['newton_then']} | "
                  f"{r['newton_now']} | "
                  + " | ".join(f"{r[e]:.2f}" if e in r else "" for e in EVENTS)
                  + " |")
    with atomic_path(RESULTS / "compare.md") as tmp:
        tmp.write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
