"""No-slip walls: does the solution converge with the grid? (It does not, at the corner.)

    python runs/validation/no_slip_grid.py        # about 1 min

The paper scene W = 19, H = 20 with ``effects.walls = "no_slip"`` at 24 and 26 deg, each
solved cold on 1, 0.5, 0.25 and 0.125 d (26 deg on 0.25 d failed cold until the grid
sequence extrapolated ln g to the free surface; it is also reached by warm starts from 24 deg
in steps of 0.5 deg on the same grid, the same Q* by another path).
Reported per grid: Q*, v_max, the fluidity at the wall-surface corner node, the velocity of
the first node beside the wall in the top row, and the largest mu / mu_2.

At the corner the pressure, and with it the wall's shear stress (P / g) dv/dx, vanishes, so
a velocity jump at the wall costs nothing there: the fluidity of the corner node grows
without bound as the grid is refined, the first node beside the wall moves faster, and Q*
grows with it instead of converging. Writes ``runs/validation/results/no_slip_grid.{json,md}``.
"""
from __future__ import annotations

from results_io import ROOT, run, write_results

SCENE = "runs/paper/fig2_theta28.0.toml"
SPACINGS = (1.0, 0.5, 0.25, 0.125)
THETAS = (24.0, 26.0)
NO_SLIP = ["effects.walls=no_slip", "effects.mu_w="]


def measure(solved) -> dict:
    """The row of one solve (``studies.Solved``; only the reason where it did not converge)."""
    sol, d = solved.solution, solved.data
    if not sol.converged:
        return {"converged": False, "reason": sol.reason, "newton": sol.snes_its_total}
    return {"converged": True, "newton": sol.snes_its_total, "Q_star": d["scalars"]["Q_star"],
            "v_max": d["scalars"]["v_max"], "corner_g": float(d["g"][0, 0]),
            "v_beside_wall_top": float(d["v"][0, 1]),
            "max_mu_over_mu2": d["bounds"]["max_mu_over_mu2"]}


def solve_at(theta: float, spacing: float, X0=None):
    from ngfpetsc.scene import load_scene
    from ngfpetsc.studies import solve_and_collect
    sc = load_scene(ROOT / SCENE, NO_SLIP + [f"control.theta_deg={theta}",
                                             f"geometry.spacing={spacing}"])
    return solve_and_collect(sc, X0=X0, require=False)


def warm_chain(spacing: float, start: float, target: float, step: float = 0.5):
    """``target`` reached from a cold solve at ``start`` by warm starts on the same grid."""
    r, theta, newton = None, start, 0
    while True:
        r = solve_at(theta, spacing, X0=None if r is None else r.solution.start_state)
        newton += r.solution.snes_its_total
        if not r.solution.converged or theta >= target:
            return r, newton
        theta = min(target, theta + step)


def main():
    rows = []
    for theta in THETAS:
        for h in SPACINGS:
            row = {"theta_deg": theta, "spacing": h, "start": "cold",
                   **measure(solve_at(theta, h))}
            rows.append(row)
            print(row, flush=True)
    sol, newton = warm_chain(0.25, THETAS[0], THETAS[1])
    row = {"theta_deg": THETAS[1], "spacing": 0.25, "start": f"warm from {THETAS[0]:g} deg",
           **measure(sol)}
    row["newton"] = newton
    rows.append(row)
    print(row, flush=True)
    md = ["# No-slip walls: the grid dependence at the wall-surface corner", "",
          "`python runs/validation/no_slip_grid.py`: W = 19, H = 20, no-slip walls.", "",
          "| theta | spacing | start | converged | Newton | Q* | v_max | g at the corner | "
          "v beside the wall, top row | max mu/mu_2 |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["converged"]:
            md.append(f"| {r['theta_deg']:g} | {r['spacing']:g} | {r['start']} | yes | "
                      f"{r['newton']} | {r['Q_star']:.6f} | {r['v_max']:.6f} | "
                      f"{r['corner_g']:.4g} | {r['v_beside_wall_top']:.4f} | "
                      f"{r['max_mu_over_mu2']:.5f} |")
        else:
            md.append(f"| {r['theta_deg']:g} | {r['spacing']:g} | {r['start']} | no "
                      f"({r['reason']}) | {r['newton']} | | | | | |")
    write_results("no_slip_grid", {"rows": rows}, "\n".join(md) + "\n")


if __name__ == "__main__":
    run(main)
