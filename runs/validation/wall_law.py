"""A rate-dependent wall friction against the paper's constant mu_w: what changes.

    python runs/validation/wall_law.py      # about 2 min, one job at a time

The paper's walls carry mu_w = 0.32 whatever they slip at; measurements (Artoni & Richard
2015, cited in the paper's section 3.1) find a friction that grows with the slip velocity.
``effects.wall_law = "rate_dependent"``: mu_w(v) = mu_w0 + (mu_w1 - mu_w0) v / (v + v0),
here mu_w0 = 0.32 (the paper's value, now the static one), mu_w1 = 0.40 and v0 = 0.2 sqrt(G d)
(illustrative: the law's parameters are not measured for the paper's beads). For W = 19,
H = 20 at 0.5 d and W = 142, H = 140 at 1 d, at the paper's angles, against the constant law
at mu_w0: Q*, v_max, the stick depth, v_wall at a few depths, and the range of mu_w(v) the
slipping wall nodes reach. Writes ``runs/validation/results/wall_law.{json,md}``.
"""
from __future__ import annotations


import numpy as np

from results_io import run, write_results
LAW = {"wall_law": "rate_dependent", "mu_w1": 0.40, "v_w0": 0.2}
CASES = [   # (label, geometry, angles, depths for v_wall)
    ("W = 19, H = 20, 0.5 d", {"W": 19.0, "H": 20.0, "spacing": 0.5}, (26.1, 28.0),
     (0.25, 2.25, 5.25)),
    ("W = 142, H = 140, 1 d", {"W": 142.0, "H": 140.0, "spacing": 1.0}, (21.75, 23.7),
     (0.5, 10.5, 20.5)),
]


def solve_case(geometry, theta, effects) -> dict:
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.studies import solve_and_collect
    from ngfpetsc.wall_friction import law_of
    sc = scene_from_dict({"geometry": geometry, "effects": {"mu_w": 0.32, **effects},
                          "control": {"theta_deg": theta}})
    r = solve_and_collect(sc)
    sol, d = r.solution, r.data
    vw_node = d["v"][:, 0]
    slipping = vw_node > 0
    mu, _ = law_of(sc.effects).coefficient(vw_node[slipping])
    return {"Q_star": d["scalars"]["Q_star"], "v_max": d["scalars"]["v_max"],
            "stick_from_depth": d["walls"]["left"]["stick_from_depth"],
            "max_complementarity": d["walls"]["left"]["max_complementarity"],
            "z": d["profiles"]["z"], "v_wall": d["profiles"]["v_wall"],
            "mu_w_range": [float(mu.min()), float(mu.max())] if mu.size else None,
            "newton": sol.snes_its_total}


def main():
    rows = []
    for label, geometry, angles, depths in CASES:
        for theta in angles:
            const = solve_case(geometry, theta, {})
            rate = solve_case(geometry, theta, LAW)
            z = const["z"]
            vw = {f"{z0:g}": [float(np.interp(z0, z, const["v_wall"])),
                              float(np.interp(z0, z, rate["v_wall"]))] for z0 in depths}
            row = {"case": label, "theta_deg": theta,
                   "Q_star": [const["Q_star"], rate["Q_star"]],
                   "v_max": [const["v_max"], rate["v_max"]],
                   "stick_from_depth": [const["stick_from_depth"], rate["stick_from_depth"]],
                   "v_wall": vw, "mu_w_range_rate": rate["mu_w_range"],
                   "max_complementarity": [const["max_complementarity"],
                                           rate["max_complementarity"]],
                   "newton": [const["newton"], rate["newton"]]}
            rows.append(row)
            print(f"{label}, {theta} deg: Q* {row['Q_star']}, stick {row['stick_from_depth']}",
                  flush=True)
    md = ["# Rate-dependent wall friction against the constant mu_w", "",
          "`python runs/validation/wall_law.py`: mu_w(v) = 0.32 + (0.40 - 0.32) v / (v + 0.2) "
          "(illustrative parameters) against mu_w = 0.32. Each cell: constant -> rate-dependent.",
          "", "| case | theta | Q* | change | v_max | stick from depth (d) | v_wall at depth z "
          "| mu_w(v) on the slipping wall | complementarity |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        q0, q1 = r["Q_star"]
        vw = "; ".join(f"{z}: {a:.4g} -> {b:.4g}" for z, (a, b) in r["v_wall"].items())
        mw = r["mu_w_range_rate"]
        mws = f"{mw[0]:.4f} to {mw[1]:.4f}" if mw else ""
        s0, s1 = r["stick_from_depth"]
        md.append(f"| {r['case']} | {r['theta_deg']:g} | {q0:.6g} -> {q1:.6g} | "
                  f"{100 * (q1 / q0 - 1):+.2f} % | {r['v_max'][0]:.5g} -> {r['v_max'][1]:.5g} | "
                  f"{s0:g} -> {s1:g} | {vw} | {mws} | {max(r['max_complementarity']):.1e} |")
    write_results("wall_law", rows, "\n".join(md) + "\n", indent=1)


if __name__ == "__main__":
    run(main)
