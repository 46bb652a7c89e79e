"""The benchmark's summary table (docs/solvers.md quotes it whole), from its committed results.

    python runs/bench/summary.py        # after run_all.sh and stages.py
    python runs/bench/summary.py --dir D   # after bench.py --out D and stages.py --dir D

Reads ``bench.json`` (times, memory, Krylov iterations) and ``stages.json`` (each stage's
Newton steps and time) in the directory and writes ``summary.md`` there: one row per grid,
preset and rank count, with the Newton steps per stage, the Krylov iterations per Newton step
of each stage (the fewest and most; one number where they agree), the time of the stages on
the scene's grid (the second-order stage, and on a 1 d scene also the cold nodal stage before
it), the whole solve's time, the peak memory per rank and the time over lu's.
``tests/test_docs.py`` checks that docs/solvers.md holds this table as written.
"""
from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
GRID_NAMES = {"w19_0.125": "W = 19, 0.125 d", "w142_1": "W = 142, H = 140, 1 d",
              "w142_0.5": "W = 142, H = 140, 0.5 d", "w142_0.25": "W = 142, H = 140, 0.25 d",
              "w142_0.125": "W = 142, H = 140, 0.125 d"}
PRESET_ORDER = ("mg", "lu", "lu_v1", "fieldsplit_hypre")
HEADER = ("| grid | preset | ranks | unknowns | Newton per stage (all) | Krylov per Newton step, "
          "per stage | scene-grid stages s | solve s | peak MB per rank | time / lu |")


def krylov_range(lo_hi) -> str:
    """'3-4', or '5' where the fewest and the most agree.

    >>> krylov_range([3, 4]), krylov_range([5, 5])
    ('3-4', '5')
    """
    lo, hi = lo_hi
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def scene_grid_seconds(stages: list) -> float:
    """The time of the stages on the scene's grid: those at the last stage's spacing."""
    last = stages[-1]["spacing"]
    return sum(s["seconds"] for s in stages if s["spacing"] == last)


def rows(bench: list, stages: list) -> list[str]:
    by_run = {s["run"]: s for s in stages}
    out = []
    grids = [g for g in GRID_NAMES if any(b["grid"] == g for b in bench)]
    for grid in grids:
        first = True
        runs = [b for b in bench if b["grid"] == grid]
        runs.sort(key=lambda b: (b["ranks"], PRESET_ORDER.index(b["preset"])))
        for b in runs:
            st = by_run[f"{grid}_{b['preset']}_n{b['ranks']}"]["stages"]
            newton = " + ".join(str(s["newton"]) for s in st) + f" ({b['newton_total']})"
            krylov = ", ".join(krylov_range(k) for k in b["ksp_per_step"])
            ratio = "" if b.get("time_vs_lu") is None else f"{b['time_vs_lu']:.2f}"
            out.append(f"| {GRID_NAMES[grid] if first else ''} | {b['preset']} | {b['ranks']} "
                       f"| {b['dofs']} | {newton} | {krylov} | {scene_grid_seconds(st):.2f} "
                       f"| {b['solve_s']:.2f} | {b['peak_rss_mb']:.0f} | {ratio} |")
            first = False
    return out


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=str(RESULTS), help="the benchmark's --out directory")
    results = Path(ap.parse_args(argv).dir)
    bench = json.loads((results / "bench.json").read_text())
    stages = json.loads((results / "stages.json").read_text())
    text = "\n".join([HEADER, "|---|---|---|---|---|---|---|---|---|---|"]
                     + rows(bench, stages)) + "\n"
    (results / "summary.md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
