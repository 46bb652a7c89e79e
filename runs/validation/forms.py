"""Steady against dynamic form: where an exact answer exists, and on the paper's Fig. 2 scenes.

    python runs/validation/forms.py

1. Frictionless walls (mu_w = 0, the x-invariant column) at the paper's H = 20 and angles
   26.1 and 28.0 deg: both forms solved as 1-D boundary-value problems by collocation
   (``scipy.integrate.solve_bvp``, ``tests/reference.column_bvp``, tolerance 1e-10) and by
   ngfpetsc on 0.25 and 0.125 d. The exact offsets Q*_dyn / Q*_st - 1 and
   v_dyn(0) / v_st(0) - 1 are the model's; ngfpetsc's must converge to them.
2. The paper scenes (W = 19, H = 20, mu_w = 0.32, ``runs/paper/fig2_theta*.toml``) on 0.25 and
   0.125 d: steady form, dynamic form with t_0 = 1 and t_0 = 10 (TS to 1000 t_0). Reported:
   Q*, v_max, the offsets, max |v_wall,dyn - v_wall,st| / max v_wall,st, the final rate
   max |t_0 d ln g / dt|, and the largest difference between the two t_0 runs relative to
   max v.

Writes ``runs/validation/results/forms.{json,md}``.
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from results_io import ROOT, run, write_results  # noqa: E402

sys.path.insert(0, str(ROOT / "tests"))     # reference.py: the independent solver of the tests
ANGLES = ("26.1", "28.0")
SPACINGS = (0.25, 0.125)


def solve(sc):
    from ngfpetsc.output import collect
    from ngfpetsc.solver import solve as ngf_solve
    t0 = time.perf_counter()
    sol = ngf_solve(sc, verbose=False)
    if not sol.converged:
        raise RuntimeError(f"{sc.name}: {sol.reason}")
    d = collect(sol)
    d["time_s"] = time.perf_counter() - t0
    d["rate_max"] = (sol.dynamic or {}).get("rate_max")
    return d


def column_rows() -> list[dict]:
    from reference import column_bvp
    from ngfpetsc.scene import scene_from_dict
    rows = []
    for angle in ANGLES:
        th = math.radians(float(angle))
        exact = {}
        for form in ("steady", "dynamic"):
            v, _, Q = column_bvp(20.0, th, _material(), form)
            exact[form] = {"Q_star": Q, "v_surface": float(v(0.0))}
        row = {"theta_deg": float(angle), "exact": exact,
               "exact_Q_offset": exact["dynamic"]["Q_star"] / exact["steady"]["Q_star"] - 1,
               "exact_v_surface_offset":
                   exact["dynamic"]["v_surface"] / exact["steady"]["v_surface"] - 1}
        for sp in SPACINGS:
            got = {}
            for form in ("steady", "dynamic"):
                sc = scene_from_dict({"geometry": {"W": 4 * sp, "H": 20.0, "spacing": sp},
                                      "control": {"theta_deg": float(angle)},
                                      "effects": {"walls": "frictionless", "form": form}})
                d = solve(sc)
                got[form] = {"Q_star": d["scalars"]["Q_star"], "v_surface": d["scalars"]["v_max"]}
            row[f"ngf_{sp:g}"] = got
            row[f"ngf_{sp:g}_Q_offset"] = got["dynamic"]["Q_star"] / got["steady"]["Q_star"] - 1
            row[f"ngf_{sp:g}_v_surface_offset"] = (got["dynamic"]["v_surface"]
                                                   / got["steady"]["v_surface"] - 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def _material():
    from ngfpetsc.rheology import Material
    return Material()


def paper_rows() -> list[dict]:
    from ngfpetsc.scene import load_scene
    rows = []
    for angle in ANGLES:
        for sp in SPACINGS:
            base = load_scene(ROOT / "runs" / "paper" / f"fig2_theta{angle}.toml",
                              [f"geometry.spacing={sp}"])
            st = solve(base)
            dyn = {t0: solve(base.replace(**{"effects.form": "dynamic", "effects.t0": t0}))
                   for t0 in (1.0, 10.0)}
            a, b = dyn[1.0], dyn[10.0]
            vw_st, vw_dy = st["profiles"]["v_wall"], a["profiles"]["v_wall"]
            row = {"theta_deg": float(angle), "spacing": sp,
                   "Q_star_steady": st["scalars"]["Q_star"],
                   "Q_star_dynamic": a["scalars"]["Q_star"],
                   "v_max_steady": st["scalars"]["v_max"], "v_max_dynamic": a["scalars"]["v_max"],
                   "Q_offset": a["scalars"]["Q_star"] / st["scalars"]["Q_star"] - 1,
                   "v_max_offset": a["scalars"]["v_max"] / st["scalars"]["v_max"] - 1,
                   "v_wall_max_diff_over_max": float(np.max(np.abs(vw_dy - vw_st)) / vw_st.max()),
                   "rate_max_t0_1": a["rate_max"], "rate_max_t0_10": b["rate_max"],
                   "t0_1_vs_10_max_diff_over_max_v":
                       float(np.max(np.abs(a["v"] - b["v"])) / a["v"].max()),
                   "dynamic_time_s": round(a["time_s"], 1)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def markdown(col: list[dict], paper: list[dict]) -> str:
    out = ["### Frictionless walls, H = 20: the exact offsets (collocation) and ngfpetsc's", "",
           "| theta | Q*_dyn/Q*_st - 1 exact | 0.25 d | 0.125 d | v_dyn(0)/v_st(0) - 1 exact "
           "| 0.25 d | 0.125 d |", "|---|---|---|---|---|---|---|"]
    for r in col:
        out.append(f"| {r['theta_deg']:g} | {r['exact_Q_offset']:.5f} "
                   f"| {r['ngf_0.25_Q_offset']:.5f} "
                   f"| {r['ngf_0.125_Q_offset']:.5f} | {r['exact_v_surface_offset']:.5f} "
                   f"| {r['ngf_0.25_v_surface_offset']:.5f} "
                   f"| {r['ngf_0.125_v_surface_offset']:.5f} |")
    out += ["", "### Paper scenes W = 19, H = 20, mu_w = 0.32", "",
            "| theta | spacing | Q* steady | Q* dynamic | Q* offset | v_max offset "
            "| max v_wall diff / max | final rate (t_0 = 1, 10) | t_0 = 1 vs 10 |",
            "|---|---|---|---|---|---|---|---|---|"]
    for r in paper:
        out.append(f"| {r['theta_deg']:g} | {r['spacing']:g} | {r['Q_star_steady']:.5f} "
                   f"| {r['Q_star_dynamic']:.5f} | {r['Q_offset']:.5f} | {r['v_max_offset']:.5f} "
                   f"| {r['v_wall_max_diff_over_max']:.5f} "
                   f"| {r['rate_max_t0_1']:.1e}, {r['rate_max_t0_10']:.1e} "
                   f"| {r['t0_1_vs_10_max_diff_over_max_v']:.1e} |")
    return "\n".join(out) + "\n"


def main():
    t0 = time.perf_counter()
    col, paper = column_rows(), paper_rows()
    write_results("forms", {"column": col, "paper": paper}, markdown(col, paper))
    print(f"forms: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    run(main)
