"""Which stress ratio the stepping stones should solve: Newton steps per stage, nodal against face.

    python runs/bench/stepping_stones.py        # -> runs/bench/results/stepping_stones.{json,md}

The coarser stages (and a nodal stage on the scene's grid) solve the nodal scheme
(``problem.stepping_stone_changes``: sqrt(P) at the node, mu = |grad v| / g at the node); the
scene's grid solves the second-order one (the cell-mean sqrt(P), the face stress ratio). In the
creeping tail the nodal ratio overestimates mu (docs/numerics.md, "The stress ratio at a
node"), its tail decays more slowly, and the second-order stage then moves ln g near the floor
by a few e-folds, about one per Newton step. This study solves each case twice, each in its
own process: with the stepping stones as they are (``nodal``) and with the face stress ratio
kept on them, only sqrt(P) nodal (``face``, by replacing ``stepping_stone_changes`` in the
child process; not an option of the package). Counts only: the Newton steps of every stage and
whether the solve converged; the times are printed but are not the point (one process after
the other, a 2-core machine). Also a 1 d sweep 30 -> 26 deg (warm starts from the nodal state).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
OUT = ROOT / "runs" / "bench" / "results"

CASES = [   # (label, --set assignments)
    ("W142 H140 21.7 deg 1 d", ["control.theta_deg=21.7", "geometry.spacing=1"]),
    ("W142 H140 23.7 deg 1 d", ["geometry.spacing=1"]),
    ("W142 H140 24 deg 1 d", ["control.theta_deg=24", "geometry.spacing=1"]),
    ("W142 H140 30 deg 1 d", ["control.theta_deg=30", "geometry.spacing=1"]),
    ("W200 H60 23.7 deg 1 d", ["geometry.W=200", "geometry.H=60", "geometry.spacing=1"]),
    ("W71 H71 23.7 deg 1 d", ["geometry.W=71", "geometry.H=71", "geometry.spacing=1"]),
    ("W19 H80 28 deg 1 d", ["geometry.W=19", "geometry.H=80", "control.theta_deg=28",
                            "geometry.spacing=1"]),
    ("W142 H140 23.7 deg 0.5 d", []),
    ("W142 H140 23.7 deg 0.25 d", ["geometry.spacing=0.25"]),
    ("W19 H20 28 deg 0.125 d", ["geometry.W=19", "geometry.H=20", "control.theta_deg=28",
                                "geometry.spacing=0.125"]),
    ("W142 H140 1 d sweep 30, 29.5, 28, 26 deg",
     ["geometry.spacing=1", "control.theta_deg=30", 'sweep.key="control.theta_deg"',
      "sweep.values=[30, 29.5, 28, 26]"]),
]
VARIANTS = ("nodal", "face")


def child(variant: str, sets: list[str], out: str):
    from ngfpetsc import cli, problem, solver
    if variant == "face":
        own = problem.stepping_stone_changes

        def face_kept(scene):
            changes = own(scene)
            changes.pop("solver.stress_ratio", None)
            return changes
        problem.stepping_stone_changes = face_kept
        solver.stepping_stone_changes = face_kept
    args = ["run", str(SCENE), "--no-plot", "-ngf_quiet", "--out", out]
    for s in sets:
        args += ["--set", s]
    try:
        cli.main(args)
    except SystemExit:
        pass


def stages_of(summary: dict) -> str:
    sv = summary["solver"]
    parts = []
    for lv in sv.get("levels", []):
        second = "source_sqrt_P" in lv or "stress_ratio" in lv
        phases = ", ".join(f"{p['phase']} {p['its']}" + ("" if p["converged"] else "!")
                           for p in lv.get("phases", []))
        parts.append(f"{lv['spacing'][0]:g}{' 2nd' if second else ''}: {phases}")
    return "; ".join(parts)


def one(variant: str, sets: list[str], tmp: Path) -> dict:
    out = tmp / variant
    try:
        r = subprocess.run([sys.executable, __file__, "--child", variant, "--out", str(out),
                            "--"] + sets, cwd=ROOT, capture_output=True, text=True,
                           timeout=1800)
    except subprocess.TimeoutExpired:
        return {"converged": False, "newton": 0, "stages": "timed out after 1800 s"}
    if not (out / "sweep.json").exists() and not (out / "summary.json").exists():
        last = (r.stderr.strip().splitlines() or ["no output"])[-1]
        return {"converged": False, "newton": 0, "stages": f"no result ({last})"}
    if (out / "sweep.json").exists():
        rows = json.loads((out / "sweep.json").read_text())["rows"]
        return {"converged": all(r["converged"] for r in rows),
                "newton": sum(r["snes_its"] for r in rows),
                "stages": ", ".join(f"{r['value']:g} deg: {r['snes_its']}"
                                    + ("" if r["converged"] else " (failed)") for r in rows)}
    summary = json.loads((out / "summary.json").read_text())
    sv = summary["solver"]
    return {"converged": sv["converged"], "newton": sv["snes_its_total"],
            "stages": stages_of(summary), "solve_s": round(sv["wall_time_s"], 2)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    ap.add_argument("sets", nargs="*", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child, a.sets, a.out)
        return
    import tempfile
    from ngfpetsc.output import write_json_and_markdown
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, sets in CASES:
            row = {"case": label}
            for variant in VARIANTS:
                row[variant] = one(variant, sets, Path(tmp) / label.replace(" ", "_"))
            rows.append(row)
            print(label, {v: (row[v]["newton"], row[v]["converged"]) for v in VARIANTS},
                  flush=True)
    md = ["# The stepping stones' stress ratio: nodal (as solved) against face",
          "",
          "`python runs/bench/stepping_stones.py`: Newton steps of every stage (`!`: the phase "
          "stopped without converging; `2nd`: the second-order stage), each case in its own "
          "process, one after the other. `face` keeps the face stress ratio on the stepping "
          "stones (only sqrt(P) nodal); it is not an option of the package.",
          "",
          "| case | nodal: Newton | nodal: stages | face: Newton | face: stages |",
          "|---|---|---|---|---|"]
    for r in rows:
        cells = []
        for v in VARIANTS:
            x = r[v]
            cells += [f"{x['newton']}" + ("" if x["converged"] else " (failed)"), x["stages"]]
        md.append(f"| {r['case']} | " + " | ".join(cells) + " |")
    write_json_and_markdown(OUT, "stepping_stones", {"rows": rows}, "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
