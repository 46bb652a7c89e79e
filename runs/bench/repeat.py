"""How much one timing on this machine can be trusted: the same solve repeated, 1 and 2 ranks
alternating.

    python runs/bench/repeat.py [--repeats 4] [--scene runs/paper/fig3_w142_theta23.7.toml]
        # -> runs/bench/results/repeat.{json,md}   (about 2 min for W = 142, 0.5 d)

Each run is its own ``mpiexec -n <ranks> python -m ngfpetsc run`` process (the default preset),
one after the other; the 1- and 2-rank runs alternate, so a slow spell of the machine (other
tenants of the host: steal time) hits both. Reported per run: the Newton iterations and seconds
of every stage and the solve time; then the median, the range and the median 1-to-2-rank
speed-up over the pairs.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"


def one_run(scene: Path, ranks: int) -> dict:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    with tempfile.TemporaryDirectory() as out:
        cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "ngfpetsc", "run", str(scene),
               "--out", out, "--no-plot", "-ngf_quiet"]
        subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)
        s = json.loads((Path(out) / "summary.json").read_text())
    levels = s["solver"]["levels"]
    return {"ranks": ranks, "newton": sum(l["snes_its"] for l in levels),
            "stages": [[l["spacing"][0], l["snes_its"], round(l["wall_time_s"], 2)]
                       for l in levels],
            "solve_s": round(sum(l["wall_time_s"] for l in levels), 2), "Q_star": s["Q_star"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--scene", default=str(ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"))
    args = ap.parse_args(argv)
    runs = []
    for k in range(args.repeats):
        for ranks in (1, 2):
            r = one_run(Path(args.scene), ranks)
            runs.append(r)
            print(f"repeat {k + 1} ranks {ranks}: {r['solve_s']:.2f} s, Newton {r['newton']}, "
                  f"stages {r['stages']}", flush=True)
    t1 = [r["solve_s"] for r in runs if r["ranks"] == 1]
    t2 = [r["solve_s"] for r in runs if r["ranks"] == 2]
    summary = {"scene": str(Path(args.scene).relative_to(ROOT)), "repeats": args.repeats,
               "median_1": statistics.median(t1), "range_1": [min(t1), max(t1)],
               "median_2": statistics.median(t2), "range_2": [min(t2), max(t2)],
               "median_speedup": round(statistics.median(a / b for a, b in zip(t1, t2)), 2)}
    from ngfpetsc.output import atomic_path
    with atomic_path(RESULTS / "repeat.json") as tmp:
        tmp.write_text(json.dumps({"summary": summary, "runs": runs}, indent=1) + "\n")
    md = [f"`python runs/bench/repeat.py`: `{summary['scene']}`, default preset, 1 and 2 ranks "
          f"alternating, {args.repeats} times.", "",
          "| run | ranks | Newton | stages (spacing, Newton, s) | solve s |", "|---|---|---|---|---|"]
    md += [f"| {i // 2 + 1} | {r['ranks']} | {r['newton']} | "
           + "; ".join(f"{a:g}: {b}, {c:.2f}" for a, b, c in r["stages"])
           + f" | {r['solve_s']:.2f} |" for i, r in enumerate(runs)]
    md += ["", f"1 rank: median {summary['median_1']:.2f} s (range {min(t1):.2f} to "
           f"{max(t1):.2f}); 2 ranks: median {summary['median_2']:.2f} s (range {min(t2):.2f} "
           f"to {max(t2):.2f}); median speed-up of the pairs {summary['median_speedup']:.2f}x."]
    with atomic_path(RESULTS / "repeat.md") as tmp:
        tmp.write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
