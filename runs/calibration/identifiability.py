"""How well do flow curves and velocity profiles determine mu_w and A? Synthetic fits.

    python runs/calibration/identifiability.py           # about 10 min, one job at a time
    python runs/calibration/identifiability.py --quick   # W = 19 only

The data are synthetic (say so wherever they are quoted): the model's own values at the
true parameters mu_w = 0.32, A = 0.48 (the paper's), with 1 % Gaussian noise (fixed seeds)
and sigma = 1 % in the files. For each channel (W = 19, H = 20 at 0.5 d; W = 142, H = 140
at 1 d) and each data set

* the flow curve Q*(theta) alone, fitting mu_w alone (the paper's own step: mu_w "determined
  by fitting to the overall flow-rate data of figure 4(a)"),
* the flow curve alone, fitting (mu_w, A),
* the flow curve plus wall profiles v_wall(z) at two angles, fitting (mu_w, A),
* the flow curve plus wall and surface profiles v_surf(x), fitting (mu_w, A),

``ngfpetsc.fit`` runs from (0.25, 0.6) and the table gives the fitted values, their standard
errors (Gauss-Newton covariance scaled by the residual variance), the correlation of mu_w and
A, the forward solves and TAO's outcome. Writes ``runs/calibration/results/identifiability
.{json,md}``.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "calibration" / "results"
TRUE = {"effects.mu_w": 0.32, "material.A": 0.48}
START = {"effects.mu_w": 0.25, "material.A": 0.6}
NOISE = 0.01

CHANNELS = {   # label: geometry, flow-curve angles, profile angles, wall depths, surface x
    "W = 19, H = 20, 0.5 d": ({"W": 19.0, "H": 20.0, "spacing": 0.5},
                              (24.5, 25.5, 26.5, 27.5, 28.5), (25.5, 27.5),
                              (1.25, 3.25, 6.25, 9.25, 12.25), (1.0, 3.0, 6.0, 9.5)),
    "W = 142, H = 140, 1 d": ({"W": 142.0, "H": 140.0, "spacing": 1.0},
                              (21.75, 22.5, 23.25, 24.0), (22.5, 24.0),
                              (2.5, 10.5, 20.5, 30.5, 40.5), (2.0, 10.0, 30.0, 71.0)),
}
DATASETS = [   # (label, parameters, kinds)
    ("flow curve, mu_w alone", ["effects.mu_w"], ("Q_star",)),
    ("flow curve", list(TRUE), ("Q_star",)),
    ("flow curve + wall profiles", list(TRUE), ("Q_star", "v_wall")),
    ("flow curve + wall + surface profiles", list(TRUE), ("Q_star", "v_wall", "v_surf")),
]


def synthetic(geometry, angles, profile_angles, depths, xs):
    """Exact model values at the true parameters: Q* at each angle, v_wall and v_surf."""
    from ngfpetsc.scene import scene_from_dict
    from ngfpetsc.studies import solve_and_collect
    rows = {"Q_star": [], "v_wall": [], "v_surf": []}
    X = None
    for theta in sorted(set(angles) | set(profile_angles)):
        sc = scene_from_dict({"geometry": geometry, "effects": {"mu_w": TRUE["effects.mu_w"]},
                              "material": {"A": TRUE["material.A"]},
                              "control": {"theta_deg": theta}})
        r = solve_and_collect(sc, X0=X)
        X, data = r.solution.start_state, r.data
        if theta in angles:
            rows["Q_star"].append((theta, data["scalars"]["Q_star"]))
        if theta in profile_angles:
            prof = data["profiles"]
            for z0 in depths:
                rows["v_wall"].append((theta, z0, float(np.interp(z0, prof["z"],
                                                                  prof["v_wall"]))))
            for x0 in xs:
                rows["v_surf"].append((theta, x0, float(np.interp(x0, prof["x"],
                                                                  prof["v_surf"]))))
    return rows


def write_csv(path: Path, kind: str, rows, seed: int):
    rng = np.random.default_rng(seed)
    head = {"Q_star": "theta_deg,Q_star", "v_wall": "theta_deg,z,v_wall",
            "v_surf": "theta_deg,x,v_surf"}[kind]
    lines = [head + ",sigma"]
    for *key, value in rows:
        noisy = value * (1.0 + NOISE * rng.standard_normal())
        lines.append(",".join(f"{k!r}" for k in key) + f",{noisy!r},{NOISE * value!r}")
    path.write_text("\n".join(lines) + "\n")


def fit_case(geometry, params, kinds, tmp: Path) -> dict:
    from ngfpetsc.fit import run_fit, setup_from_scene
    from ngfpetsc.scene import scene_from_dict
    fit = {"parameters": params, "start": {k: START[k] for k in params},
           "data": [f"{k}.csv" for k in kinds]}
    sc = scene_from_dict({"geometry": geometry, "effects": {"mu_w": TRUE["effects.mu_w"]},
                          "material": {"A": TRUE["material.A"]}, "fit": fit})
    res = run_fit(setup_from_scene(sc, tmp), verbose=False)
    out = {"converged": res.converged, "reason": res.reason, "failure": res.failure,
           "iterations": res.iterations, "forward_solves": res.forward_solves,
           "misfit": res.misfit, "residual_variance": res.residual_variance,
           "n_data": len(res.setup.data.observations), "parameters": {}}
    for k, key in enumerate(params):
        out["parameters"][key] = {
            "value": float(res.p[k]), "true": TRUE[key],
            "stderr": None if res.stderr is None else float(res.stderr[k])}
    if res.correlation is not None and len(params) == 2:
        out["correlation"] = float(res.correlation[0, 1])
    return out


def fmt(case: dict, key: str) -> str:
    p = case["parameters"].get(key)
    if p is None:
        return "(held at 0.48)" if key == "material.A" else ""
    se = f" +- {p['stderr']:.2g}" if p["stderr"] is not None else ""
    return f"{p['value']:.4f}{se}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="W = 19 only")
    args = ap.parse_args()
    rows = []
    for label, (geometry, angles, pangles, depths, xs) in CHANNELS.items():
        if args.quick and not label.startswith("W = 19"):
            continue
        data = synthetic(geometry, angles, pangles, depths, xs)
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            for seed, kind in enumerate(("Q_star", "v_wall", "v_surf")):
                write_csv(tmp / f"{kind}.csv", kind, data[kind], seed=seed)
            for dlabel, params, kinds in DATASETS:
                case = {"channel": label, "data": dlabel, "kinds": list(kinds),
                        **fit_case(geometry, params, kinds, tmp)}
                rows.append(case)
                print(f"{label}, {dlabel}: mu_w {fmt(case, 'effects.mu_w')}, "
                      f"A {fmt(case, 'material.A')}, corr {case.get('correlation')}, "
                      f"{case['forward_solves']} solves, {case['reason']}", flush=True)
    md = ["# Identifiability of mu_w and A: synthetic fits", "",
          "`python runs/calibration/identifiability.py`: synthetic data (the model's own "
          f"values at mu_w = 0.32, A = 0.48 with {100 * NOISE:g} % Gaussian noise, fixed "
          "seeds, sigma = 1 % in the files), fitted from mu_w = 0.25, A = 0.6 with "
          "`ngfpetsc.fit` (TAO brgn). Values +- standard error (Gauss-Newton covariance "
          "scaled by the residual variance); corr = correlation of mu_w and A.", "",
          "| channel | data (points) | mu_w | A | corr | residual variance | forward solves "
          "| TAO |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        corr = f"{r['correlation']:.3f}" if "correlation" in r else ""
        rv = f"{r['residual_variance']:.2f}" if r["residual_variance"] is not None else ""
        md.append(f"| {r['channel']} | {r['data']} ({r['n_data']}) | {fmt(r, 'effects.mu_w')} "
                  f"| {fmt(r, 'material.A')} | {corr} | {rv} | {r['forward_solves']} | "
                  f"{r['reason']}{'' if r['failure'] is None else ', ' + r['failure']} |")
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, "identifiability", rows, "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
