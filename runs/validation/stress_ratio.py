"""The stress ratio mu at a node: the faces' mean (the default) against |grad v| / g.

    python runs/validation/stress_ratio.py [--replot]

Every solve in this process, one rank, pointwise_rtol 1e-10, each scene with
``solver.stress_ratio = "face"`` and ``"node"`` (docs/numerics.md, "The stress ratio at a
node"):

* W = 142, H = 140, mu_w = 0.32 at 21.6996 deg (Q* = 4.4, docs/validation.md item 1) on
  [dx, dz] = [0.5, 0.5], [0.25, 0.5] and [0.5, 0.25]: which direction carries v_max's error;
* the paper scenes W = 19, H = 20 at 28 and 26.1 deg on 0.5, 0.25, 0.125, 0.0625 d: Q*,
  v_max, successive orders and the Richardson limit of the three finest levels;
* the frictionless column (H = 10, 24 deg; 10 to 160 cells) against the independent
  solutions of ``tests/reference.py`` (steady form: mu = tan(theta) exactly, g from its
  Green's function; dynamic form: its steady state by collocation): max errors of v and g
  relative to their maxima.

Writes ``runs/validation/results/stress_ratio.{json,md}``; ``--replot`` recomputes the
summaries and the markdown from the json without solving.
"""
from __future__ import annotations

import importlib.util
import math

import numpy as np

from results_io import ROOT, run, write_results

SCHEMES = ("face", "node")
W142_THETA = 21.6996
W142_SPACINGS = ([0.5, 0.5], [0.25, 0.5], [0.5, 0.25])
PAPER = {"28": ROOT / "runs" / "paper" / "fig2_theta28.0.toml",
         "26.1": ROOT / "runs" / "paper" / "fig2_theta26.1.toml"}
PAPER_SPACINGS = (0.5, 0.25, 0.125, 0.0625)
COLUMN_CELLS = (10, 20, 40, 80, 160)


def solve_scalars(path, sets):
    from ngfpetsc.scene import load_scene
    from ngfpetsc.studies import solve_and_collect
    r = solve_and_collect(load_scene(path, ["solver.pointwise_rtol=1e-10"] + sets))
    s = r.scalars
    return {"Q_star": s["Q_star"], "v_max": s["v_max"], "newton": int(r.solution.snes_its_total)}


def ladder_summary(values, spacings):
    d = [values[k] - values[k + 1] for k in range(len(values) - 1)]
    p = [math.log(abs(d[k] / d[k + 1])) / math.log(spacings[k] / spacings[k + 1])
         for k in range(len(d) - 1)]
    order = p[-1] if 0.5 < p[-1] < 4 else 2.0
    limit = values[-1] - d[-1] / (2.0**order - 1.0)
    return {"differences": d, "orders": p, "limit": limit,
            "errors_rel": [v / limit - 1.0 for v in values]}


def column_errors(scheme, form="steady"):
    from ngfpetsc.output import gather_state
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.solver import solve
    spec = importlib.util.spec_from_file_location("reference", ROOT / "tests" / "reference.py")
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    H, theta = 10.0, 24.0
    rows = []
    for n in COLUMN_CELLS:
        h = H / n
        sc = scene_from_dict({"geometry": {"W": 4 * h, "H": H, "spacing": h},
                              "control": {"theta_deg": theta},
                              "effects": {"walls": "frictionless", "form": form},
                              "solver": {"stress_ratio": scheme, "pointwise_rtol": 1e-10}})
        sol = solve(sc, verbose=False)
        u = gather_state(sol.grid, sol.X)
        if form == "steady":
            v_ref, g_ref = ref.nonlocal_column(sol.grid.z, H, math.radians(theta), sc.material)
        else:
            v_fun, g_fun, _ = ref.column_bvp(H, math.radians(theta), sc.material, "dynamic")
            v_ref, g_ref = v_fun(sol.grid.z), g_fun(sol.grid.z)
        rows.append({"cells": n,
                     "err_v": float(np.abs(u[:, 2, 0] - v_ref).max() / v_ref.max()),
                     "err_g": float(np.abs(u[:, 2, 1] - g_ref).max() / g_ref.max())})
    return rows


def replot():
    """The summaries and the markdown again from the committed json (no solves)."""
    import json
    from results_io import OUT
    data = json.loads((OUT / "stress_ratio.json").read_text())
    for by in data["paper"].values():
        for res in by.values():
            for k in ("Q_star", "v_max"):
                res[k] = ladder_summary([r[k] for r in res["levels"]], PAPER_SPACINGS)
    write_results("stress_ratio", data, markdown(data))


def main():
    import sys
    if "--replot" in sys.argv[1:]:
        return replot()
    data = {"w142": {}, "paper": {}, "column": {}, "column_dynamic": {}}
    for scheme in SCHEMES:
        data["w142"][scheme] = [
            dict(spacing=sp, **solve_scalars(PAPER["28"].parent / "fig3_w142_theta21.75.toml",
                                             [f"geometry.spacing={sp}".replace(" ", ""),
                                              f"control.theta_deg={W142_THETA}",
                                              f"solver.stress_ratio={scheme}"]))
            for sp in W142_SPACINGS]
        for name, path in PAPER.items():
            rows = [dict(spacing=sp, **solve_scalars(path, [f"geometry.spacing={sp}",
                                                           f"solver.stress_ratio={scheme}"]))
                    for sp in PAPER_SPACINGS]
            data["paper"].setdefault(name, {})[scheme] = {
                "levels": rows,
                **{k: ladder_summary([r[k] for r in rows], PAPER_SPACINGS)
                   for k in ("Q_star", "v_max")}}
        data["column"][scheme] = column_errors(scheme)
        data["column_dynamic"][scheme] = column_errors(scheme, "dynamic")
        print(f"{scheme} done", flush=True)
    write_results("stress_ratio", data, markdown(data))


def markdown(data) -> str:
    out = ["# The stress ratio at a node: faces' mean ('face') against |grad v| / g ('node')", "",
           f"## W = 142, H = 140, {W142_THETA} deg (Q* = 4.4): which direction carries "
           "the error", "",
           "| [dx, dz] | Q* face | v_max face | Q* node | v_max node |", "|---|---|---|---|---|"]
    for a, b in zip(data["w142"]["face"], data["w142"]["node"]):
        out.append(f"| {a['spacing']} | {a['Q_star']:.7f} | {a['v_max']:.7f} | "
                   f"{b['Q_star']:.7f} | {b['v_max']:.7f} |")
    for name, by in data["paper"].items():
        out += ["", f"## W = 19, H = 20, {name} deg", "",
                "| scheme | quantity | 0.5 d | 0.25 d | 0.125 d | 0.0625 d | orders | limit | "
                "relative errors |", "|---|---|---|---|---|---|---|---|---|"]
        for scheme, res in by.items():
            for k in ("Q_star", "v_max"):
                s = res[k]
                vals = " | ".join(f"{r[k]:.7f}" for r in res["levels"])
                out.append(f"| {scheme} | {k} | {vals} | "
                           + ", ".join(f"{p:.2f}" for p in s["orders"])
                           + f" | {s['limit']:.6f} | "
                           + ", ".join(f"{e:+.2e}" for e in s["errors_rel"]) + " |")
    for key, what in (("column", "steady form"), ("column_dynamic", "dynamic form")):
        if key not in data:
            continue
        out += ["", f"## Frictionless column (H = 10, 24 deg, {what}) against tests/reference.py",
                "", "| cells | err v face | err g face | err v node | err g node |",
                "|---|---|---|---|---|"]
        for a, b in zip(data[key]["face"], data[key]["node"]):
            out.append(f"| {a['cells']} | {a['err_v']:.3e} | {a['err_g']:.3e} | "
                       f"{b['err_v']:.3e} | {b['err_g']:.3e} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    run(main)
