"""Newton iterations and time of every stage of the benchmark's runs, from their summaries.

    python runs/bench/stages.py        # after runs/bench/run_all.sh (reads runs/bench/results/runs)
    python runs/bench/stages.py --dir D   # after bench.py --out D

``bench.json`` keeps the totals and the last stage; this table lists each stage of every
configuration (grid level, depth, and the second-order stage on the scene's grid - the
cell-mean sqrt(P) and the face stress ratio - marked "2nd"), so that the docs can say where
the Newton iterations and the seconds go. Writes ``stages.{json,md}`` into the directory read.
"""
from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"


def main():
    import argparse
    from ngfpetsc.output import write_json_and_markdown
    from ngfpetsc.solution import second_order
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=str(RESULTS), help="the benchmark's --out directory")
    results = Path(ap.parse_args().dir)
    rows = []
    for summary in sorted(results.glob("runs/*/o/summary.json")):
        sv = json.loads(summary.read_text())["solver"]
        stages = [{"spacing": lv["spacing"][0],
                   "second_order": second_order(lv),
                   "given_up": bool(lv.get("abandoned")),
                   "newton": lv["snes_its"], "seconds": round(lv["wall_time_s"], 2)}
                  for lv in sv.get("levels", [])]
        rows.append({"run": summary.parent.parent.name, "converged": sv["converged"],
                     "newton_total": sv["snes_its_total"], "solve_s": sv["wall_time_s"],
                     "stages": stages})
    md = ["| run | Newton per stage (spacing d: iterations, s) | Newton in all | solve s |",
          "|---|---|---|---|"]
    for r in rows:
        st = "; ".join(f"{s['spacing']:g}{' 2nd' if s['second_order'] else ''}"
                       f"{' (given up)' if s.get('given_up') else ''}: {s['newton']}, "
                       f"{s['seconds']:.2f}" for s in r["stages"])
        md.append(f"| {r['run']} | {st} | {r['newton_total']} | {r['solve_s']:.2f} |")
    text = "\n".join(md) + "\n"
    write_json_and_markdown(results, "stages", rows, text)
    print(text)


if __name__ == "__main__":
    main()
