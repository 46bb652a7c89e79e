"""Solver benchmark: presets x grids x ranks, side by side in one run.

    python runs/bench/bench.py [--quick] [--presets mg,lu,lu_v1,fieldsplit_hypre,...] [--ranks 1,2]
                               [--grids w19_0.5,w142_1] [--timeout 900] [--append]

Each configuration is one ``ngfpetsc run`` process (``mpiexec -n R`` for R > 1) with
``-log_view`` written to a file. From its ``summary.json`` and the log the benchmark takes:
unknowns, Newton iterations (finest level and all levels), Krylov iterations (total and per
Newton step), the time in residual evaluation (``ngfResidual``), Jacobian assembly
(``ngfJacobian``), preconditioner setup (``PCSetUp``) and Krylov solve (``KSPSolve``), the
total time, and the peak resident memory per rank (``summary.json``). Ratios are
taken within the same run: each preset against ``lu`` on the same grid and ranks, and 2 ranks
against 1 for the same preset and grid. Before a parallel run the machine's two-process
capacity is probed (``capacity``, ``ngfpetsc.studies.two_process_capacity``: about 2 when a
second process gets a whole core): an indicator of the spell the run fell in, not a bound.

Writes ``runs/bench/results/bench.json``, ``bench.md`` (the table) and ``bench.png``
(time per grid and preset), each atomically, after every configuration, so an interrupted
benchmark keeps what it measured.
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "runs" / "paper"

GRIDS = {   # name: (scene file, --set assignments)
    "w19_0.5": (PAPER / "fig2_theta28.0.toml", ["geometry.spacing=0.5"]),
    "w19_0.25": (PAPER / "fig2_theta28.0.toml", ["geometry.spacing=0.25"]),
    "w19_0.125": (PAPER / "fig2_theta28.0.toml", ["geometry.spacing=0.125"]),
    "w19_0.0625": (PAPER / "fig2_theta28.0.toml", ["geometry.spacing=0.0625"]),
    "w142_1": (PAPER / "fig3_w142_theta23.7.toml", ["geometry.spacing=1.0"]),
    "w142_0.5": (PAPER / "fig3_w142_theta23.7.toml", []),
    "w142_0.25": (PAPER / "fig3_w142_theta23.7.toml", ["geometry.spacing=0.25"]),
    "w142_0.125": (PAPER / "fig3_w142_theta23.7.toml", ["geometry.spacing=0.125"]),
    "w142_0.0625": (PAPER / "fig3_w142_theta23.7.toml", ["geometry.spacing=0.0625"]),
}
PRESETS = ("mg", "lu", "fieldsplit_hypre", "fieldsplit_gamg", "fieldsplit_hypre_telescope")
VARIANTS = {   # name: (preset, extra arguments): earlier strategies, measured beside the default
    # version one's solution strategy on today's code: SNESVI (RSLS) wall bounds, the row-scaled
    # merit alone, the full width (its slower Jacobian assembly is not reproduced)
    "lu_v1": ("lu", ["--set", "solver.complementarity=vi", "--set", "geometry.symmetry=none",
                     "-ngf_linesearch", "scaled"]),
}
QUICK_GRIDS = ("w19_0.5", "w19_0.25", "w19_0.125")
EVENTS = ("ngfResidual", "ngfJacobian", "PCSetUp", "KSPSolve", "SNESSolve")


def log_events(path: Path) -> dict:
    """Max-over-ranks times of the EVENTS from a -log_view file (its main log stage)."""
    from ngfpetsc.studies import log_stages
    if not path.exists():
        return {}
    main = log_stages(path.read_text()).get("Main Stage", {})
    return {name: main[name][1] for name in EVENTS if name in main}


def run_one(grid: str, preset: str, ranks: int, out_root: Path, timeout: float) -> dict:
    scene, sets = GRIDS[grid]
    tag = f"{grid}_{preset}_n{ranks}"
    out = out_root / "runs" / tag
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    log = out / "log_view.txt"
    base, extra = VARIANTS.get(preset, (preset, []))
    from ngfpetsc.studies import run_cli, two_process_capacity
    # how much of a second core the machine gives just before a parallel run: an indicator
    capacity = two_process_capacity() if ranks > 1 else None
    r = run_cli(["run", scene, "--no-plot", "-ngf_quiet", "--set", f"solver.preset={base}",
                 "-log_view", f":{log}"] + [a for s in sets for a in ("--set", s)] + extra,
                out / "o", ranks=ranks, timeout=timeout)
    err = f"timed out after {timeout:.0f} s" if r.exit is None else r.stderr
    row = {"grid": grid, "preset": preset, "ranks": ranks, "wall_s": round(r.seconds, 2),
           "exit": r.exit, "capacity": capacity}
    try:
        if r.summary is None:
            raise KeyError("no summary.json")
        s = r.summary
        sv = s["solver"]
        finest = sv["levels"][-1] if sv.get("levels") else {}
        row.update({
            "converged": sv["converged"], "reason": sv["reason"], "dofs": sv["dofs"],
            "newton_finest": finest.get("snes_its"), "newton_total": sv["snes_its_total"],
            "ksp_total": sv["ksp_its_total"], "Q_star": s.get("Q_star"),
            "solve_s": sv["wall_time_s"], "peak_rss_mb": sv.get("peak_rss_mb_per_rank"),
        })
        if sv["snes_its_total"]:
            row["ksp_per_newton"] = round(sv["ksp_its_total"] / sv["snes_its_total"], 1)
        row["finest_s"] = finest.get("wall_time_s")
        # Krylov iterations of every Newton step, per level (min, max): the flatness target
        row["ksp_per_step"] = [[min(lv["ksp_per_step"]), max(lv["ksp_per_step"])]
                               for lv in sv.get("levels", []) if lv.get("ksp_per_step")]
    except KeyError:          # no summary.json, or an incomplete one
        row.update({"converged": False, "reason": (err or "").strip().splitlines()[-1:] or ["?"]})
    row.update({k: v for k, v in log_events(log).items()})
    return row


def add_ratios(rows: list[dict]):
    index = {(r["grid"], r["preset"], r["ranks"]): r for r in rows}
    for r in rows:
        ref = index.get((r["grid"], "lu", r["ranks"]))
        if ref and ref.get("converged") and r.get("converged"):
            r["time_vs_lu"] = round(r["solve_s"] / ref["solve_s"], 3)
        one = index.get((r["grid"], r["preset"], 1))
        if r["ranks"] > 1 and one and one.get("converged") and r.get("converged"):
            r["speedup_vs_1_rank"] = round(one["solve_s"] / r["solve_s"], 3)


def markdown(rows: list[dict]) -> str:
    cols = [("grid", "s"), ("preset", "s"), ("ranks", "d"), ("dofs", "d"), ("converged", ""),
            ("newton_finest", "d"), ("newton_total", "d"), ("ksp_per_newton", ".1f"),
            ("ngfResidual", ".2f"), ("ngfJacobian", ".2f"), ("PCSetUp", ".2f"),
            ("KSPSolve", ".2f"), ("finest_s", ".2f"), ("solve_s", ".2f"), ("peak_rss_mb", ".0f"),
            ("time_vs_lu", ".2f"),
            ("speedup_vs_1_rank", ".2f"), ("capacity", ".2f"), ("ksp_per_step", "steps"),
            ("Q_star", ".10g")]
    head = "| " + " | ".join(c for c, _ in cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = ""
    for r in rows:
        cells = []
        for c, f in cols:
            x = r.get(c)
            if f == "steps":    # per level: min-max Krylov iterations of a Newton step
                cells.append(", ".join(f"{a}-{b}" for a, b in x) if x else "")
                continue
            cells.append("" if x is None else (format(x, f) if f else str(x)))
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


def plot(rows: list[dict], path: Path):
    """Log-log: (a) solve time and (b) peak memory per rank against unknowns, per preset and
    ranks; lines join the W = 142 grids, the W = 19 grid is an open marker of the same colour."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from ngfpetsc.output import savefig
    from ngfpetsc.plotting import STYLE, panel_letter
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(7.4, 3.3))
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        configs = sorted({(r["preset"], r["ranks"]) for r in rows})
        for c, (preset, ranks) in enumerate(configs):
            colour = colours[c % len(colours)]
            for ax, key in zip(axes, ("solve_s", "peak_rss_mb")):
                ok = [r for r in rows if r["preset"] == preset and r["ranks"] == ranks
                      and r.get("converged") and r.get(key)]
                wide = sorted((r["dofs"], r[key]) for r in ok if r["grid"].startswith("w142"))
                narrow = [(r["dofs"], r[key]) for r in ok if not r["grid"].startswith("w142")]
                if wide:
                    ax.loglog(*zip(*wide), "o-" if ranks == 1 else "s--", color=colour,
                              label=f"{preset.replace('_', ' ')}, {ranks} rank"
                                    + ("s" if ranks > 1 else ""))
                if narrow:
                    ax.loglog(*zip(*narrow), "o" if ranks == 1 else "s", mfc="none",
                              color=colour)
        for ax, label, letter in zip(axes, ("solve time [s]", "peak memory per rank [MB]"),
                                     "ab"):
            ax.set_xlabel("unknowns solved (half width where mirrored)")
            ax.set_ylabel(label)
            panel_letter(ax, letter)
        handles, labels = axes[0].get_legend_handles_labels()
        handles += [Line2D([], [], color="0.3", marker="o", ls="-"),
                    Line2D([], [], color="0.3", marker="o", ls="none", mfc="none")]
        labels += [r"$W = 142d$, $H = 140d$ at $1, 0.5, 0.25, 0.125\,d$",
                   r"$W = 19d$ at $0.125\,d$"]
        fig.tight_layout(rect=(0, 0.2, 1, 1))
        fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=3)
        savefig(fig, path, dpi=160)
        plt.close(fig)


def main():
    from ngfpetsc.output import write_text_atomic   # (it imports PETSc: not at module level)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"grids {', '.join(QUICK_GRIDS)} only")
    ap.add_argument("--grids", default=None, help="comma-separated grid names: " + ", ".join(GRIDS))
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per configuration")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "results"))
    ap.add_argument("--append", action="store_true",
                    help="keep the other configurations of an existing bench.json in --out")
    ap.add_argument("--replot", action="store_true",
                    help="only rewrite bench.md and bench.png from bench.json in --out")
    a = ap.parse_args()
    if a.replot:
        rows = json.loads((Path(a.out) / "bench.json").read_text())
        add_ratios(rows)
        write_text_atomic(Path(a.out) / "bench.json", json.dumps(rows, indent=2) + "\n")
        write_text_atomic(Path(a.out) / "bench.md", markdown(rows))
        plot(rows, Path(a.out) / "bench.png")
        return
    grids = a.grids.split(",") if a.grids else (QUICK_GRIDS if a.quick else tuple(GRIDS))
    unknown = [g for g in grids if g not in GRIDS]
    if unknown:
        ap.error(f"unknown grid(s) {', '.join(unknown)}; known: {', '.join(GRIDS)}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    configs = [(g, p, int(n)) for g in grids for n in a.ranks.split(",")
               for p in a.presets.split(",")]
    rows, t0 = [], time.perf_counter()
    if a.append and (out / "bench.json").exists():
        keys = set(configs)
        rows = [r for r in json.loads((out / "bench.json").read_text())
                if (r["grid"], r["preset"], r["ranks"]) not in keys]
    for k, (g, p, n) in enumerate(configs):
        row = run_one(g, p, n, out, a.timeout)
        rows.append(row)
        add_ratios(rows)
        left = (time.perf_counter() - t0) / (k + 1) * (len(configs) - k - 1)
        print(f"[{k + 1}/{len(configs)}] {g} {p} n={n}: "
              f"{'ok' if row.get('converged') else row.get('reason')} "
              f"{row.get('solve_s', float('nan')):.2f} s, Newton {row.get('newton_total')}, "
              f"KSP/Newton {row.get('ksp_per_newton')} (about {left / 60:.0f} min left)",
              flush=True)
        write_text_atomic(out / "bench.json", json.dumps(rows, indent=2) + "\n")
        write_text_atomic(out / "bench.md", markdown(rows))
        plot(rows, out / "bench.png")
    print(f"{len(rows)} configurations in {time.perf_counter() - t0:.0f} s -> {out / 'bench.md'}")


if __name__ == "__main__":
    main()
