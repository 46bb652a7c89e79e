"""Calibration (``ngfpetsc fit``): derivatives against finite differences, parameters recovered
from data made at known values, uncertainty that covers the truth, clear errors for bad input.

The synthetic data are the model's own values at the true parameters (W = 19, H = 20, 0.5 d),
taken through ``quantities`` (Q* by ``Solution.flow_rate``, v_wall from ``summarize``'s
profiles), not through the fit's own functionals (``ngfpetsc.observables``): a fit that
recovers the parameters to 1e-6 also shows that the two discrete definitions agree.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli

TRUE = {"effects.mu_w": 0.32, "material.A": 0.48}
ANGLES = (26.0, 27.0, 28.0)
PROFILE_ANGLE, PROFILE_DEPTHS = 27.0, (1.25, 3.25, 6.25, 9.25)     # node depths at 0.5 d

BASE = """\
[geometry]
W = 19.0
H = 20.0
spacing = 0.5

[effects]
mu_w = 0.32
"""


def _scene(theta, **changes):
    from ngfpetsc.scene import scene_from_dict
    d = {"geometry": {"W": 19.0, "H": 20.0, "spacing": 0.5}, "effects": {"mu_w": 0.32},
         "control": {"theta_deg": theta}}
    for key, value in changes.items():
        section, name = key.split(".")
        d.setdefault(section, {})[name] = value
    return scene_from_dict(d)


@pytest.fixture(scope="module")
def synthetic():
    """Q*(theta) at the three angles and v_wall(z) at 27 deg, at the true parameters."""
    from ngfpetsc.output import collect
    from ngfpetsc.solver import solve
    flow, wall = [], []
    for theta in ANGLES:
        sol = solve(_scene(theta), verbose=False)
        assert sol.converged
        flow.append((theta, sol.flow_rate()))
        if theta == PROFILE_ANGLE:
            prof = collect(sol)["profiles"]
            for z0 in PROFILE_DEPTHS:
                j = int(np.argmin(np.abs(prof["z"] - z0)))
                assert abs(prof["z"][j] - z0) < 1e-12
                wall.append((theta, z0, float(prof["v_wall"][j])))
    return flow, wall


def _write(path, header, rows, noise=None, seed=0):
    rng = np.random.default_rng(seed)
    lines = [header + (",sigma" if noise else "")]
    for *key, value in rows:
        if noise:
            lines.append(",".join(repr(k) for k in key)
                         + f",{value * (1 + noise * rng.standard_normal())!r},{noise * value!r}")
        else:
            lines.append(",".join(repr(k) for k in key) + f",{value!r}")
    path.write_text("\n".join(lines) + "\n")


def _fit_scene(tmp_path, parameters, start, data, extra=""):
    starts = ", ".join(f'"{k}" = {v}' for k, v in start.items())
    names = ", ".join(f'"{k}"' for k in parameters)
    files = ", ".join(f'"{d}"' for d in data)
    p = tmp_path / "fit.toml"
    p.write_text(BASE + f"\n[fit]\nparameters = [{names}]\nstart = {{{starts}}}\n"
                 f"data = [{files}]\n" + extra)
    return p


def test_adjoint_gradient_and_tangent_match_finite_differences_of_the_forward_map():
    """dm/dp (adjoint, one transposed solve per angle) and d r / dp (tangent) against central
    differences of the whole forward map (``ForwardMap.check_derivatives``: new nonlinear
    solves at p +- 1e-6 p, converged to 1e-12 pointwise): relative error at most 1e-5 for
    mu_w, A and mu_s, with Q*, v_wall and v_surf data at two angles.

    The forward map is only piecewise smooth: each wall node that changes between stick and
    slip as a parameter moves is a kink (in this scene several within 1e-3 relative in mu_w,
    slopes of Q* jumping by 0.4 %), and the adjoint, with the active set frozen, is the
    derivative of the piece the solution is on. Steps of 1e-4 p straddled such kinks at this
    point (errors 2e-4 against at most 2e-9 at 1e-6 p, measured), so the steps are 1e-6 p;
    the solves' 1e-12 tolerance bounds the differences' noise near 1e-12 / 1e-6 = 1e-6 of
    the observables' scale."""
    from ngfpetsc.fit import FitSetup, ForwardMap
    from ngfpetsc.fit_data import FitData, Observation
    scene = _scene(27.0, **{"solver.pointwise_rtol": 1e-12})
    obs = [Observation("Q_star", 27.0, None, 7.0, 7.0),
           Observation("Q_star", 28.0, None, 11.0, 11.0),
           Observation("v_wall", 27.0, 3.0, 0.7, 1.0),
           Observation("v_wall", 27.0, 9.25, 0.1, 1.0),
           Observation("v_surf", 28.0, 4.0, 1.5, 1.0)]
    p0 = np.array([0.3, 0.5, 0.3819])
    setup = FitSetup(scene, ["effects.mu_w", "material.A", "material.mu_s"], p0, np.zeros(3),
                     np.full(3, np.inf), FitData(obs), {"Q_star": 1.0, "v_wall": 1.0,
                                                        "v_surf": 1.0})
    fwd = ForwardMap(setup, verbose=False)
    for row in fwd.check_derivatives(p0, rel_step=1e-6):
        assert row["adjoint_relative_error"] <= 1e-5, row
        assert row["tangent_relative_error"] <= 1e-5, row
        # the two routes to dm/dp agree to roundoff
        assert abs(row["tangent_gradient"] - row["adjoint_gradient"]) <= \
            1e-10 * abs(row["adjoint_gradient"]), row
    fwd.destroy()


def test_fit_recovers_mu_w_from_a_flow_curve(synthetic, tmp_path):
    """The paper's step: mu_w from a flow curve alone (26, 27, 28 deg), from 0.2, through the
    command line: 0.32 to 2e-3 (the issue's bound; the data are exact, so it lands on 0.32 to
    roundoff) in at most 25 forward solves, fit.json and fit.png written."""
    flow, _ = synthetic
    _write(tmp_path / "flow.csv", "theta_deg,Q_star", flow)
    p = _fit_scene(tmp_path, ["effects.mu_w"], {"effects.mu_w": 0.2}, ["flow.csv"])
    out = tmp_path / "out"
    r = run_cli(["fit", str(p), "--out", str(out)])
    assert r.returncode == 0, r.stderr
    fit = json.loads((out / "fit.json").read_text())
    mu_w = fit["parameters"]["effects.mu_w"]["value"]
    assert abs(mu_w - 0.32) < 2e-3 and abs(mu_w - 0.32) < 1e-6
    assert fit["forward_solves"] <= 25
    assert fit["converged"] and fit["tao"]["type"] == "brgn"
    assert (out / "fit.png").stat().st_size > 0
    assert "ngfpetsc: fitted effects.mu_w = 0.32" in r.stdout
    assert len(fit["history"]) == fit["tao"]["iterations"] + 1     # one line per iteration
    assert f"forward solves {fit['forward_solves']}" in r.stdout


def test_fit_recovers_mu_w_and_A_together_from_a_flow_curve_and_a_wall_profile(synthetic,
                                                                                tmp_path):
    from pathlib import Path

    from ngfpetsc.fit import run_fit, setup_from_scene
    from ngfpetsc.scene import load_scene
    flow, wall = synthetic
    _write(tmp_path / "flow.csv", "theta_deg,Q_star", flow)
    _write(tmp_path / "wall.csv", "theta_deg,z,v_wall", wall)
    p = _fit_scene(tmp_path, list(TRUE), {"effects.mu_w": 0.25, "material.A": 0.6},
                   ["flow.csv", "wall.csv"])
    res = run_fit(setup_from_scene(load_scene(p), Path(tmp_path)), verbose=False)
    assert res.converged, (res.reason, res.failure)
    assert np.allclose(res.p, list(TRUE.values()), rtol=1e-6, atol=0), res.p
    assert res.correlation is not None and res.correlation.shape == (2, 2)


def test_with_one_percent_noise_the_truth_lies_within_three_standard_errors(synthetic,
                                                                           tmp_path):
    """1 % Gaussian noise (fixed seed) on every datum, with sigma = 1 % in the files: the
    fitted (mu_w, A) lie within 3 standard errors of the truth, the standard errors are not
    absurdly small (the noise moved the fit), and the residual variance is O(1)."""
    from pathlib import Path

    from ngfpetsc.fit import run_fit, setup_from_scene
    from ngfpetsc.scene import load_scene
    flow, wall = synthetic
    _write(tmp_path / "flow.csv", "theta_deg,Q_star", flow, noise=0.01, seed=1)
    _write(tmp_path / "wall.csv", "theta_deg,z,v_wall", wall, noise=0.01, seed=2)
    p = _fit_scene(tmp_path, list(TRUE), {"effects.mu_w": 0.25, "material.A": 0.6},
                   ["flow.csv", "wall.csv"])
    res = run_fit(setup_from_scene(load_scene(p), Path(tmp_path)), verbose=False)
    assert res.converged, (res.reason, res.failure)
    truth = np.array(list(TRUE.values()))
    assert np.all(np.abs(res.p - truth) <= 3 * res.stderr), (res.p, res.stderr)
    assert np.all(res.stderr > 1e-5 * truth)
    assert 0.05 < res.residual_variance < 20


BAD_FIT = {
    "unknown key": ('parameters = ["effects.mu_x"]\ndata = "flow.csv"\n', "fit.parameters"),
    "non-numeric key": ('parameters = ["effects.walls"]\ndata = "flow.csv"\n',
                        "fit.parameters"),
    "grid key": ('parameters = ["geometry.W"]\ndata = "flow.csv"\n', "fit.parameters"),
    "unknown column": ('parameters = ["effects.mu_w"]\ndata = "odd.csv"\n', "'Qstar'"),
    "no steady flow": ('parameters = ["effects.mu_w"]\ndata = "static.csv"\n',
                       "theta_deg = 20"),
    "bounds exclude the start": ('parameters = ["effects.mu_w"]\ndata = "flow.csv"\n'
                                 'start = {"effects.mu_w" = 0.2}\n'
                                 'bounds = {"effects.mu_w" = [0.25, 0.5]}\n',
                                 "fit.bounds.effects.mu_w"),
    "missing file": ('parameters = ["effects.mu_w"]\ndata = "nowhere.csv"\n', "nowhere.csv"),
    "with a control table": ('parameters = ["effects.mu_w"]\ndata = "flow.csv"\n'
                             '[control]\ntheta_deg = 26.0\n', "control"),
}


@pytest.mark.parametrize("case", BAD_FIT)
def test_bad_fit_input_fails_with_one_line_naming_the_fault(case, tmp_path):
    table, key = BAD_FIT[case]
    (tmp_path / "flow.csv").write_text("theta_deg,Q_star\n26,4.2\n27,7.2\n")
    (tmp_path / "odd.csv").write_text("theta_deg,Q_star,Qstar\n26,4.2,1\n")
    (tmp_path / "static.csv").write_text("theta_deg,Q_star\n20,0.1\n26,4.2\n")
    p = tmp_path / "bad.toml"
    p.write_text(BASE + "\n[fit]\n" + table)
    out = tmp_path / "never"
    r = run_cli(["fit", str(p), "--out", str(out)])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and lines[0].startswith("ngfpetsc: error:"), \
        lines
    assert not out.exists()


def test_run_and_fit_each_refuse_the_other_kind_of_scene(tmp_path):
    (tmp_path / "flow.csv").write_text("theta_deg,Q_star\n26,4.2\n")
    fit = tmp_path / "fit.toml"
    fit.write_text(BASE + '\n[fit]\nparameters = ["effects.mu_w"]\ndata = "flow.csv"\n')
    plain = tmp_path / "plain.toml"
    plain.write_text(BASE + "\n[control]\ntheta_deg = 26.0\n")
    r = run_cli(["run", str(fit), "--out", str(tmp_path / "a")])
    assert r.returncode == 2 and "ngfpetsc fit" in r.stderr
    r = run_cli(["fit", str(plain), "--out", str(tmp_path / "b")])
    assert r.returncode == 2 and "no [fit] table" in r.stderr


@pytest.mark.parametrize("per_angle", [None, 1])
def test_a_fit_on_two_ranks_finds_the_serial_fit(synthetic, tmp_path, per_angle):
    """mpiexec -n 2: every forward solve on both ranks (default), or the angles spread over two
    groups of one rank (fit.ranks_per_angle = 1, each group a warm chain of its block): the
    same (mu_w, A) as the truth to 1e-6, as the serial fit."""
    flow, wall = synthetic
    _write(tmp_path / "flow.csv", "theta_deg,Q_star", flow)
    _write(tmp_path / "wall.csv", "theta_deg,z,v_wall", wall)
    p = _fit_scene(tmp_path, list(TRUE), {"effects.mu_w": 0.25, "material.A": 0.6},
                   ["flow.csv", "wall.csv"],
                   extra="" if per_angle is None else f"ranks_per_angle = {per_angle}\n")
    out = tmp_path / "out"
    r = run_cli(["fit", str(p), "--out", str(out)], ranks=2)
    assert r.returncode == 0, r.stderr
    fit = json.loads((out / "fit.json").read_text())
    got = [fit["parameters"][k]["value"] for k in TRUE]
    assert np.allclose(got, list(TRUE.values()), rtol=1e-6, atol=0), got


def test_ctrl_c_stops_the_fit_with_the_best_point_written(synthetic, tmp_path):
    """SIGINT after the first progress line: exit 130, one line naming fit.json, and fit.json
    holds the best point evaluated so far (converged false, failure 'interrupted')."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import ROOT, cli_env
    flow, wall = synthetic
    _write(tmp_path / "flow.csv", "theta_deg,Q_star", flow)
    _write(tmp_path / "wall.csv", "theta_deg,z,v_wall", wall)
    p = _fit_scene(tmp_path, list(TRUE), {"effects.mu_w": 0.25, "material.A": 0.6},
                   ["flow.csv", "wall.csv"])
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ngfpetsc", "fit", str(p), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=cli_env(), cwd=ROOT)
    deadline = time.monotonic() + 120
    for line in proc.stdout:
        if line.startswith("  fit   0") or time.monotonic() > deadline:
            break
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, rest
    assert "interrupted (Ctrl-C)" in rest and "fit.json" in rest
    fit = json.loads((out / "fit.json").read_text())
    assert fit["converged"] is False and fit["failure"] == "interrupted"
    assert fit["misfit"] == min(e["misfit"] for e in fit["evaluations"])


def test_a_fit_to_noisy_data_stops_at_its_optimum(tmp_path):
    """At the optimum of a fit to noisy data the gradient does not vanish (the forward map has
    a kink wherever a wall node switches between stick and slip), so TAO's gradient tests never
    pass: on this case of runs/calibration/identifiability.py (W = 19, flow curve, wall and
    surface profiles, 1 % noise) brgn's line search failed after 12 iterations and 597 forward
    solves (DIVERGED_LS_FAILURE, exit 3) with the misfit falling by 1.1e-6 ... 1.3e-9 of itself
    per iteration. ``fit.misfit_rtol`` (1e-6) ends it as converged once an iteration gains
    less, the gradient below a thousandth of its start: after 7 iterations, 55 solves."""
    from conftest import load_script
    from ngfpetsc.fit import run_fit, setup_from_scene
    from ngfpetsc.scene import scene_from_dict
    study = load_script("runs/calibration/identifiability.py")
    geometry, angles, pangles, depths, xs = study.CHANNELS["W = 19, H = 20, 0.5 d"]
    data = study.synthetic(geometry, angles, pangles, depths, xs)
    kinds = ("Q_star", "v_wall", "v_surf")
    for seed, kind in enumerate(kinds):
        study.write_csv(tmp_path / f"{kind}.csv", kind, data[kind], seed=seed)
    params = list(study.TRUE)
    sc = scene_from_dict({"geometry": geometry, "effects": {"mu_w": 0.32},
                          "material": {"A": 0.48},
                          "fit": {"parameters": params,
                                  "start": {k: study.START[k] for k in params},
                                  "data": [f"{k}.csv" for k in kinds]}})
    res = run_fit(setup_from_scene(sc, tmp_path), verbose=False)
    assert res.converged, res.reason
    assert res.forward_solves < 150, res.forward_solves
    for k, key in enumerate(params):      # the truth within 3 standard errors
        assert abs(res.p[k] - study.TRUE[key]) <= 3 * res.stderr[k], (key, res.p[k], res.stderr)
