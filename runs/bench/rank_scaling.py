"""Where two ranks gain least: PETSc's event times of one solve on 1 and 2 ranks, side by side.

    python runs/bench/rank_scaling.py [--repeats 3] [--set geometry.spacing=1] [--name N]
        # -> runs/bench/results/rank_scaling.{json,md} (or N.{json,md})   (about 1 min)

Runs ``runs/paper/fig3_w142_theta23.7.toml`` (default: at 1 d, the cold level whose 2-rank
gain decides the cold-start issue's target 2, and its second-order stage) with ``-log_view``
and ``-gmg_pc_mg_log`` (the multigrid's per-level events), on 1 and 2 ranks alternately,
``--repeats`` times, one run at a time, each pair after a probe of the machine's
two-process capacity (``ngfpetsc.studies.two_process_capacity``). Reported per event of
PETSc's log stages "Main Stage" and "MG Apply": the calls and the median over the repeats of
the slowest rank's time on each rank count, and the gain t_1 / t_2. An event that does not
gain is work every rank does whole (the multigrid's coarsest level, ``multigrid.ReplicatedLU``:
its set-up and solves are in "MGSmooth Level 0"), communication or a per-call cost.

Per pair it also reports what the rest of the solve gains, SNESSolve without "MGSmooth Level 0":
(t_1 - c_1) / (t_2 - c_2), the speed-up the whole solve would have if the coarsest level gained
as much as the rest (then t_2 = t_1 / gain of the rest), and t_1 / (t_2 - c_2), the speed-up if
the coarsest level cost nothing on two ranks: the most that making it parallel can buy. Both are
to be read against the pair's capacity.

The probe's pure-Python loop touches no memory; the solve does. So after each pair two copies
of the 1-rank run are started together, as two independent processes: 2 t_1 / max(t_a, t_b),
with t_1 the pair's 1-rank SNESSolve and t_a, t_b the copies', estimates the machine's capacity
for this solve's own work (2.0: two copies run as fast as one alone), which a 2-rank run does in
halves, adding its communication and the replicated coarsest level. An estimate, not a bound:
the copies hold twice the 2-rank run's memory (a 2-rank run may use the caches better), their
solves overlap only as far as their start-ups allow, and t_1 is from a moment before them (one
pair read 2.01).
"""
from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor
import json
import statistics
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
EVENTS = {   # stage: the events reported, in this order
    "Main Stage": ("SNESSolve", "SNESJacobianEval", "SNESFunctionEval", "SNESLineSearch",
                   "KSPSolve", "PCSetUp", "PCApply", "MatPtAPNumeric", "MatLUFactorNum",
                   "MatMult"),
    # (the coarsest level, 0, is set up lazily inside its first application: its gather,
    # MatRedundantMat, and factorisation, MatLUFactorNum, count in MG Apply)
    "MG Apply": ("MGSmooth Level 0", "MGSmooth Level 1", "MGSmooth Level 2", "MGSmooth Level 3",
                 "MGResid Level 1", "MGResid Level 2", "MGInterp Level 1", "MGInterp Level 2",
                 "PCSetUp", "MatLUFactorNum", "MatRedundantMat", "MatSolve", "MatMult",
                 "VecScatterEnd"),
}


def one_run(ranks: int, sets: list) -> dict:
    """One solve on ``ranks`` ranks with ``-log_view``: its Newton steps per stage and its
    event table (``studies.log_stages``)."""
    from ngfpetsc.studies import log_stages, run_cli
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "log_view.txt"
        r = run_cli(["run", SCENE, "--no-plot", "-ngf_quiet", "-gmg_pc_mg_log",
                     "-log_view", f":{log}"] + [a for s in sets for a in ("--set", s)],
                    Path(tmp) / "o", ranks=ranks)
        if not r.ok:
            raise RuntimeError(f"{ranks} rank(s): exit {r.exit}: {r.last_error}")
        levels = r.summary["solver"]["levels"]
        return {"ranks": ranks, "newton": [lv["snes_its"] for lv in levels],
                "events": log_stages(log.read_text())}


def rest_gains(one: dict, two: dict, together: list | None = None) -> dict:
    """The pair's gains: the whole solve's, t_1 / t_2 (SNESSolve), and the rest's, the same
    without the coarsest level's set-up and solves c (\"MGSmooth Level 0\"); with
    ``together`` (the SNESSolve times of two 1-rank copies run at once) the solve capacity
    2 t_1 / max(together).

    >>> run = lambda n, t, c: {"ranks": n, "capacity": 1.5, "events": {
    ...     "Main Stage": {"SNESSolve": (2, t)}, "MG Apply": {"MGSmooth Level 0": (9, c)}}}
    >>> g = rest_gains(run(1, 1.6, 0.2), run(2, 1.1, 0.2), together=[1.8, 2.0])
    >>> g["gain"], g["rest_gain"], g["free_level0_gain"], g["solve_capacity"]
    (1.455, 1.556, 1.778, 1.6)
    >>> rest_gains(run(1, 1.6, 0.2), {"ranks": 2, "capacity": 1.5, "events": {
    ...     "Main Stage": {"SNESSolve": (2, 1.1)}}})["rest_gain"] is None   # no multigrid
    True
    """
    assert (one["ranks"], two["ranks"]) == (1, 2)
    t1, t2 = (r["events"]["Main Stage"]["SNESSolve"][1] for r in (one, two))
    c1, c2 = (r["events"].get("MG Apply", {}).get("MGSmooth Level 0", (None, None))[1]
              for r in (one, two))
    out = {"capacity": one["capacity"], "gain": round(t1 / t2, 3), "rest_gain": None,
           "free_level0_gain": None, "level0_1": c1, "level0_2": c2,
           "solve_capacity": round(2.0 * t1 / max(together), 3) if together else None}
    if c1 is not None and c2 is not None:
        out.update(rest_gain=round((t1 - c1) / (t2 - c2), 3),
                   free_level0_gain=round(t1 / (t2 - c2), 3))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--set", action="append", default=None,
                    help="a scene key=value (default: geometry.spacing=1)")
    ap.add_argument("--name", default="rank_scaling", help="result file stem")
    ap.add_argument("--replot", action="store_true",
                    help="rewrite the tables from the runs kept in <name>.json, running nothing")
    args = ap.parse_args(argv)
    from ngfpetsc.output import write_json_and_markdown
    if args.replot:
        kept = json.loads((RESULTS / f"{args.name}.json").read_text())
        runs, sets = kept["runs"], kept["summary"]["sets"]
        args.repeats = kept["summary"]["repeats"]
        together = kept.get("together")      # (files written before the solve capacity)
    else:
        runs, sets, together = measure(args.repeats, args.set if args.set is not None
                                       else ["geometry.spacing=1"])
    summary, rows, md = tables(runs, sets, args.repeats, args.name, together)
    write_json_and_markdown(RESULTS, args.name, {"summary": summary, "rows": rows,
                                                 "runs": runs, "together": together}, md)
    print(md, end="")


def measure(repeats: int, sets: list) -> tuple[list, list, list]:
    """The runs: 1 and 2 ranks alternating, each pair after a capacity probe and followed by
    two 1-rank copies at once (their SNESSolve times, one list per pair)."""
    from ngfpetsc.studies import two_process_capacity
    runs, together = [], []
    for k in range(repeats):
        capacity = two_process_capacity()
        for ranks in (1, 2):
            r = dict(one_run(ranks, sets), capacity=capacity)
            runs.append(r)
            print(f"run {k + 1}, {ranks} rank(s): Newton {r['newton']}, SNESSolve "
                  f"{r['events']['Main Stage']['SNESSolve'][1]:.3f} s", flush=True)
        with ThreadPoolExecutor(2) as pool:      # (each copy is its own process)
            copies = list(pool.map(lambda _: one_run(1, sets), range(2)))
        together.append([c["events"]["Main Stage"]["SNESSolve"][1] for c in copies])
        print(f"run {k + 1}, two 1-rank copies at once: SNESSolve "
              + " and ".join(f"{t:.3f}" for t in together[-1]) + " s", flush=True)
    return runs, sets, together


def tables(runs: list, sets: list, repeats: int, name: str,
           together: list | None = None) -> tuple[dict, list, str]:
    """(summary, event rows, Markdown) of the runs; the Markdown opens with the command that
    wrote it.

    >>> run = lambda n: {"ranks": n, "capacity": 2.0, "newton": [19, 6], "events": {
    ...     "Main Stage": {"SNESSolve": (2, 3.0 / n)}}}
    >>> md = tables([run(1), run(2)], ["geometry.spacing=0.5"], 1, "scaling_0.5")[2]
    >>> md.split("`")[1]
    'python runs/bench/rank_scaling.py --repeats 1 --set geometry.spacing=0.5 --name scaling_0.5'
    """
    rows = []
    for stage, events in EVENTS.items():
        for event in events:
            per = {}
            for ranks in (1, 2):
                seen = [r["events"].get(stage, {}).get(event) for r in runs
                        if r["ranks"] == ranks]
                seen = [s for s in seen if s is not None]
                if seen:
                    per[ranks] = (seen[0][0], statistics.median(s[1] for s in seen))
            if per:
                gain = (round(per[1][1] / per[2][1], 2) if 1 in per and 2 in per and per[2][1]
                        else None)
                rows.append({"stage": stage, "event": event, "calls_1": per.get(1, (None,))[0],
                             "s_1": per.get(1, (None, None))[1],
                             "calls_2": per.get(2, (None,))[0],
                             "s_2": per.get(2, (None, None))[1], "gain": gain})
    capacities = [r["capacity"] for r in runs if r["ranks"] == 1 and r["capacity"] is not None]
    pairs = [rest_gains(runs[2 * k], runs[2 * k + 1], together[k] if together else None)
             for k in range(repeats)]
    copies = bool(together)      # (files written before the solve capacity have none)
    summary = {"scene": str(SCENE.relative_to(ROOT)), "sets": sets, "repeats": repeats,
               "newton": {str(r["ranks"]): r["newton"] for r in runs},
               "median_capacity": round(statistics.median(capacities), 2) if capacities else None,
               "pairs": pairs,
               "median_gain": round(statistics.median(p["gain"] for p in pairs), 3),
               **{f"median_{key}": (round(statistics.median(p[key] for p in pairs), 3)
                                    if all(p[key] is not None for p in pairs) else None)
                  for key in ("rest_gain", "free_level0_gain", "solve_capacity")}}

    def cell(x, fmt):
        return "" if x is None else format(x, fmt)
    from ngfpetsc.studies import command_line
    command = command_line(__file__, ["--repeats", repeats]
                           + [a for s in sets for a in ("--set", s)]
                           + ([] if name == "rank_scaling" else ["--name", name]))
    md = [f"`{command}`: `{summary['scene']}`, the default "
          "preset, 1 and 2 ranks alternating, one run at a time; each time the median over "
          "the repeats of the slowest rank's time (PETSc's `-log_view`, the multigrid's levels "
          "by `-gmg_pc_mg_log`; level 0 is the coarsest). Newton steps per stage: "
          + "; ".join(f"{k} rank(s) {v}" for k, v in summary["newton"].items())
          + f"; median two-process capacity {cell(summary['median_capacity'], '.2f')}.", "",
          "| stage | event | calls, 1 rank | s, 1 rank | calls, 2 ranks | s, 2 ranks | gain |",
          "|---|---|---|---|---|---|---|"]
    md += [f"| {r['stage']} | {r['event']} | {cell(r['calls_1'], 'd')} | {cell(r['s_1'], '.3f')} "
           f"| {cell(r['calls_2'], 'd')} | {cell(r['s_2'], '.3f')} | {cell(r['gain'], '.2f')} |"
           for r in rows]
    md += ["", "Per pair: the whole solve's gain (SNESSolve); the rest's, SNESSolve without "
           "the coarsest level (\"MGSmooth Level 0\"), which is the whole solve's gain if the "
           "coarsest level gained as much as the rest; and t_1 / (t_2 - c_2), the whole's gain "
           "if the coarsest level cost nothing on two ranks."
           + (" Solve capacity: 2 t_1 / max(t_a, t_b) with t_a, t_b the SNESSolve times of two "
              "1-rank copies run at once after the pair, an estimate of what the machine gave "
              "this solve's work in that spell." if copies else ""), "",
           "| pair | capacity | " + ("solve capacity | " if copies else "") + "SNESSolve gain "
           "| the rest's gain | level 0 free on 2 ranks | level 0, 1 rank s | level 0, 2 ranks s |",
           "|---|---|" + ("---|" if copies else "") + "---|---|---|---|---|"]
    md += [f"| {k + 1} | {cell(p['capacity'], '.2f')} | "
           + (f"{cell(p['solve_capacity'], '.2f')} | " if copies else "")
           + f"{p['gain']:.2f} "
           f"| {cell(p['rest_gain'], '.2f')} | {cell(p['free_level0_gain'], '.2f')} "
           f"| {cell(p['level0_1'], '.3f')} | {cell(p['level0_2'], '.3f')} |"
           for k, p in enumerate(pairs)]
    md += ["", f"Medians: the whole solve gains {summary['median_gain']:.2f}, the rest "
           f"{cell(summary['median_rest_gain'], '.2f')}, the whole with the coarsest level free "
           f"on two ranks {cell(summary['median_free_level0_gain'], '.2f')}; median capacity "
           f"{cell(summary['median_capacity'], '.2f')}"
           + (f", median solve capacity {cell(summary['median_solve_capacity'], '.2f')}"
              if copies else "") + "."]
    return summary, rows, "\n".join(md) + "\n"


if __name__ == "__main__":
    main()
