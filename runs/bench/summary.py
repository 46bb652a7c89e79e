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
RULE = "|---|---|---|---|---|---|---|---|---|---|"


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
    """The table's rows: the grids of ``GRID_NAMES`` in that order, then any other by its key;
    per grid the presets of ``PRESET_ORDER`` on 1 rank, then on 2, ...; a run without a
    converged solve (or without its stages) is a row that says so."""
    by_run = {s["run"]: s for s in stages}
    out = []
    grids = sorted({b["grid"] for b in bench},
                   key=lambda g: (list(GRID_NAMES).index(g) if g in GRID_NAMES else len(GRID_NAMES),
                                  g))
    order = {name: k for k, name in enumerate(PRESET_ORDER)}
    for grid in grids:
        first = True
        runs = [b for b in bench if b["grid"] == grid]
        runs.sort(key=lambda b: (b["ranks"], order.get(b["preset"], len(order)), b["preset"]))
        for b in runs:
            name = GRID_NAMES.get(grid, grid) if first else ""
            head = f"| {name} | {b['preset']} | {b['ranks']} "
            first = False
            st = by_run.get(f"{grid}_{b['preset']}_n{b['ranks']}", {}).get("stages")
            if not b.get("converged") or not st or b.get("solve_s") is None:
                reason = b.get("reason") or f"exit {b.get('exit')}"
                out.append(head + f"| {b.get('dofs', '')} | not converged: {reason} "
                           "|  |  |  |  |  |")
                continue
            newton = " + ".join(str(s["newton"]) for s in st) + f" ({b['newton_total']})"
            krylov = ", ".join(krylov_range(k) for k in b["ksp_per_step"])
            ratio = "" if b.get("time_vs_lu") is None else f"{b['time_vs_lu']:.2f}"
            out.append(head + f"| {b['dofs']} | {newton} | {krylov} "
                       f"| {scene_grid_seconds(st):.2f} | {b['solve_s']:.2f} "
                       f"| {b['peak_rss_mb']:.0f} | {ratio} |")
    return out


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=str(RESULTS), help="the benchmark's --out directory")
    results = Path(ap.parse_args(argv).dir)
    bench = json.loads((results / "bench.json").read_text())
    stages = json.loads((results / "stages.json").read_text())
    text = "\n".join([HEADER, RULE] + rows(bench, stages)) + "\n"
    (results / "summary.md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
