"""v_max of the wide channel at Q* = 4.4: a grid ladder of the surface velocity.

    python runs/validation/vmax_surface.py [--spacings 1,0.5,0.25,0.125]

W = 142, H = 140, mu_w = 0.32 at the fixed angle theta = 21.6996 deg (the angle flow-rate
control finds for Q* = 4.4 on 0.5 d, docs/validation.md). For each spacing it reports

* Q* and v_max = v_surf(W/2), the surface value extrapolated from the two top cell centres
  (``1.5 v_0 - 0.5 v_1``, the reported definition, error (3/8) v'' dz^2);
* the same extrapolation from three rows (``(15 v_0 - 10 v_1 + 3 v_2) / 8``, error O(dz^3)),
  and the top cell-centre value v(W/2, dz/2) itself (first order in dz as a surface value);
* the centre-line profile v(W/2, z) at z = 0.5, 1, 2, 3 d (quadratic interpolation between
  cell centres, error O(dz^3));
* observed orders from successive differences, p = log2(|q_h - q_h/2| / |q_h/2 - q_h/4|), and
  the Richardson limit of the two finest levels with the observed (else design) order.

Writes ``runs/validation/results/vmax_surface.{json,md}``.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from results_io import ROOT, run, write_results  # noqa: E402

THETA_DEG = 21.6996
DEPTHS = (0.5, 1.0, 2.0, 3.0)


def quadratic_at(z: np.ndarray, f: np.ndarray, z0: float) -> float:
    """f at z0 from the quadratic through the three cell centres nearest to z0."""
    j = int(np.clip(np.searchsorted(z, z0) - 1, 0, z.size - 3))
    return float(np.polyval(np.polyfit(z[j:j + 3], f[j:j + 3], 2), z0))


def solve_level(spacing: float) -> dict:
    from ngfpetsc.quantities import interp_x
    from ngfpetsc.scene import load_scene
    from ngfpetsc.studies import solve_and_collect
    sc = load_scene(ROOT / "runs" / "paper" / "fig3_w142_theta21.75.toml",
                    [f"geometry.spacing={spacing}", f"control.theta_deg={THETA_DEG}",
                     "solver.pointwise_rtol=1e-9"])
    t0 = time.perf_counter()
    r = solve_and_collect(sc)
    sol, d = r.solution, r.data
    x, z, v = d["x"], d["z"], d["v"]
    vc = interp_x(x, v, 0.5 * float(x[-1] - x[0]))
    row = {"spacing": spacing, "Q_star": d["scalars"]["Q_star"], "v_max": d["scalars"]["v_max"],
           "v_max_3row": float((15 * vc[0] - 10 * vc[1] + 3 * vc[2]) / 8),
           "v_top_cell": float(vc[0]),
           "solve_s": round(time.perf_counter() - t0, 1), "newton": int(sol.snes_its_total)}
    for z0 in DEPTHS:
        row[f"v_center_z{z0:g}"] = quadratic_at(z, vc, z0)
    return row


def orders(rows: list[dict], key: str) -> dict:
    """Successive differences, observed orders and a Richardson limit of rows[key]."""
    q = [r[key] for r in rows]
    h = [r["spacing"] for r in rows]
    diffs = [q[k] - q[k + 1] for k in range(len(q) - 1)]
    p = [math.log(abs(diffs[k] / diffs[k + 1])) / math.log(h[k] / h[k + 1])
         if diffs[k + 1] != 0 else None for k in range(len(diffs) - 1)]
    order = p[-1] if p and p[-1] and 0.5 < p[-1] < 4 else 2.0
    r = h[-2] / h[-1]
    limit = q[-1] + (q[-1] - q[-2]) / (r**order - 1) if len(q) > 1 else None
    return {"values": q, "differences": diffs, "observed_order": p,
            "richardson_order_used": order, "richardson_limit": limit}


def table(rows: list[dict], study: dict) -> str:
    keys = ["Q_star", "v_max", "v_max_3row", "v_top_cell"] + [f"v_center_z{z:g}" for z in DEPTHS]
    lines = ["| spacing | Newton | solve s | " + " | ".join(keys) + " |",
             "|---" * (len(keys) + 3) + "|"]
    for r in rows:
        lines.append(f"| {r['spacing']:g} | {r['newton']} | {r['solve_s']} | "
                     + " | ".join(f"{r[k]:.6f}" for k in keys) + " |")
    lines += ["",
              "| quantity | successive differences | observed orders | Richardson limit (order) |",
              "|---|---|---|---|"]
    for k in keys:
        s = study[k]
        lines.append(f"| {k} | " + ", ".join(f"{x:.2e}" for x in s["differences"]) + " | "
                     + ", ".join("" if p is None else f"{p:.2f}" for p in s["observed_order"])
                     + f" | {s['richardson_limit']:.5f} ({s['richardson_order_used']:.2f}) |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacings", default="1,0.5,0.25,0.125")
    a = ap.parse_args()
    rows = []
    for sp in (float(s) for s in a.spacings.split(",")):
        rows.append(solve_level(sp))
        print(json.dumps(rows[-1]), flush=True)
    keys = [k for k in rows[0] if k not in ("spacing", "solve_s", "newton")]
    study = {k: orders(rows, k) for k in keys}
    write_results("vmax_surface", {"theta_deg": THETA_DEG, "levels": rows, "study": study},
                  f"W = 142, H = 140, mu_w = 0.32, theta = {THETA_DEG} deg, pointwise_rtol 1e-9\n\n"
                  + table(rows, study))


if __name__ == "__main__":
    run(main)
