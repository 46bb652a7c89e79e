"""Which robustness-matrix cases start from a column guess whose creeping tail reaches its
floor, and what the SER-3 pseudo-time rule did to each class.

    python runs/stress/tail_floor.py    # a few seconds: columns only, no solve

For every case of ``matrix.py`` the column of the cold start (``column.column_profile`` with
the guess's wall drag, ``column.centre_drag_factor``, on the first grid level's depth rows,
dz = max(1 d, the scene's dz)) is built as ``guess.initial_guess`` builds it, before its
floor: the span of its g in e-folds and the number of rows below the floor (1e-12 of its
maximum, ``-ngf_guess_floor``). The SER-3 rule with the floor at 1e-24 is the remedy of the
e-fold gap of a floored tail (docs/numerics.md, "The cold start"); the table sets each case's
Newton steps in ``results/matrix.json`` (the default) against
``results/direct_cold_level_ser3/matrix.json`` (the cold level factorised, the SER-3 rule)
and ``results/direct_cold_level/matrix.json`` (factorised alone). Writes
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
    """The span (e-folds) of the cold start's column g and its rows below FLOOR max g."""
    from ngfpetsc.column import centre_drag_factor, column_profile
    from ngfpetsc.scene import load_scene
    from ngfpetsc.wall_laws import kind_of
    sc = load_scene(matrix.BASE, sets)
    geo, m = sc.geometry, sc.material
    dz = max(1.0, geo.dz)
    z = (np.arange(int(round(geo.H / dz))) + 0.5) * dz
    walls = kind_of(sc.effects.walls)
    f = centre_drag_factor(z, dz, geo.H, sc.theta, m, geo.W, sc.effects.mu_w) \
        if walls.stick_slip else None
    drag = walls.column_drag(sc.effects.mu_w, m.mu_s, geo.W, factor=1.0 if f is None else f)
    _, g = column_profile(z, dz, geo.H, sc.theta, m, wall_drag=drag)
    if not g.any():
        _, g = column_profile(z, dz, geo.H, sc.theta, m)
    pos = g[g > 0]
    return {"span_efolds": round(math.log(g.max() / pos.min()), 1),
            "rows_below_floor": int(np.sum(g < FLOOR * g.max())), "rows": len(z)}


def main():
    runs = {name: {r["case"]: r for r in json.loads((RESULTS / name / "matrix.json").read_text())}
            for name in ("direct_cold_level", "direct_cold_level_ser3")}
    now = {r["case"]: r for r in json.loads((RESULTS / "matrix.json").read_text())}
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
    md = ["`python runs/stress/tail_floor.py`: the cold start's column on the first grid "
          "level, before its floor (1e-12 of its maximum), and the Newton steps of each "
          "robustness-matrix case: the default, the cold level factorised "
          "(`direct_cold_level`), factorised with the SER-3 rule (`direct_cold_level_ser3`).",
          "", "| case | span of g, e-folds | rows below the floor | default | factorised "
          "| factorised, SER-3 |", "|---|---|---|---|---|---|"]
    for r in rows:
        cells = [mark(r[f"newton_{k}"], r[f"converged_{k}"])
                 for k in ("default", "direct_cold_level", "direct_cold_level_ser3")]
        md.append(f"| {r['case']} | {r['span_efolds']} | {r['rows_below_floor']} of {r['rows']} | "
                  + " | ".join(cells) + " |")
    for floored in (True, False):
        group = [r for r in rows if (r["rows_below_floor"] > 0) == floored]
        d = [r["newton_direct_cold_level_ser3"] - r["newton_default"] for r in group
             if r["newton_default"] is not None and r["newton_direct_cold_level_ser3"] is not None]
        md.append("")
        md.append(f"{'Tail reaches the floor' if floored else 'Tail above the floor'}: "
                  f"{len(group)} cases; with the SER-3 rule {sum(x < 0 for x in d)} fewer steps, "
                  f"{sum(x > 0 for x in d)} more, {sum(x == 0 for x in d)} the same.")
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, "tail_floor", rows, "\n".join(md) + "\n", indent=2)
    print("\n".join(md))


if __name__ == "__main__":
    main()
