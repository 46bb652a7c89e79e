"""What sets the Newton count of the cold 1 d level: linear solver, grid, pseudo-time, start.

    python runs/bench/cold_anatomy.py     # about 3 min, one job at a time

One scene (W = 142, H = 140, 23.7 deg, the cold 1 d level solved alone, one rank, each run in
its own process like ``cold_start.py``) under changes that each isolate one suspect:

* the linear solves made exact (``lu``, or GMRES to 1e-8 instead of 1e-4): is the count the
  multigrid's inexactness?
* a coarser spacing in x at the same dz (1.48 and 2.03 d): is it the resolution?
* the pseudo-time controller (first step dtau_0, SER exponent): is it the step-size rule?
* a warm start from the 24 deg solution of the same grid (0.3 deg away): how far is the cold
  count from that of a start that already has the 2-D flow?

Writes ``runs/bench/results/cold_anatomy.{json,md}``.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from cold_start import ROOT, SCENE, phases_text, solve_first_level

RESULTS = ROOT / "runs" / "bench" / "results"
W, H, THETA = 142.0, 140.0, 23.7
VARIANTS = [   # (label, options)
    ("default (mg, GMRES to 1e-4)", []),
    ("exact linear solves: lu", ["--set", "solver.preset=lu"]),
    ("exact linear solves: GMRES to 1e-8", ["-ksp_rtol", "1e-8"]),
    ("dx = 1.48 d (48 columns), dz = 1 d", ["--set", f"geometry.spacing=[{71 / 48!r},1.0]"]),
    ("dx = 2.03 d (35 columns), dz = 1 d", ["--set", f"geometry.spacing=[{71 / 35!r},1.0]"]),
    ("dtau_0 = 3", ["-ngf_ptc_dtau0", "3"]),
    ("dtau_0 = 30", ["-ngf_ptc_dtau0", "30"]),
    ("SER exponent 1.5", ["-ngf_ptc_power", "1.5"]),
    ("SER exponent 3", ["-ngf_ptc_power", "3"]),
]


def warm_from(theta_from: float, extra: list) -> dict:
    """The 1 d level at THETA warm-started (``--initial``) from the solution at theta_from."""
    from ngfpetsc.studies import run_cli
    tmp = Path(tempfile.mkdtemp(prefix="cold_anatomy_"))
    base = ["run", SCENE, "--no-plot", "-ngf_quiet", "--set", f"geometry.W={W}",
            "--set", f"geometry.H={H}", "--set", "geometry.spacing=1"]
    try:
        start = run_cli(base + ["--set", f"control.theta_deg={theta_from}"], tmp / "from")
        if not start.ok:
            return {"converged": False, "reason": f"the start: {start.last_error}"}
        r = run_cli(base + ["--set", f"control.theta_deg={THETA}", "--initial", tmp / "from"]
                    + extra, tmp / "o")
        if r.summary is None:
            return {"converged": False, "reason": r.last_error}
        first = r.summary["solver"]["levels"][0]
        return {"converged": first["converged"], "newton": first["snes_its"],
                "seconds": round(first["wall_time_s"], 2),
                "phases": [{k: p[k] for k in ("phase", "its", "converged") if k in p}
                           for p in first.get("phases", [])]}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    rows = []
    for label, opts in VARIANTS:
        row = {"variant": label, "options": opts, **solve_first_level(W, H, THETA, 1, opts)}
        rows.append(row)
        print(f"{label}: {row.get('newton', '-')} Newton ({phases_text(row)})", flush=True)
    for label, extra in (("warm start from the 24 deg solution, to 1e-9", []),
                         ("warm start from the 24 deg solution, to 3e-3",
                          ["-ngf_pointwise_rtol", "3e-3"])):
        row = {"variant": label, "options": ["--initial"] + extra, **warm_from(24.0, extra)}
        rows.append(row)
        print(f"{label}: {row.get('newton', '-')} Newton ({phases_text(row)})", flush=True)
    md = ["# What sets the Newton count of the cold 1 d level", "",
          f"`python runs/bench/cold_anatomy.py`: W = {W:g}, H = {H:g}, {THETA} deg, the 1 d "
          "level alone on one rank (phases: `!` = stopped without converging, `vi` = the "
          "SNESVI fallback). A cold level stops at the intermediate tolerance 3e-3; a warm "
          "start is the scene's last nodal stage and converges to the scene's tolerance, 1e-9, "
          "or, in the last row, to 3e-3 like the cold level.", "",
          "| variant | Newton steps (phases) | s |", "|---|---|---|"]
    for r in rows:
        md.append(f"| {r['variant']} | {r.get('newton', '-')} ({phases_text(r)}) | "
                  f"{r.get('seconds', float('nan')):.2f} |")
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, "cold_anatomy", rows, "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
