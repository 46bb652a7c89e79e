"""The fit's derivatives against finite differences, and Gauss-Newton against a quasi-Newton.

    python runs/calibration/derivatives.py     # about 1 min

1. At W = 19, H = 20, 0.5 d, mu_w = 0.3, A = 0.5, mu_s = 0.3819, with Q*, v_wall and v_surf
   data at 27 and 28 deg: dm/dp by the adjoint and d r / dp by the tangent
   (``ngfpetsc.sensitivity``) against central differences of the whole forward map (new
   nonlinear solves at p +- 1e-6 p, converged to 1e-12 pointwise: the default step of
   ``ForwardMap.check_derivatives``, small enough to stay between the stick/slip kinks).
2. The worked example of docs/calibration.md: mu_w from a synthetic 3-angle flow curve (the
   model's Q* at 0.32, 26 to 28 deg), from 0.2, with TAO ``brgn`` (the default) and ``blmvm``.

Writes ``runs/calibration/results/derivatives.{json,md}``.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "calibration" / "results"
GEOMETRY = {"W": 19.0, "H": 20.0, "spacing": 0.5}


def derivative_check() -> list[dict]:
    from ngfpetsc.fit import ForwardMap
    setup, p0 = gradient_check_setup()
    fwd = ForwardMap(setup, verbose=False)
    rows = fwd.check_derivatives(p0)
    fwd.destroy()
    return rows


def gradient_check_setup():
    """The case of the check (also tests/test_fit.py's): Q*, v_wall and v_surf data at 27 and
    28 deg, the forward solves converged to 1e-12."""
    from ngfpetsc.fit import FitSetup
    from ngfpetsc.fit_data import FitData, Observation
    from ngfpetsc.scene import scene_from_dict
    scene = scene_from_dict({"geometry": GEOMETRY, "effects": {"mu_w": 0.3},
                             "control": {"theta_deg": 27.0},
                             "solver": {"pointwise_rtol": 1e-12}})
    obs = [Observation("Q_star", 27.0, None, 7.0, 7.0),
           Observation("Q_star", 28.0, None, 11.0, 11.0),
           Observation("v_wall", 27.0, 3.0, 0.7, 1.0),
           Observation("v_wall", 27.0, 9.25, 0.1, 1.0),
           Observation("v_surf", 28.0, 4.0, 1.5, 1.0)]
    keys = ["effects.mu_w", "material.A", "material.mu_s"]
    p0 = np.array([0.3, 0.5, 0.3819])
    return FitSetup(scene, keys, p0, np.zeros(3), np.full(3, np.inf), FitData(obs),
                    {"Q_star": 1.0, "v_wall": 1.0, "v_surf": 1.0}), p0


def worked_example() -> list[dict]:
    from petsc4py import PETSc

    from ngfpetsc.fit import run_fit, setup_from_scene
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.solver import solve
    flow = []
    for theta in (26.0, 27.0, 28.0):
        sol = solve(scene_from_dict({"geometry": GEOMETRY, "effects": {"mu_w": 0.32},
                                     "control": {"theta_deg": theta}}), verbose=False)
        flow.append((theta, sol.flow_rate()))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        (tmp / "flow.csv").write_text("theta_deg,Q_star\n" + "".join(
            f"{t!r},{q!r}\n" for t, q in flow))
        sc = scene_from_dict({"geometry": GEOMETRY, "effects": {"mu_w": 0.32},
                              "fit": {"parameters": ["effects.mu_w"],
                                      "start": {"effects.mu_w": 0.2}, "data": "flow.csv"}})
        for tao_type in ("brgn", "blmvm"):
            opts = PETSc.Options()
            opts["tao_type"] = tao_type
            res = run_fit(setup_from_scene(sc, tmp), verbose=False)
            del opts["tao_type"]
            rows.append({"tao_type": tao_type, "mu_w": float(res.p[0]),
                         "error": abs(float(res.p[0]) - 0.32), "iterations": res.iterations,
                         "forward_solves": res.forward_solves, "reason": res.reason,
                         "history": res.history})
    return rows


def main():
    checks = derivative_check()
    example = worked_example()
    md = ["# The fit's derivatives and optimisers", "",
          "`python runs/calibration/derivatives.py`. W = 19, H = 20, 0.5 d.", "",
          "## Adjoint and tangent against central differences of the forward map", "",
          "| parameter | FD dm/dp | adjoint dm/dp | adjoint rel. error | tangent rel. error "
          "(max over residuals) |", "|---|---|---|---|---|"]
    for r in checks:
        md.append(f"| {r['parameter']} = {r['value']:g} | {r['fd_gradient']:.10g} | "
                  f"{r['adjoint_gradient']:.10g} | {r['adjoint_relative_error']:.1e} | "
                  f"{r['tangent_relative_error']:.1e} |")
    md += ["", "## mu_w from a 3-angle flow curve (exact synthetic data at 0.32), from 0.2", "",
           "| TAO | mu_w | error | iterations | forward solves | reason |",
           "|---|---|---|---|---|---|"]
    for r in example:
        md.append(f"| {r['tao_type']} | {r['mu_w']:.10f} | {r['error']:.1e} | "
                  f"{r['iterations']} | {r['forward_solves']} | {r['reason']} |")
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, "derivatives", {"derivatives": checks,
                                                     "worked_example": example},
                            "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
