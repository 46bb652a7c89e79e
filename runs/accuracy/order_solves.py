"""The solves of the order study (``order_study.py``): the paper scene W = 19, H = 20, 28 deg,
its variants and ladders, one solve per level in this process (pointwise_rtol 1e-10, one rank),
and the numbers each level keeps (Q*, v_max, the stick depth, v at fixed points, the fields)."""
from __future__ import annotations

import gc
import json
import time
from pathlib import Path

import numpy as np

from ngfpetsc import config, solver
from ngfpetsc.output import collect
from ngfpetsc.scene import load_scene
from ngfpetsc.strategy import Strategy

ROOT = Path(__file__).resolve().parents[2]

SCENE = ROOT / "runs/paper/fig2_theta28.0.toml"
RTOL = 1e-10
H_ISO = [0.5, 0.25, 0.125, 0.0625]
H_1D = [0.5, 0.25, 0.125, 0.0625, 0.03125]
FIXED = 0.5            # the spacing held fixed in the x and z ladders
DWR_MIN_H = 0.0625     # the dual-weighted-residual attribution for coarse h >= this

VARIANTS = {
    # name: (overrides, {ladder: spacings}, description)
    "paper": ({}, {"iso": H_ISO + [0.03125], "x": H_1D, "z": H_1D},
              "W = 19, H = 20, 28 deg, mu_w = 0.32 (stick below z = 14.0)"),
    "frictionless": ({"effects.walls": "frictionless", "effects.mu_w": None, "geometry.W": 2.0},
                     {"z": H_1D + [0.015625]},
                     "frictionless walls, x-invariant (one column, W = 2 d), 28 deg"),
    "slide_mu_w_0.1": ({"effects.mu_w": 0.1}, {"iso": H_ISO, "x": H_1D, "z": H_1D},
                       "mu_w = 0.1: the walls slide at every depth (no stick zone)"),
    "theta_26": ({"control.theta_deg": 26.0}, {"iso": H_ISO, "x": H_1D, "z": H_1D},
                 "theta = 26 deg (stick below z = 11.7)"),
    "W_40": ({"geometry.W": 40.0}, {"iso": H_ISO, "x": H_1D, "z": H_1D},
             "W = 40 d, 28 deg (wider: the walls matter less)"),
}




def scene_for(overrides: dict, spacing):
    sets = [f"geometry.spacing={json.dumps(spacing)}", f"solver.pointwise_rtol={RTOL}"]
    for k, v in overrides.items():
        sets.append(f"{k}=" if v is None else f"{k}={json.dumps(v)}")
    return load_scene(SCENE, sets)


def spacing_of(ladder: str, h: float):
    return {"iso": [h, h], "x": [h, FIXED], "z": [FIXED, h]}[ladder]



def solve_level(overrides: dict, spacing, replace_terms: dict | None = None) -> dict:
    """One level: the scene with ``overrides`` at ``spacing``; ``replace_terms``: terms put in
    place of the scheme's by name (an experiment, ``HeapFlowProblem``'s argument)."""
    sc = scene_for(overrides, spacing)
    t0 = time.perf_counter()
    strategy = Strategy(config.read(sc.solver), replace_terms=replace_terms)
    sol = solver.solve(sc, verbose=False, strategy=strategy)
    wall = time.perf_counter() - t0
    row = {"spacing": spacing, "converged": bool(sol.converged), "reason": sol.reason,
           "solve_s": round(wall, 2), "newton": int(sol.snes_its_total)}
    if sol.converged:
        d = collect(sol)
        s = d["scalars"]
        row.update({"Q_star": s["Q_star"], "v_max": s["v_max"]})
        w = (d["walls"] or {}).get("left")
        row["stick_from_depth"] = w["stick_from_depth"] if w else None
        row["_x"], row["_z"], row["_v"], row["_g"] = d["x"], d["z"], d["v"], d["g"]
        row["_scene"] = sc
        row["points"] = fixed_points(d["x"], d["z"], d["v"], sc.geometry.W, sc.geometry.H)
    sol = None
    gc.collect()
    return row




def point_list(W, H):
    return [(x, z) for x in (0.0, 1.0, 0.5 * W) for z in (1.0, 5.0, 10.0) if z < H and x <= W]


def fixed_points(x, z, v, W, H) -> dict:
    """v at fixed (x, z): x is a node of every grid here; cubic Lagrange in z."""
    out = {}
    for xp, zp in point_list(W, H):
        i = int(round(xp / (x[1] - x[0])))
        k = int(np.clip(np.searchsorted(z, zp) - 2, 0, z.size - 4))
        zz, vv = z[k:k + 4], v[k:k + 4, i]
        val = 0.0
        for a in range(4):
            la = np.prod([(zp - zz[b]) / (zz[a] - zz[b]) for b in range(4) if b != a])
            val += la * vv[a]
        out[f"v({xp:g},{zp:g})"] = float(val)
    return out


def solve_ladder(ov: dict, ladder: str, hs: list, tag: str, replace_terms=None) -> list[dict]:
    """The levels of one ladder (with their fields), up to the first that fails."""
    rows = []
    for h in hs:
        r = solve_level(ov, spacing_of(ladder, h), replace_terms)
        rows.append(r)
        print(f"[{tag} {ladder}] {r['spacing']}: {'ok' if r['converged'] else r['reason']} "
              f"{r['solve_s']:.1f} s Q* = {r.get('Q_star')}", flush=True)
        if not r["converged"]:
            break
    return rows


def strip(obj):
    """``obj`` without the keys that start with ``_`` (a level's fields and scene)."""
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if not k.startswith("_")}
    if isinstance(obj, list):
        return [strip(v) for v in obj]
    return obj
