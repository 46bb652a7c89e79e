"""How much one timing on this machine can be trusted: the same solve repeated, 1 and 2 ranks
alternating.

    python runs/bench/repeat.py [--repeats 4] [--scene runs/paper/fig3_w142_theta23.7.toml]
        [--set key=value ...] [--name STEM]
        # -> runs/bench/results/repeat.{json,md} (or STEM.*; about 2 min for W = 142, 0.5 d)

Each run is its own ``python -m ngfpetsc run`` process (``ngfpetsc.studies.run_cli``, under
``mpiexec`` on 2 ranks; the default preset),
one after the other; the 1- and 2-rank runs alternate, so a slow spell of the machine (other
tenants of the host: steal time) hits both. Reported per run: the Newton iterations and seconds
of every stage and the solve time; then the median, the range and the median 1-to-2-rank
speed-up over the pairs. Before each pair the machine's two-process capacity is probed
(``ngfpetsc.studies.two_process_capacity``: about 2 when two CPU-bound processes run as fast
as one alone, about 1 when they share one core): an indicator of the spell, not a bound.

    python runs/bench/repeat.py --against <commit> [--repeats 4]
        [--set key=value ...] [--name STEM]  # -> runs/bench/results/repeat_against_<scene>.*

runs this tree and ``<commit>`` (a temporary git worktree) alternately, each on 1 and 2
ranks: the ratio now / then of the same scene in the same spell of the machine, which a
comparison with an older result file (another day, another load) cannot give.

    python runs/bench/repeat.py --with '-coarse_pc_gmg_direct_points 20000' [--repeats 4]
        [--set key=value ...] [--name STEM]  # -> runs/bench/results/<STEM>.*

does the same within this tree: with those PETSc options (now) and without them (then).
"""
from __future__ import annotations

import argparse
from contextlib import contextmanager, nullcontext
import shlex
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"


def one_run(scene: Path, ranks: int, root: Path = ROOT, sets=(), options=()) -> dict:
    """One solve of ``scene`` (``sets``: --set assignments; ``options``: PETSc options) with
    the package of the tree ``root``."""
    from ngfpetsc.studies import run_cli
    with tempfile.TemporaryDirectory() as tmp:
        r = run_cli(["run", scene, "--no-plot", "-ngf_quiet"]
                    + [a for item in sets for a in ("--set", item)] + list(options),
                    Path(tmp) / "o", ranks=ranks, tree=root)
    if not r.ok:
        raise RuntimeError(f"{scene} on {ranks} rank(s) in {root}: exit {r.exit}: {r.last_error}")
    s = r.summary
    levels = s["solver"]["levels"]
    return {"ranks": ranks, "newton": sum(lv["snes_its"] for lv in levels),
            "stages": [[lv["spacing"][0], lv["snes_its"], round(lv["wall_time_s"], 2)]
                       for lv in levels],
            # (the whole solve, as bench.py's solve_s; before, the sum of the stages' times)
            "solve_s": round(s["solver"]["wall_time_s"], 2), "Q_star": s["Q_star"],
            "peak_rss_mb_per_rank": s["solver"].get("peak_rss_mb_per_rank")}


def _median_known(values) -> float | None:
    """The median of the values that are not None (rounded to 0.01), or None."""
    known = [v for v in values if v is not None]
    return round(statistics.median(known), 2) if known else None


def _fmt(x: float | None) -> str:
    return "?" if x is None else f"{x:.2f}"


def main(argv=None):
    from ngfpetsc.studies import command_line
    command = command_line(__file__, sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--scene", default=str(ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"))
    pair = ap.add_mutually_exclusive_group()
    pair.add_argument("--against", default=None, help="a commit to run alternately with this tree")
    pair.add_argument("--with", dest="with_options", default=None,
                      help="PETSc options: this tree with them (now) against without (then)")
    ap.add_argument("--set", action="append", default=[],
                    help="a scene key=value")
    ap.add_argument("--ranks", default="1,2", help="rank counts (--against, --with)")
    ap.add_argument("--name", default=None, help="result file stem (default repeat, with "
                    "--against or --with repeat_against_<scene> or repeat_with_<scene>)")
    args = ap.parse_args(argv)
    args.scene = str(Path(args.scene).resolve())
    if args.against or args.with_options:
        return against(args, command)
    from ngfpetsc.studies import two_process_capacity
    runs = []
    for k in range(args.repeats):
        capacity = two_process_capacity()
        for ranks in (1, 2):
            r = dict(one_run(Path(args.scene), ranks, sets=args.set),
                     two_process_capacity=capacity)
            runs.append(r)
            print(f"repeat {k + 1} ranks {ranks}: {r['solve_s']:.2f} s, Newton {r['newton']}, "
                  f"stages {r['stages']}", flush=True)
    t1 = [r["solve_s"] for r in runs if r["ranks"] == 1]
    t2 = [r["solve_s"] for r in runs if r["ranks"] == 2]
    summary = {"scene": str(Path(args.scene).relative_to(ROOT)), "sets": args.set,
               "repeats": args.repeats,
               "median_1": statistics.median(t1), "range_1": [min(t1), max(t1)],
               "median_2": statistics.median(t2), "range_2": [min(t2), max(t2)],
               "median_speedup": round(statistics.median(a / b for a, b in zip(t1, t2)), 2),
               "median_two_process_capacity": _median_known(
                   r["two_process_capacity"] for r in runs)}
    md = [f"`{command}`: `{summary['scene']}`, the scene's preset "
          f"(unless a --set changes it), 1 and 2 ranks alternating, {args.repeats} times. "
          "Capacity: the machine's two-process capacity probed before the pair (2.0: a whole "
          "core for the second process).", "",
          "| run | ranks | Newton | stages (spacing, Newton, s) | solve s | capacity |",
          "|---|---|---|---|---|---|"]
    md += [f"| {i // 2 + 1} | {r['ranks']} | {r['newton']} | "
           + "; ".join(f"{a:g}: {b}, {c:.2f}" for a, b, c in r["stages"])
           + f" | {r['solve_s']:.2f} | {_fmt(r['two_process_capacity'])} |"
           for i, r in enumerate(runs)]
    md += ["", f"1 rank: median {summary['median_1']:.2f} s (range {min(t1):.2f} to "
           f"{max(t1):.2f}); 2 ranks: median {summary['median_2']:.2f} s (range {min(t2):.2f} "
           f"to {max(t2):.2f}); median speed-up of the pairs {summary['median_speedup']:.2f}x; "
           f"median two-process capacity {_fmt(summary['median_two_process_capacity'])}."]
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, args.name or "repeat", {"summary": summary, "runs": runs},
                            "\n".join(md) + "\n")
    print("\n".join(md))


@contextmanager
def other_tree(commit: str):
    """A temporary git worktree of ``commit`` (its path), removed afterwards."""
    import shutil
    root = Path(tempfile.mkdtemp(prefix="ngf_tree_")) / "tree"
    subprocess.run(["git", "worktree", "add", "--detach", str(root), commit], cwd=ROOT,
                   check=True, capture_output=True)
    try:
        yield root
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(root)], cwd=ROOT,
                       capture_output=True)
        shutil.rmtree(root.parent, ignore_errors=True)


def against(args, command: str):
    """This tree and ``args.against`` alternately, 1 and 2 ranks, or this tree with and
    without ``args.with_options`` (module docstring)."""
    options = tuple(shlex.split(args.with_options)) if args.with_options else ()
    with (other_tree(args.against) if args.against else nullcontext(ROOT)) as then_root:
        runs = []
        rank_list = [int(r) for r in args.ranks.split(",")]
        for k in range(args.repeats):
            for ranks in rank_list:
                for label, root, opts in (("now", ROOT, options), ("then", then_root, ())):
                    r = dict(one_run(Path(args.scene), ranks, root, args.set, opts), code=label)
                    runs.append(r)
                    print(f"repeat {k + 1} ranks {ranks} {label}: {r['solve_s']:.2f} s, "
                          f"Newton {r['newton']}", flush=True)
    summary = {"scene": str(Path(args.scene).relative_to(ROOT)), "repeats": args.repeats,
               "against": args.against, "with": args.with_options, "sets": args.set}
    pair = (f"this tree (now) and {args.against} (then)" if args.against else
            f"this tree with `{args.with_options}` (now) and without (then)")
    md = [f"`{command}`: `{summary['scene']}`, "
          f"the scene's preset (unless a --set changes it), {pair} alternating, "
          f"{args.ranks} ranks, {args.repeats} times.", "",
          "| ranks | code | Newton | median solve s | range s | peak MB per rank | Q* |",
          "|---|---|---|---|---|---|---|"]
    for ranks in rank_list:
        t = {c: [r["solve_s"] for r in runs if r["ranks"] == ranks and r["code"] == c]
             for c in ("now", "then")}
        pairs = [a / b for a, b in zip(t["now"], t["then"])]
        summary[f"ranks_{ranks}"] = {
            "median_now": statistics.median(t["now"]), "median_then": statistics.median(t["then"]),
            "median_ratio_now_over_then": round(statistics.median(pairs), 3)}
        for c in ("now", "then"):
            rr = [r for r in runs if r["ranks"] == ranks and r["code"] == c]
            rss = max(r["peak_rss_mb_per_rank"] or 0 for r in rr)
            md.append(f"| {ranks} | {c} | {rr[0]['newton']} | {statistics.median(t[c]):.2f} | "
                      f"{min(t[c]):.2f} to {max(t[c]):.2f} | {rss:.0f} | {rr[0]['Q_star']:.10g} |")
    md += [""] + [f"{ranks} rank(s): median of the paired ratios now / then "
                  f"{summary[f'ranks_{ranks}']['median_ratio_now_over_then']:.3f}"
                  for ranks in rank_list]
    from ngfpetsc.output import write_json_and_markdown
    name = args.name or f"repeat_{'against' if args.against else 'with'}_{Path(args.scene).stem}"
    write_json_and_markdown(RESULTS, name, {"summary": summary, "runs": runs},
                            "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
