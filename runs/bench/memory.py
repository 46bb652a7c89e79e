"""Where the memory of a wide-channel solve goes: Python (numpy) allocations against the rest.

    python runs/bench/memory.py [--spacing 0.25] [--presets mg,lu]

Each preset solves W = 142, H = 140 (``runs/paper/fig3_w142_theta23.7.toml``) at the given
spacing in its own process, with Python's tracemalloc on (numpy reports its arrays to it), and
records the peak of the traced Python allocations and the peak resident memory of the process.
The difference is what PETSc, MUMPS and the interpreter hold (matrices, factors, the
multigrid hierarchy). Writes ``runs/bench/results/memory.{json,md}``.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
OUT = ROOT / "runs" / "bench" / "results"


def child(preset: str, spacing: float):
    import tracemalloc
    tracemalloc.start()
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    sc = load_scene(str(SCENE)).replace(**{"geometry.spacing": spacing, "solver.preset": preset})
    sol = solve(sc, verbose=False)
    _, peak = tracemalloc.get_traced_memory()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
    print(json.dumps({"preset": preset, "spacing": spacing, "converged": bool(sol.converged),
                      "dofs": sol.grid.dofs, "peak_python_mb": round(peak / 1e6, 1),
                      "peak_rss_mb": round(rss / 1e6, 1),
                      "other_mb": round((rss - peak) / 1e6, 1)}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=0.25)
    ap.add_argument("--presets", default="mg,lu")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child, a.spacing)
        return
    from ngfpetsc.output import write_json_and_markdown
    rows = []
    for preset in a.presets.split(","):
        p = subprocess.run([sys.executable, __file__, "--child", preset, "--spacing",
                            str(a.spacing)], capture_output=True, text=True, cwd=ROOT)
        row = json.loads(p.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(row, flush=True)
    md = ["| preset | spacing d | unknowns | converged | peak RSS MB | peak Python (numpy) MB "
          "| rest MB |", "|---|---|---|---|---|---|---|"]
    md += [f"| {r['preset']} | {r['spacing']:g} | {r['dofs']} | {r['converged']} | "
           f"{r['peak_rss_mb']} | {r['peak_python_mb']} | {r['other_mb']} |" for r in rows]
    write_json_and_markdown(OUT, "memory", rows, "\n".join(md) + "\n", indent=2)
    print("\n".join(md))


if __name__ == "__main__":
    main()
