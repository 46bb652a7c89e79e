"""The phases of every solve of the paper's scenes: what the cold start and the warm solves cost.

    python runs/bench/paper_phases.py [--ranks 1,2]     # about 1 min per rank count
        # -> runs/bench/results/paper_phases.{json,md}
    python runs/bench/paper_phases.py --replot     # the tables again from the json

Runs each scene of ``runs/paper/*.toml`` cold with the default configuration (``ngfpetsc run``,
its own process, one at a time), on each rank count, and tabulates from its summary.json every
stage of the solve with its phases (newton, ptc, ``[snesvi]`` for the SNESVI fallback, ``(failed)``
for a phase that did not converge, ``(given up)`` for an attempt left for another route) and
their Newton steps: the final line's ``stages:``. A flow-rate-controlled scene (Fig. 3's Q*
targets) solves several angles (``control.history``): its first solve is cold, each later one
starts from an earlier one (warm on the same grid, interpolated from the coarser search's on
the scene's), and a warm start that fails is listed given up before the cold solve that took
its place; the second table lists each of its solves.
docs/numerics.md ("The cold start") quotes the first table; ``tests/test_docs.py`` checks it.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENES = sorted((ROOT / "runs" / "paper").glob("*.toml"))


def control_text(summary: dict) -> str:
    """The scene's control: ``theta = 23.7 deg`` or ``Q* = 15 (theta = 22.2598 deg)``.

    >>> control_text({"theta_deg": 23.7, "control": None})
    'theta = 23.7 deg'
    >>> control_text({"theta_deg": 22.259758, "control": {"Q_star_target": 15.0}})
    'Q* = 15 (theta = 22.2598 deg found)'
    """
    c = summary.get("control")
    if not c:
        return f"theta = {summary['theta_deg']:g} deg"
    return f"Q* = {c['Q_star_target']:g} (theta = {summary['theta_deg']:.4f} deg found)"


def one_scene(scene: Path, ranks: int) -> dict:
    """The scene's solve on ``ranks`` ranks: its control, stages, Newton steps, time and, under
    flow-rate control, each solve of the search."""
    from ngfpetsc.solution import stage_summary
    from ngfpetsc.studies import run_cli
    with tempfile.TemporaryDirectory() as tmp:
        r = run_cli(["run", scene, "--no-plot", "-ngf_quiet"], Path(tmp) / "o", ranks=ranks)
    row = {"scene": scene.stem, "ranks": ranks, "ok": r.ok}
    if not r.ok:
        return dict(row, error=f"exit {r.exit}: {r.last_error}")
    s = r.summary
    c = s.get("control") or {}
    return dict(row, control=control_text(s), Q_star=s["Q_star"],
                stages=stage_summary(s["solver"]["levels"]),
                newton=c.get("snes_its_total", s["solver"]["snes_its_total"]),
                seconds=round(c.get("wall_time_s", s["solver"]["wall_time_s"]), 2),
                solves=[{k: h[k] for k in ("theta_deg", "Q_star", "spacing", "snes_its",
                                           "wall_time_s", "stages")}
                        for h in c.get("history", [])])


def tables(rows: list, command: str) -> str:
    """The Markdown of the study: one row per scene and rank count, then the solves of the
    flow-rate-controlled scenes."""
    md = [f"`{command}`: each scene of `runs/paper/` solved cold with the default configuration, "
          "one process at a time. Stages as on the final line: each grid's phases with their "
          "Newton steps (`2nd order`: the scene's own equations on its grid, from the "
          "interpolated coarser solution, or from the nodal stage on the same grid where one "
          "precedes it; `warm`: a warm start). For a flow-rate-controlled "
          "scene the stages are its last solve's, and the Newton steps and time the whole "
          "search's.", "",
          "| scene | ranks | control | stages of the (last) solve | solves | Newton in all | s |",
          "|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["ok"]:
            md.append(f"| {r['scene']} | {r['ranks']} | | **failed**: {r['error']} | | | |")
            continue
        md.append(f"| {r['scene']} | {r['ranks']} | {r['control']} | {r['stages']} "
                  f"| {max(1, len(r['solves']))} | {r['newton']} | {r['seconds']:.2f} |")
    controlled = [r for r in rows if r["ok"] and r["solves"]]
    if controlled:
        md += ["", "The solves of the flow-rate-controlled scenes, in order: the first cold, "
               "each later one from an earlier one (`warm` on the same grid; the first on the "
               "scene's grid from the coarser search's solution interpolated; a warm start that "
               "failed is listed `(given up)` before the cold solve that took its place):", "",
               "| scene | ranks | solve | theta deg | grid d | Q* | stages | s |",
               "|---|---|---|---|---|---|---|---|"]
        for r in controlled:
            for k, h in enumerate(r["solves"]):
                md.append(f"| {r['scene']} | {r['ranks']} | {k + 1} | {h['theta_deg']:.4f} "
                          f"| {h['spacing'][0]:g} | {h['Q_star']:.5g} | {h['stages']} "
                          f"| {h['wall_time_s']:.2f} |")
    return "\n".join(md) + "\n"


def command_of(ranks: list) -> str:
    """The command line that runs the study on ``ranks``.

    >>> command_of([1]), command_of([1, 2])
    ('python runs/bench/paper_phases.py', 'python runs/bench/paper_phases.py --ranks 1,2')
    """
    from ngfpetsc.studies import command_line
    return command_line(__file__, [] if ranks == [1] else ["--ranks", ",".join(map(str, ranks))])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ranks", default="1", help="comma-separated rank counts (default 1)")
    ap.add_argument("--replot", action="store_true",
                    help="rewrite the Markdown from the committed json, running nothing")
    args = ap.parse_args(argv)
    from ngfpetsc.output import write_json_and_markdown
    if args.replot:
        import json
        rows = json.loads((RESULTS / "paper_phases.json").read_text())
        ranks = sorted({r["ranks"] for r in rows})
        write_json_and_markdown(RESULTS, "paper_phases", rows, tables(rows, command_of(ranks)))
        return
    ranks = [int(n) for n in args.ranks.split(",")]
    command = command_of(ranks)
    rows = []
    for n in ranks:
        for scene in SCENES:
            rows.append(one_scene(scene, n))
            r = rows[-1]
            print(f"{scene.stem}, {n} rank(s): "
                  + (f"{r['newton']} Newton, {r['seconds']:.2f} s; {r['stages']}" if r["ok"]
                     else r["error"]), flush=True)
    md = tables(rows, command)
    write_json_and_markdown(RESULTS, "paper_phases", rows, md)
    print(md, end="")


if __name__ == "__main__":
    main()
