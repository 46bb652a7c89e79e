"""How much the wall friction moves the flow curve tan(theta)(Q'): mu_w = 0.32 +- 10 %.

    python runs/validation/mu_w_sensitivity.py     # about 2 min, one job at a time
    mpiexec -n 2 python runs/validation/mu_w_sensitivity.py   # the six sweeps side by side

Fig. 4 compares W = 19 and W = 142 at equal Q' = Q* / W^2.5 and finds tan(theta) within 2.1 %
(docs/validation.md, the claims table). mu_w = 0.32 is the paper's one fitted parameter; this
study puts that gap beside what a +-10 % change of mu_w does to the same curve: theta sweeps
at mu_w = 0.288, 0.32 and 0.352 (W = 19, H = 20, 0.25 d; W = 142, H = 140, 1 d), and at the
common Q' of the three the relative shift of tan(theta) (interpolated in ln Q').
Writes ``runs/validation/results/mu_w_sensitivity.{json,md}``.
"""
from __future__ import annotations

import math

import numpy as np

from results_io import on_first_rank, run, write_results
MU_W = (0.288, 0.32, 0.352)
CASES = [   # (label, W, H, spacing, angles, Q' at which to compare)
    ("W = 19, H = 20, 0.25 d", 19.0, 20.0, 0.25, (29.0, 28.0, 27.0, 26.0, 25.0, 24.0, 23.0),
     (1e-4, 1e-3, 1e-2)),
    ("W = 142, H = 140, 1 d", 142.0, 140.0, 1.0, (28.0, 27.0, 26.0, 25.0, 24.0, 23.0, 22.0),
     (1e-4, 1e-3)),
]


def sweep(chain, comm=None):
    """One theta sweep (W, H, spacing, angles, mu_w), warm-started angle to angle:
    [(theta, Q')]."""
    from ngfpetsc.quantities import WIDTH_SCALED
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.solver import solve
    W, H, spacing, angles, mu_w = chain
    out, X = [], None
    for th in angles:
        sc = scene_from_dict({"geometry": {"W": W, "H": H, "spacing": spacing},
                              "effects": {"mu_w": mu_w}, "control": {"theta_deg": th}})
        sol = solve(sc, X0=X, verbose=False, comm=comm)
        assert sol.converged, (W, th, mu_w, sol.reason)
        X = sol.start_state
        out.append((th, sol.flow_rate() / W**WIDTH_SCALED["Q_prime"][1]))
    return out


def tan_at(rows, q_prime: float) -> float | None:
    """tan(theta) at Q' by linear interpolation of tan(theta) in ln Q' (None outside)."""
    th, qp = zip(*sorted(rows, key=lambda r: r[1]))
    lq = np.log(qp)
    if not lq[0] <= math.log(q_prime) <= lq[-1]:
        return None
    return float(np.interp(math.log(q_prime), lq, np.tan(np.radians(th))))


def main():
    """The six sweeps (two cases, three mu_w) as independent chains: under ``mpiexec -n N``
    N at a time (``ngfpetsc.parallel.run_chains``), the same numbers as serially."""
    from ngfpetsc.parallel import run_chains
    chains = [(W, H, sp, angles, mu) for _, W, H, sp, angles, _ in CASES for mu in MU_W]
    solved = iter(run_chains(chains, sweep))
    rows = []
    for label, W, H, sp, angles, targets in CASES:
        curves = {mu: next(solved) for mu in MU_W}
        for q in targets:
            t = {mu: tan_at(curves[mu], q) for mu in MU_W}
            if None in t.values():
                continue
            rows.append({"case": label, "Q_prime": q,
                         "tan_theta": {f"{mu:g}": t[mu] for mu in MU_W},
                         "shift_minus_10": t[MU_W[0]] / t[MU_W[1]] - 1.0,
                         "shift_plus_10": t[MU_W[2]] / t[MU_W[1]] - 1.0})
    if not on_first_rank():
        return
    md = ["# The flow curve's sensitivity to mu_w (+-10 %)", "",
          "`python runs/validation/mu_w_sensitivity.py`: tan(theta) at equal Q' = Q*/W^2.5 "
          "for mu_w = 0.288, 0.32, 0.352 (interpolated in ln Q' between solved angles).", "",
          "| case | Q' | tan(theta) at 0.288 / 0.32 / 0.352 | shift for -10 % | for +10 % |",
          "|---|---|---|---|---|"]
    for r in rows:
        t = r["tan_theta"]
        md.append(f"| {r['case']} | {r['Q_prime']:g} | {t['0.288']:.4f} / {t['0.32']:.4f} / "
                  f"{t['0.352']:.4f} | {100 * r['shift_minus_10']:+.2f} % | "
                  f"{100 * r['shift_plus_10']:+.2f} % |")
    write_results("mu_w_sensitivity", rows, "\n".join(md) + "\n", indent=1)


if __name__ == "__main__":
    run(main)
