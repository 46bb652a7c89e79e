"""How much of the wall drag the column guess should carry: the column against the 2-D flow.

    python runs/bench/guess_drag.py      # about 1 min

The cold start's guess is the width-averaged column with wall drag f mu_w / W copied to every
x (``guess.initial_guess``). With f = 1 (both walls carrying mu_w P at every depth) its flowing
layer is too thin at the centre of a wide channel: the 2-D flow is deeper there than at the
walls, and the start must move the yield surface by tens of cells. For each scene below this
study solves the 2-D problem at 1 d, measures the flowing depth of its centre line z_c (where
v falls below 1e-3 of its surface value), and finds by bisection the factor f whose column
has that flowing depth. It then fits the one-parameter law

    1 / f - 1 = K W / z_1,       z_1 the flowing depth of the full-drag column (f = 1),

(least squares through the origin): the centre's share of the drag falls as the channel gets
wider compared with the depth the walls would stop. Writes
``runs/bench/results/guess_drag.{json,md}``; ``column.CENTRE_DRAG_K`` is its K.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENES = [  # (W, H, theta_deg)
    (19.0, 20.0, 26.1), (19.0, 20.0, 28.0), (19.0, 80.0, 28.0), (40.0, 40.0, 26.0),
    (71.0, 71.0, 23.7), (142.0, 140.0, 21.7), (142.0, 140.0, 23.7), (142.0, 140.0, 24.0),
]
MU_W = 0.32


def matching_factor(z, dz, H, theta, m, W, target) -> float:
    """The drag factor f in [0.05, 2] whose column has flowing depth ``target`` (bisection:
    the column's flowing depth falls as f grows)."""
    from ngfpetsc.column import column_profile, flowing_depth
    lo, hi = 0.05, 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        v, _ = column_profile(z, dz, H, theta, m, wall_drag=mid * MU_W / W)
        if flowing_depth(z, v, H) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def main():
    from ngfpetsc.column import column_profile, flowing_depth
    from ngfpetsc.grid import gather_fields
    from ngfpetsc.output import write_json_and_markdown
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.solver import solve
    rows = []
    for W, H, theta in SCENES:
        sc = scene_from_dict({"geometry": {"W": W, "H": H, "spacing": 1.0},
                              "effects": {"walls": "friction", "mu_w": MU_W},
                              "control": {"theta_deg": theta},
                              "solver": {"preset": "mg", "source_sqrt_P": "node"}})
        sol = solve(sc, verbose=False)
        u = gather_fields(sol.grid, sol.X)
        z, m = sol.grid.z, sc.material
        v = u[..., 0]
        z_c = flowing_depth(z, v[:, v.shape[1] // 2], H)
        v1, _ = column_profile(z, 1.0, H, math.radians(theta), m, wall_drag=MU_W / W)
        z_1 = flowing_depth(z, v1, H)
        f = matching_factor(z, 1.0, H, math.radians(theta), m, W, z_c)
        rows.append({"W": W, "H": H, "theta_deg": theta, "converged": sol.converged,
                     "z_centre": z_c, "z_column_full_drag": z_1, "f_match": round(f, 4),
                     "W_over_z1": round(W / z_1, 4)})
        print(rows[-1], flush=True)
    # fit 1/f - 1 = K W / z_1 where the centre's flow stops above the floor (else any
    # f small enough matches and the row says nothing)
    used = [r for r in rows if r["z_centre"] < r["H"]]
    x = np.array([r["W_over_z1"] for r in used])
    y = np.array([1.0 / r["f_match"] - 1.0 for r in used])
    K = float(np.sum(x * y) / np.sum(x * x))
    for r in rows:
        r["f_law"] = round(1.0 / (1.0 + K * r["W_over_z1"]), 4)
    md = ["# The column guess's share of the wall drag (`runs/bench/guess_drag.py`)", "",
          f"Fit `1/f - 1 = K W / z_1` over {len(used)} scenes: **K = {K:.3f}**.", "",
          "| W | H | theta | 2-D centre flowing depth z_c | full-drag column z_1 | W / z_1 "
          "| f matching z_c | f of the law |", "|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['W']:g} | {r['H']:g} | {r['theta_deg']:g} | {r['z_centre']:g} | "
           f"{r['z_column_full_drag']:g} | {r['W_over_z1']:.2f} | {r['f_match']:.3f} | "
           f"{r['f_law']:.3f} |" for r in rows]
    write_json_and_markdown(RESULTS, "guess_drag", {"K": K, "rows": rows},
                            "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
