"""What paces the cold 1 d level: the one-e-fold bound of a Newton step in ln g.

    python runs/bench/cold_path.py        # about 2 min; counts, not timings

The cold 1 d level of W = 142, H = 140 (the cases of ``cold_start.py``) is solved alone on one
rank with ``-ngf_precheck_monitor``, which prints for every step the largest decrease of ln g
and its node. A Newton step in ln g lowers ln g by at most about one where the row is linear
in g (``ln g + (g* - g) / g >= ln g - 1``), so where the fluidity of the start lies decades
above the solution's, each step that sits at that bound moves the solve by one e-fold. The
study counts those steps and where they are, and repeats the level with the column guess's
tail floored lower (``-ngf_guess_floor``; 1e-12 of its maximum by default), which moves the
start's tail towards the solution's. Writes ``runs/bench/results/cold_path.{json,md}``.
"""
from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
ANGLES = (21.7, 23.7, 24.0)
FLOORS = (1e-12, 1e-16, 1e-20, 1e-30, 1e-40)   # the first is the default
AT_BOUND = -0.85     # a step whose largest ln g decrease is at or below this sits at the bound
STEP = re.compile(r"pre-check: domain \S+, step \S+, ln g change (\S+) "
                  r"\(x = (\S+), z = (\S+)\) to (\S+)")


def first_level_steps(stdout: str) -> list[dict]:
    """The monitor's steps of the first stage (up to the second-order stage's header)."""
    out = []
    for line in stdout.splitlines():
        if "last stage" in line:
            break
        m = STEP.search(line)
        if m:
            dmin, x, z, dmax = map(float, m.groups())
            out.append({"dmin": dmin, "x": x, "z": z, "dmax": dmax})
    return out


def solve(theta: float, floor: float) -> dict:
    from ngfpetsc.studies import run_cli
    out = Path(tempfile.mkdtemp(prefix="cold_path_"))
    r = run_cli(["run", SCENE, "--no-plot", "-options_left", "0", "--set", "geometry.spacing=1",
                 "--set", f"control.theta_deg={theta}", "-ngf_precheck_monitor",
                 "-ngf_guess_floor", f"{floor:g}"], out / "o", timeout=300.0)
    row = {"theta_deg": theta, "floor": floor, "exit": r.exit}
    if r.summary is not None:
        first = r.summary["solver"]["levels"][0]
        row.update(converged=first["converged"], newton=first["snes_its"],
                   phases=[f"{p['phase']}{' vi' if p.get('walls') else ''} {p['its']}"
                           f"{'' if p['converged'] else '!'}" for p in first["phases"]])
        if len(first["phases"]) == 1:        # the monitor's lines are one phase's steps
            steps = first_level_steps(r.stdout)
            bound = [s for s in steps if s["dmin"] <= AT_BOUND]
            row.update(steps=steps, at_bound=len(bound),
                       at_bound_wall=sum(s["x"] in (0.0, 142.0) for s in bound))
    shutil.rmtree(out, ignore_errors=True)
    return row


def main():
    rows = []
    for floor in FLOORS:
        for theta in ANGLES:
            row = solve(theta, floor)
            rows.append(row)
            print(f"floor {floor:g}, {theta} deg: {row.get('newton', '-')} Newton "
                  f"({', '.join(row.get('phases', ['failed']))}), at the bound "
                  f"{row.get('at_bound', '-')}", flush=True)

    def cell(r):
        if not r.get("converged"):
            return f"failed ({', '.join(r.get('phases', []))})"
        return f"{r['newton']} ({r['at_bound']} at the bound)" if "at_bound" in r else \
            f"{r['newton']} ({', '.join(r['phases'])})"

    md = ["# The cold 1 d level: the e-fold bound of ln g", "",
          "`python runs/bench/cold_path.py`: W = 142, H = 140, the cold 1 d level alone, one "
          "rank. Each cell: its Newton steps, and in brackets how many of them lowered ln g "
          f"somewhere by {-AT_BOUND:g} or more (the bound of a Newton step in ln g on a row "
          "linear in g is about 1).", "",
          "| guess floor | " + " | ".join(f"{t} deg" for t in ANGLES) + " |",
          "|---" * (len(ANGLES) + 1) + "|"]
    for floor in FLOORS:
        cells = [cell(next(r for r in rows if r["floor"] == floor and r["theta_deg"] == t))
                 for t in ANGLES]
        md.append(f"| {floor:g}{' (default)' if floor == FLOORS[0] else ''} | "
                  + " | ".join(cells) + " |")
    md += ["", "## Step by step, default floor", "",
           "Largest ln g decrease of each step, its node (x, z), and the largest increase.", ""]
    for t in ANGLES:
        r = next(r for r in rows if r["floor"] == FLOORS[0] and r["theta_deg"] == t)
        md += [f"**{t} deg** ({r.get('newton', '-')} steps; {r.get('at_bound_wall', '-')} of "
               f"the {r.get('at_bound', '-')} at the bound on the wall column):", "",
               "| step | decrease | x | z | increase |", "|---|---|---|---|---|"]
        md += [f"| {k + 1} | {s['dmin']:+.3g} | {s['x']:g} | {s['z']:g} | {s['dmax']:+.3g} |"
               for k, s in enumerate(r.get("steps", []))]
        md.append("")
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, "cold_path", rows, "\n".join(md))
    print("\n".join(md[:len(FLOORS) + 6]))


if __name__ == "__main__":
    main()
