"""How often the cold start's PTC fails: one scene's cold 1 d level from many roundoff-level
perturbations, on several rank counts, this tree against another commit.

    python runs/bench/cold_spread.py [--against COMMIT] [--theta 24] [--W 142 --H 140]
        [--ranks 1,3] [--perturbations 8]   # -> runs/bench/results/cold_spread_<case>.*
    python runs/bench/cold_spread.py --ranks 1,2,4 --perturbations 6 --name cold_spread_solvers \
        --variant 'lu: solver.preset=lu' --variant 'GMRES to 1e-6: -ksp_rtol 1e-6'

Each run is the scene at ``geometry.spacing = 1`` (the nodal 1 d level and its cell-mean
stage) started from the column guess multiplied by 1 + eps r (``-ngf_start_perturbation``,
eps = +-1e-10, +-2e-10, ... ), in its own process. Reported per code and rank count: the
Newton steps of the 1 d level in every run, how many runs needed the SNESVI fallback (a PTC
phase that failed), and the median. cold_start.py samples six scenes at two perturbations;
this samples one scene densely, which is what a fallback that strikes one run in ten needs.
``--variant 'label: options'`` (repeatable) adds a row per rank count for this tree with those
options after the scene's (``key=value`` items are ``--set``, the rest PETSc options).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
from contextlib import ExitStack
from pathlib import Path

from repeat import other_tree   # (this directory: the worktree of another commit)

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"


def one_run(root: Path, ranks: int, sets: list[str], eps: float, extra: tuple = ()) -> dict:
    from ngfpetsc.studies import run_cli
    with tempfile.TemporaryDirectory() as tmp:
        r = run_cli(["run", SCENE, "--no-plot", "-ngf_quiet", "-ngf_start_perturbation",
                     repr(eps)] + [a for item in sets for a in ("--set", item)] + list(extra),
                    Path(tmp) / "o", ranks=ranks, tree=root)
    if r.summary is None:
        return {"eps": eps, "converged": False, "newton": None, "fallback": None}
    s = r.summary
    first = s["solver"]["levels"][0]
    return {"eps": eps, "converged": s["solver"]["converged"], "newton": first["snes_its"],
            "fallback": any(not ph["converged"] for ph in first["phases"]),
            "phases": [f"{ph['phase']}{' vi' if ph.get('walls') else ''} {ph['its']}"
                       + ("" if ph["converged"] else "!") for ph in first["phases"]]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default=None)
    ap.add_argument("--theta", type=float, default=24.0)
    ap.add_argument("--W", type=float, default=142.0)
    ap.add_argument("--H", type=float, default=140.0)
    ap.add_argument("--ranks", default="1,3")
    ap.add_argument("--perturbations", type=int, default=8)
    ap.add_argument("--variant", action="append", default=[],
                    help="'label: options' run on this tree besides the default (repeatable)")
    ap.add_argument("--name", default=None, help="result file stem (default cold_spread_<case>)")
    a = ap.parse_args(argv)
    sets = [f"control.theta_deg={a.theta}", f"geometry.W={a.W}", f"geometry.H={a.H}",
            "geometry.spacing=1"]
    eps = [s * k * 1e-10 for k in range(1, a.perturbations // 2 + 1) for s in (1, -1)]
    with ExitStack() as stack:
        trees = [("now", ROOT, ())]
        if a.against:
            trees.append(("then", stack.enter_context(other_tree(a.against)), ()))
        for v in a.variant:
            label, colon, opts = v.partition(":")
            if not colon or label.strip() in ("now", "then") or not opts.split():
                ap.error(f"--variant {v!r}: expected 'label: options', a label other than "
                         "now and then")
            trees.append((label.strip(), ROOT, tuple(
                x for item in opts.split() for x in (("--set", item) if "=" in item else (item,)))))
        runs = []
        for e in eps:
            for ranks in [int(r) for r in a.ranks.split(",")]:
                for label, root, extra in trees:
                    r = dict(one_run(root, ranks, sets, e, extra), code=label, ranks=ranks)
                    runs.append(r)
                    print(f"{label} {ranks} rank(s) eps {e:+.0e}: {r['newton']} "
                          f"{r.get('phases')}", flush=True)
    case = f"W{a.W:g}_H{a.H:g}_theta{a.theta:g}"
    md = [f"`python runs/bench/cold_spread.py --theta {a.theta:g} --W {a.W:g} --H {a.H:g} --ranks "
          f"{a.ranks} --perturbations {a.perturbations}"
          f"{' --against ' + a.against if a.against else ''}"
          + (f" --name {a.name}" if a.name else "")
          + "".join(f" --variant '{v}'" for v in a.variant) + "`: the cold 1 d level, "
          f"start perturbations {', '.join(f'{e:+.0e}' for e in eps)}.", "",
          "| code | ranks | Newton of the 1 d level, per perturbation "
          "| runs with a failed PTC phase | median |",
          "|---|---|---|---|---|"]
    summary = {}
    for label, _, _ in trees:
        for ranks in [int(r) for r in a.ranks.split(",")]:
            rr = [r for r in runs if r["code"] == label and r["ranks"] == ranks]
            counts = [r["newton"] for r in rr if r["newton"] is not None]
            fails = sum(1 for r in rr if r["fallback"] or not r["converged"])
            summary[f"{label}_{ranks}"] = {"counts": counts, "failed_ptc": fails,
                                           "median": statistics.median(counts) if counts else None}
            md.append(f"| {label} | {ranks} | {', '.join(str(c) for c in counts)} | {fails} of "
                      f"{len(rr)} | {summary[f'{label}_{ranks}']['median']} |")
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, a.name or f"cold_spread_{case}",
                            {"summary": summary, "runs": runs},
                            "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
