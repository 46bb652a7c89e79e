"""The cold start of a wide channel: its Newton path must not depend on roundoff, and its
record names the phases it went through (runs/bench/cold_start.py measures the counts)."""
from __future__ import annotations

import numpy as np
import pytest
from petsc4py import PETSc

from conftest import ROOT, scene


def _cold_first_level(perturbation: float):
    """The cold 1 d level of W = 142, H = 140 at 23.7 deg (the Fig. 3 scene), perturbed."""
    from ngfpetsc.solver import solve
    opts = PETSc.Options()
    opts.setValue("ngf_start_perturbation", repr(perturbation))
    try:
        sol = solve(scene(W=142.0, H=140.0, spacing=1.0, theta=23.7,
                          solver={"preset": "mg", "source_sqrt_P": "node"}), verbose=False)
    finally:
        opts.delValue("ngf_start_perturbation")
    assert sol.converged, sol.reason
    return sol


@pytest.fixture(scope="module")
def cold_pair():
    return _cold_first_level(0.0), _cold_first_level(1e-10)


def test_the_cold_start_does_not_depend_on_roundoff(cold_pair):
    # a start that differs at the level of roundoff (1e-10 relative, per unknown) must take
    # the same path to within 3 Newton steps and end at the same solution
    plain, perturbed = cold_pair
    assert abs(plain.snes_its_total - perturbed.snes_its_total) <= 3, \
        (plain.snes_its_total, perturbed.snes_its_total)
    assert perturbed.flow_rate() == pytest.approx(plain.flow_rate(), rel=1e-8)


def test_a_stage_record_names_its_phases(cold_pair):
    # the cold wide start converges in PTC from the column guess (strategy.COLUMN_START_PTC):
    # the record says so, with each phase's iterations adding up to the stage's; a failed
    # phase is rendered "(failed)" (the doctest of solution.phase_summary)
    from ngfpetsc.solution import stage_summary
    stage = cold_pair[0].levels[0]
    phases = stage["phases"]
    assert phases[-1]["phase"] == "ptc" and phases[-1]["converged"]
    assert sum(p["its"] for p in phases) == stage["snes_its"]
    assert all(p["wall_time_s"] >= 0 for p in phases)
    assert f"ptc {phases[-1]['its']}" in stage_summary([stage])


def test_the_deep_tail_rule_applies_where_the_guess_tail_reaches_its_floor():
    """``guess.tail_reaches_floor``: the column guess of W = 142, H = 140 at 1 d falls below
    1e-12 of its largest g (its tail spans 31 e-folds at 24 deg in runs/stress/tail_floor.md),
    the paper's W = 19, H = 20 column does not (4 e-folds), a uniform guess has no tail."""
    from ngfpetsc import config
    from ngfpetsc.guess import tail_reaches_floor
    from ngfpetsc.solver import scene_grid
    from ngfpetsc.strategy import Strategy
    strategy = Strategy(config.read({}))
    wide = scene(W=142.0, H=140.0, spacing=1.0, theta=23.7)
    narrow = scene(W=19.0, H=20.0, spacing=1.0, theta=28.0)
    p_wide, p_narrow = (strategy.problem(sc, scene_grid(sc, sc.geometry.H, 1.0, 1.0))
                        for sc in (wide, narrow))
    assert tail_reaches_floor(p_wide)
    assert not tail_reaches_floor(p_wide, kind="uniform")
    assert not tail_reaches_floor(p_narrow)
    assert tail_reaches_floor(p_narrow, floor=1e-1)          # (4 e-folds span more than 1e-1)


def test_the_deep_tail_rule_shortens_the_wide_cold_start(cold_pair):
    """The W = 142, H = 140, 23.7 deg cold 1 d level takes the deep-tail rule (its record
    says so, and from which step its late linear fluidity step ran), at most the cold-start
    issue's 20 Newton steps from both starts (20 and 20 here; 19 to 20 on 1 to 3 ranks in
    runs/bench/results/cold_start.md; 25 with the rule of the round of the deep-tail rule, SER-3
    capped at 4 throughout without the late linear step), and fewer than with
    ``-ngf_deep_tail_rule 0`` (28)."""
    stage = cold_pair[0].levels[0]
    assert [p.get("ptc_rule") for p in stage["phases"]] == ["deep_tail"]
    ptc = stage["phases"][0]
    assert 1 < ptc["linear_step_from"] <= ptc["its"], ptc          # the wiring of the rule
    assert ptc["residual_check"] == 0.5, ptc        # multigrid.DEEP_TAIL_RESIDUAL_CHECK
    assert max(sol.levels[0]["snes_its"] for sol in cold_pair) <= 20, \
        [sol.levels[0]["snes_its"] for sol in cold_pair]
    opts = PETSc.Options()
    opts.setValue("ngf_deep_tail_rule", "0")
    try:
        without = _cold_first_level(0.0)
    finally:
        opts.delValue("ngf_deep_tail_rule")
    assert "ptc_rule" not in without.levels[0]["phases"][-1]
    assert "linear_step_from" not in without.levels[0]["phases"][-1]
    assert stage["snes_its"] < without.levels[0]["snes_its"], \
        (stage["snes_its"], without.levels[0]["snes_its"])
    assert without.flow_rate() == pytest.approx(cold_pair[0].flow_rate(), rel=1e-8)


def test_the_start_perturbation_is_relative_bounded_and_fixed():
    from ngfpetsc.grid import create_grid
    from ngfpetsc.guess import perturb
    grid = create_grid(8.0, 6.0, 1.0, 1.0)
    X = grid.da.createGlobalVec()
    X.set(3.0)
    perturb(grid, X, 1e-6)
    a = X.getArray().copy()
    rel = a / 3.0 - 1.0
    assert np.all(np.abs(rel) <= 1e-6) and np.std(rel) > 1e-7   # relative, bounded, not constant
    Y = grid.da.createGlobalVec()
    Y.set(3.0)
    perturb(grid, Y, 1e-6)
    assert np.array_equal(Y.getArray(), a)                      # the same numbers every time


def test_guess_options_out_of_range_are_refused_by_name():
    from ngfpetsc import config
    opts = PETSc.Options()
    for name, value in (("ngf_guess_drag", "-0.5"), ("ngf_start_perturbation", "0.5"),
                        ("ngf_guess_floor", "2")):
        opts.setValue(name, value)
        try:
            with pytest.raises(config.OptionError, match=f"-{name}: "):
                config.read({})
        finally:
            opts.delValue(name)


def test_the_centre_drag_share_falls_with_width_inside_the_fitted_range():
    import math

    from ngfpetsc.column import CENTRE_DRAG_K, CENTRE_DRAG_RANGE, centre_drag_factor
    from ngfpetsc.rheology import Material
    m = Material()
    z = np.arange(0.5, 140.0, 1.0)
    theta = math.radians(23.7)
    f = [centre_drag_factor(z, 1.0, 140.0, theta, m, W, 0.32) for W in (19.0, 71.0, 142.0)]
    assert 1.0 > f[0] > f[1] > f[2] > 0.0                   # wider: less of the mean drag
    f_wide = centre_drag_factor(z[:20], 1.0, 20.0, theta, m, 5000.0, 0.32)
    assert f_wide == pytest.approx(1.0 / (1.0 + CENTRE_DRAG_K * CENTRE_DRAG_RANGE[1]))
    assert centre_drag_factor(z, 1.0, 140.0, theta, m, 19.0, 1.0) == 1.0   # mu_w >= mu_s


def test_a_guess_drag_of_zero_means_no_wall_drag():
    """-ngf_guess_drag 0 (allowed by its range) was taken as the full drag (``drag or 1``)."""
    import math

    from ngfpetsc.column import column_profile
    from ngfpetsc.grid import G, fields_from_state
    from ngfpetsc.guess import initial_guess
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.solver import scene_grid
    sc = scene(W=40.0, H=20.0, spacing=1.0, theta=24.0)
    problem = HeapFlowProblem(sc, scene_grid(sc, 20.0, 1.0, 1.0))
    X = initial_guess(problem, drag_factor=0.0, floor=1e-200)
    ym, xm = problem.grid.da.getCorners()[1][1], problem.grid.da.getCorners()[1][0]
    a = X.getArray().reshape(ym, xm, 2)
    _, g = fields_from_state(a[:, 0, 0], a[:, 0, G])
    _, g0 = column_profile(problem.grid.z, 1.0, 20.0, math.radians(24.0), sc.material)
    assert np.allclose(g, g0, rtol=1e-12)


def test_a_warm_start_continues_from_the_nodal_solution():
    """A warm start (sweeps, flow-rate control, fits) first solves the nodal equations, so it
    continues from the nodal solution of the previous angle (``Solution.start_state``), not
    from its second-order state: from that, W = 142, H = 140, 1 d, 30 -> 29.5 deg stalled in
    its PTC and fell back to a cold solve (163 Newton iterations against 24)."""
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    base = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
    first = solve(load_scene(base, ["geometry.spacing=1", "control.theta_deg=30"]), verbose=False)
    assert first.converged and first.nodal_X is not None
    assert first.start_state is first.nodal_X
    sol = solve(load_scene(base, ["geometry.spacing=1", "control.theta_deg=29.5"]),
                X0=first.start_state, verbose=False)
    assert sol.converged, sol.reason
    assert all(lv.get("warm_start") for lv in sol.levels[:-1]), sol.levels   # no cold fallback
    assert not any(lv.get("abandoned") for lv in sol.levels), sol.levels
    # (the Krylov stop's check, which made this warm start fail, is the deep-tail start's only)
    assert not any("residual_check" in p for lv in sol.levels for p in lv["phases"])


@pytest.fixture(scope="module")
def warm_from_26():
    """The start of the warm-start record tests: W = 6, H = 8 at 26 deg (0.5 d)."""
    from ngfpetsc.solver import solve
    first = solve(scene(W=6.0, H=8.0, spacing=0.5, theta=26.0), verbose=False,
                  starts_others=True)
    assert first.converged
    return first


def test_a_failed_warm_start_is_recorded_before_the_cold_solve_that_follows(warm_from_26,
                                                                           monkeypatch):
    """A warm start that fails (here its PTC stopped after one step by ``-warm_snes_max_it 1``)
    is followed by a cold solve; the record names the attempt first, given up, and counts its
    steps and time with the rest (flow-rate control, W = 142, Q* = 4.4 on 2 ranks: a solve of 42
    Newton steps whose stages showed 29, the failed warm start's 13 missing). The attempt is
    made 0.3 s longer here, outside its SNES run: its time counts whole, not only its phase's."""
    import time
    from conftest import petsc_options
    from ngfpetsc.solution import stage_summary, stages_done
    from ngfpetsc.solver import solve
    from ngfpetsc.strategy import Strategy
    warm_start = Strategy.warm_start

    def slow_warm_start(self, *args, **kw):
        time.sleep(0.3)
        return warm_start(self, *args, **kw)
    monkeypatch.setattr(Strategy, "warm_start", slow_warm_start)
    with petsc_options({"warm_snes_max_it": "1"}):
        sol = solve(scene(W=6.0, H=8.0, spacing=0.5, theta=27.0), X0=warm_from_26.start_state,
                    verbose=False)
    assert sol.converged, sol.reason
    tried = sol.levels[0]
    assert tried["warm_start"] and tried["abandoned"] and not tried["converged"]
    assert [p["phase"] for p in tried["phases"]] == ["ptc"] and tried["snes_its"] == 1
    cold = stages_done(sol.levels)
    assert cold and not any(lv.get("warm_start") for lv in cold)   # the cold solve
    assert sol.snes_its_total == sum(lv["snes_its"] for lv in sol.levels)
    assert sol.ksp_its_total == sum(lv["ksp_its"] for lv in sol.levels)
    assert sol.wall_time_s >= 0.3 + sum(lv["wall_time_s"] for lv in sol.levels)
    assert stage_summary(sol.levels).startswith("0.5 d warm (given up): ptc 1 (failed)")


def test_a_warm_start_whose_second_order_stage_fails_is_recorded_whole(warm_from_26,
                                                                      monkeypatch):
    """A warm start whose nodal stage converges and whose second-order stage then fails is
    given up whole: both its stages are listed first, given up, and their steps count (before,
    the totals took the failed stage's alone). The second-order stage is made to fail here."""
    from dataclasses import replace
    from ngfpetsc import solver as solver_module
    from ngfpetsc.solution import second_order
    finish = solver_module._finish_second_order
    calls = []

    def failing_first(*args, **kw):
        sol, record = finish(*args, **kw)
        calls.append(record)
        if len(calls) == 1:
            return replace(sol, converged=False, reason="TEST"), dict(record, converged=False)
        return sol, record
    monkeypatch.setattr(solver_module, "_finish_second_order", failing_first)
    sol = solver_module.solve(scene(W=6.0, H=8.0, spacing=0.5, theta=27.0),
                              X0=warm_from_26.start_state, verbose=False)
    assert sol.converged, sol.reason
    tried = [lv for lv in sol.levels if lv.get("abandoned")]
    assert [bool(lv.get("warm_start")) for lv in tried] == [True, False]
    assert second_order(tried[1]) and sol.levels[:2] == tried
    assert sol.snes_its_total == sum(lv["snes_its"] for lv in sol.levels)
    assert sol.ksp_its_total == sum(lv["ksp_its"] for lv in sol.levels)


def test_the_paper_scenes_records_account_for_every_newton_step():
    """In the committed study of the paper's scenes (runs/bench/paper_phases.py), every solve's
    stages name phases whose Newton steps add up to the solve's: the angle-controlled scenes'
    solves and every solve of the flow-rate controls, where a failed warm start went
    unrecorded before (test above)."""
    import json
    import re
    rows = json.loads((ROOT / "runs" / "bench" / "results" / "paper_phases.json").read_text())
    solves = [(r["scene"], r["ranks"], h) for r in rows for h in r["solves"]]
    solves += [(r["scene"], r["ranks"], {"stages": r["stages"], "snes_its": r["newton"]})
               for r in rows if not r["solves"]]       # the angle-controlled scenes
    assert len(solves) >= 4 * 2 * 3 + 4 * 2 and all(r["ok"] for r in rows)
    for scene_name, ranks, h in solves:
        steps = re.findall(r"\b(?:newton|ptc)(?: \[[^]]*\])? (\d+)", h["stages"])
        assert sum(map(int, steps)) == h["snes_its"], (scene_name, ranks, h)


def test_a_warm_start_closer_than_the_reference_error_takes_a_longer_first_step(monkeypatch):
    """A warm start's first pseudo-time step grows as the start's pointwise error falls below
    ``strategy.WARM_REFERENCE_ERROR`` (W = 142, H = 140, 1 d, 23.7 -> 23.701 deg: 4 PTC steps
    instead of 9 from the fixed first step, which the reference 0 restores), to the same
    solution."""
    from ngfpetsc import strategy
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    from conftest import ROOT
    path = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"
    first = solve(load_scene(path, ["geometry.spacing=1"]), verbose=False, starts_others=True)
    near = load_scene(path, ["geometry.spacing=1", "control.theta_deg=23.701"])

    def warm_ptc_steps():
        sol = solve(near, X0=first.start_state, verbose=False, starts_others=True)
        assert sol.converged and sol.levels[0]["phases"][0]["phase"] == "ptc"
        assert sol.levels[0].get("warm_start") and not sol.levels[0].get("abandoned")
        return sol.levels[0]["phases"][0]["its"], sol.flow_rate()

    scaled, q_scaled = warm_ptc_steps()
    monkeypatch.setattr(strategy, "WARM_REFERENCE_ERROR", 0.0)
    fixed, q_fixed = warm_ptc_steps()
    assert scaled < fixed
    assert abs(q_scaled / q_fixed - 1) < 1e-9


def test_a_replicated_first_stage_takes_the_one_rank_path_on_two_ranks(tmp_path, monkeypatch):
    """``-ngf_replicated_start``: the cold first stage runs whole on every rank, so on two
    ranks it is the one-rank computation to the last bit (its Newton steps and final pointwise
    error equal); handed on to the two ranks together, the finer stage starts from the same
    state (its Newton steps within 1 of one rank's) and reaches the same Q*."""
    from conftest import read_summary, run_cli
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):   # the same arithmetic in both
        monkeypatch.setenv(name, "1")
    p = tmp_path / "w30.toml"
    p.write_text('[geometry]\nW = 30.0\nH = 30.0\nspacing = 0.5\n[effects]\nwalls = "friction"'
                 '\nmu_w = 0.32\n[control]\ntheta_deg = 26.0\n')
    out = {}
    for name, ranks in (("one", None), ("two", 2)):
        r = run_cli(["run", str(p), "--out", str(tmp_path / name), "--no-plot", "-ngf_quiet",
                     "-ngf_replicated_start"], ranks=ranks)
        assert r.returncode == 0, r.stderr
        out[name] = read_summary(tmp_path / name)
    one, two = (out[k]["solver"]["levels"] for k in ("one", "two"))
    assert len(one) == len(two) >= 2
    assert two[0].get("whole_on_every_rank") and "whole_on_every_rank" not in two[1]
    assert "whole_on_every_rank" not in one[0]          # one rank: nothing to replicate
    assert (two[0]["snes_its"], two[0]["pointwise_error"]) == \
        (one[0]["snes_its"], one[0]["pointwise_error"])
    assert abs(two[1]["snes_its"] - one[1]["snes_its"]) <= 1
    assert out["two"]["Q_star"] == pytest.approx(out["one"]["Q_star"], rel=1e-8)


EXACT_COLD_START = ["-pc_gmg_direct_points", "20000"]
"""docs/usage.md's option for a cold start whose path does not depend on the rank count: the
cold level factorised (exact Newton steps); W = 142, H = 140 takes the deep-tail rule
(``pseudo_transient.DEEP_TAIL_RULE``) by default."""


def test_exact_cold_start_options_give_one_path_on_one_and_two_ranks(tmp_path):
    """With the cold 1 d level factorised (exact Newton steps) and the deep-tail rule the
    pseudo-time path is a smooth function of the start (docs/numerics.md, "Where the rank
    dependence is", "Exact steps with the step rules measured before"): W = 142, H = 140,
    23.7 deg takes the same Newton steps on one rank, from a start perturbed by 1e-10 and on
    two ranks (20 in each of six runs of cold_start_direct_late.md, which also has 3 ranks;
    24 with the rule of the round of the deep-tail rule, cold_start_direct_ser3.md; the
    default's multigrid steps 19 to 20 in cold_start.md), within 1 for a threshold the path
    may sit next to, and at most 26."""
    from conftest import read_summary, run_cli
    counts = {}
    for name, ranks, extra in (("one", None, []), ("perturbed", None,
                                                   ["-ngf_start_perturbation", "1e-10"]),
                               ("two", 2, [])):
        r = run_cli(["run", str(ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"),
                     "--out", str(tmp_path / name), "--no-plot", "-ngf_quiet",
                     "--set", "geometry.spacing=1"] + EXACT_COLD_START + extra, ranks=ranks)
        assert r.returncode == 0, r.stderr
        first = read_summary(tmp_path / name)["solver"]["levels"][0]
        assert [p["phase"] for p in first["phases"]] == ["ptc"]       # no fallback
        counts[name] = first["snes_its"]
    assert max(counts.values()) - min(counts.values()) <= 1, counts
    assert max(counts.values()) <= 26, counts        # (28 to 31 before the deep-tail rule)


def test_the_wide_cold_start_on_three_ranks_has_no_false_krylov_stop(tmp_path):
    """On 3 ranks the W = 142, H = 140, 23.7 deg cold 1 d level met a false Krylov stop: an
    ILU(0) spike of the preconditioned residual ended GMRES after one iteration with the true
    residual unmoved (docs/numerics.md, "The false Krylov stop"), and the level took 21 Newton
    steps (runs/bench/results/cold_start.md of the round of the deep-tail rule's late parts).
    The deep-tail start's PTC checks the stop on the row-scaled true residual
    (``multigrid.DEEP_TAIL_RESIDUAL_CHECK``): the issue's at most 20 steps, in one PTC phase."""
    from conftest import read_summary, run_cli
    r = run_cli(["run", str(ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"),
                 "--out", str(tmp_path), "--no-plot", "-ngf_quiet",
                 "--set", "geometry.spacing=1"], ranks=3)
    assert r.returncode == 0, r.stderr
    first = read_summary(tmp_path)["solver"]["levels"][0]
    assert [(p["phase"], p.get("residual_check")) for p in first["phases"]] == [("ptc", 0.5)]
    assert first["snes_its"] <= 20, first


def test_a_pseudo_transient_phase_takes_the_linear_fluidity_step_from_its_dtau():
    """``-ngf_ptc_linear_step_dtau`` (the deep-tail rule's 3000): a PTC phase's step control
    moves the falling fluidity linearly in (v, g) once its controller's dtau reaches it, in
    (ell, ln g) before; a Newton phase's follows ``-ngf_fluidity_step``. (The wiring through a
    solve: the phase record's ``linear_step_from``, tested above.)"""
    from ngfpetsc import config
    from ngfpetsc.linesearch import MeritLineSearch
    from ngfpetsc.pseudo_transient import SER
    from ngfpetsc.solver import scene_grid
    from ngfpetsc.strategy import Strategy
    sc = scene(W=19.0, H=20.0, spacing=1.0, theta=28.0)
    problem = Strategy(config.read({})).problem(sc, scene_grid(sc, 20.0, 1.0, 1.0))
    ptc = SER(dtau=10.0, linear_step_dtau=3000.0)
    step = MeritLineSearch(problem, merit=False, pseudo_time=ptc)
    assert not step.linear and not step._moved
    ptc.dtau = 3000.0
    assert step.linear and step._moved
    assert not MeritLineSearch(problem, pseudo_time=SER(dtau=1e6)).linear     # not asked for
    assert MeritLineSearch(problem, fluidity_step="linear").linear
