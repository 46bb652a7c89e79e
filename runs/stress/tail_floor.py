"""Which robustness-matrix cases start from a column guess whose creeping tail reaches its
floor, and what the SER-3 pseudo-time rule did to each class.

    python runs/stress/tail_floor.py    # a few seconds: columns only, no solve

For every case of ``matrix.py`` the column of the cold start (``column.column_profile`` with
the guess's wall drag, ``column.centre_drag_factor``, on the first grid level's depth rows,
dz = max(1 d, the scene's dz)) is built as ``guess.initial_guess`` builds it, before its
floor: the span of its g in e-folds and the number of rows below the floor (1e-12 of its
maximum, ``-ngf_guess_floor``). The SER-3 rule with the floor at 1e-24 is the remedy of the
e-fold gap of a floored tail (docs/numerics.md, "The cold start"); the table sets each case's
Newton steps in ``results/before_deep_tail/matrix.json`` (the default before the deep-tail
rule, ``pseudo_transient.DEEP_TAIL_RULE``, which this study led to) against
``results/direct_cold_level_ser3/matrix.json`` (the cold level factorised, the SER-3 rule),
``results/direct_cold_level/matrix.json`` (factorised alone) and
``results/ser3_now/matrix.json`` (the SER-3 rule with the default's multigrid). Writes
``runs/stress/results/tail_floor.{json,md}``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

import matrix

RESULTS = Path(__file__).resolve().parent / "results"
FLOOR = 1e-12


def column_tail(sets: list[str]) -> dict:
    """The span (e-folds) of the g of the case's cold start and its rows below FLOOR max g:
    the solver's own first stage (``sequencing.levels`` from 1 d, ``solver.depth_plan``) and
    guess (``guess.initial_guess``, the scene's kind, floored at 0 instead of FLOOR), on the
    centre line."""
    from petsc4py import PETSc
    from ngfpetsc import config
    from ngfpetsc.scene import load_scene
    from ngfpetsc.guess import initial_guess
    from ngfpetsc.sequencing import levels
    from ngfpetsc.solver import depth_plan, scene_grid, start_scene
    from ngfpetsc.strategy import Strategy
    sc = load_scene(matrix.BASE, sets)
    geo, cfg = sc.geometry, config.read(sc.solver)
    dx, dz = levels(geo.W, geo.H, geo.dx, geo.dz, coarsest=1.0)[0]
    H = depth_plan(sc, dz, cfg.depth_continuation)[0]
    grid = scene_grid(sc, H, dx, dz, comm=PETSc.COMM_SELF)
    problem = Strategy(cfg).problem(start_scene(sc), grid)
    X = initial_guess(problem, drag_factor=cfg.guess_drag, kind=cfg.initial_guess, floor=0.0)
    lng = grid.gather(X)[..., 1]                       # (ell, ln g), the full width
    g = np.exp(lng[:, lng.shape[1] // 2])              # the centre line
    X.destroy()
    return {"first_stage": [dx, dz, H], "span_efolds": round(math.log(g.max() / g.min()), 1),
            "rows_below_floor": int(np.sum(g < FLOOR * g.max())), "rows": len(g)}


def compare(group: list, base: str, other: str) -> str:
    """How many cases of ``group`` take fewer, more, the same Newton steps in ``other`` than
    in ``base``, counting a case that converges in one and fails in the other apart."""
    fewer = more = same = 0
    flips = []
    for r in group:
        ok_b, ok_o = r[f"converged_{base}"], r[f"converged_{other}"]
        if ok_b != ok_o:
            flips.append(f"{r['case']} {'converges' if ok_o else 'fails'}")
        elif ok_b:
            d = r[f"newton_{other}"] - r[f"newton_{base}"]
            fewer, more, same = fewer + (d < 0), more + (d > 0), same + (d == 0)
    failing = sum(1 for r in group if not r[f"converged_{base}"] and not r[f"converged_{other}"])
    return (f"{fewer} fewer steps, {more} more, {same} the same"
            + (f", {failing} failing in both" if failing else "")
            + (f"; {', '.join(flips)}" if flips else ""))


def main():
    runs = {name: {r["case"]: r for r in json.loads((RESULTS / name / "matrix.json").read_text())}
            for name in ("direct_cold_level", "direct_cold_level_ser3", "ser3_now")}
    missing = [c[0] for c in matrix.CASES if any(c[0] not in t for t in runs.values())]
    if missing:
        raise SystemExit(f"cases missing from a matrix result: {', '.join(missing)}")
    now = {r["case"]: r for r in
           json.loads((RESULTS / "before_deep_tail" / "matrix.json").read_text())}
    rows = []
    for label, sets, *_ in matrix.CASES:
        row = {"case": label, **column_tail(sets),
               "newton_default": now[label].get("newton"),
               "converged_default": now[label].get("converged")}
        for name, table in runs.items():
            row[f"newton_{name}"] = table[label].get("newton")
            row[f"converged_{name}"] = table[label].get("converged")
        rows.append(row)
    mark = lambda n, ok: f"{n}{'' if ok else ' (failed)'}"  # noqa: E731
    md = ["`python runs/stress/tail_floor.py`: the cold start's g on the first stage (its "
          "grid and depth), before its floor (1e-12 of its maximum), and the Newton steps of each "
          "robustness-matrix case: the default before the deep-tail rule "
          "(`before_deep_tail`), the cold level factorised "
          "(`direct_cold_level`), factorised with the SER-3 rule (`direct_cold_level_ser3`), "
          "the SER-3 rule with the multigrid's steps (`ser3_now`).",
          "", "| case | first stage (dx, dz, H) | span of g, e-folds | rows below the floor "
          "| default | factorised | factorised, SER-3 | SER-3 |",
          "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [mark(r[f"newton_{k}"], r[f"converged_{k}"])
                 for k in ("default", "direct_cold_level", "direct_cold_level_ser3",
                           "ser3_now")]
        md.append(f"| {r['case']} | {', '.join(f'{x:g}' for x in r['first_stage'])} | "
                  f"{r['span_efolds']} | {r['rows_below_floor']} of {r['rows']} | "
                  + " | ".join(cells) + " |")
    for floored in (True, False):
        group = [r for r in rows if (r["rows_below_floor"] > 0) == floored]
        md += ["", f"{'Tail reaches the floor' if floored else 'Tail above the floor'}: "
               f"{len(group)} cases."]
        for base, other, what in (
                ("default", "direct_cold_level_ser3", "the SER-3 rule, factorised, against the "
                 "default"),
                ("direct_cold_level", "direct_cold_level_ser3", "the SER-3 rule, factorised, "
                 "against factorised alone"),
                ("default", "ser3_now", "the SER-3 rule with the multigrid's steps against the "
                 "default")):
            md.append(f"* {what}: " + compare(group, base, other))
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, "tail_floor", rows, "\n".join(md) + "\n", indent=2)
    print("\n".join(md))


if __name__ == "__main__":
    main()
