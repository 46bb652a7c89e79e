"""The pieces of the regularised local law: the smoothed kink, the exact g root, the smoothed
wall."""
from dataclasses import replace
from decimal import Decimal, getcontext

import numpy as np
import pytest

from conftest import scene, solved
from ngfpetsc import fluidity
from ngfpetsc.grid import fields_from_state, state_from_fields
from ngfpetsc.problem import HeapFlowProblem
from ngfpetsc.rheology import Material


def test_smoothed_kink_keeps_full_precision_in_rigid_zones():
    # s = (q + sqrt(q^2 + eps^2)) / 2 against 50-digit decimal arithmetic. Below the kink the
    # textbook form cancels (|q| / s = 4 q^2 / eps^2 ~ 6e7 at eps = 1e-4, q = -0.38, so about
    # 1e-16 * 6e7 relative); the stable form must be within a few ulps everywhere.
    getcontext().prec = 50
    eps = 1e-4
    q = np.array([-0.38, -0.1, -1e-3, -1e-5, 0.0, 1e-5, 1e-3, 0.26])
    s, ds = fluidity.smooth_excess(q, eps)
    exact = np.array([float((Decimal(x) + (Decimal(x)**2 + Decimal(eps)**2).sqrt()) / 2)
                      for x in q])
    assert np.max(np.abs(s / exact - 1)) < 1e-15
    naive = 0.5 * (q + np.sqrt(q * q + eps * eps))
    assert abs(naive[0] / exact[0] - 1) > 1e-10          # what the stable form avoids
    d_exact = np.array([float((1 + Decimal(x) / (Decimal(x)**2 + Decimal(eps)**2).sqrt()) / 2)
                        for x in q])
    assert np.max(np.abs(ds / d_exact - 1)) < 1e-14


@pytest.mark.parametrize("eps, rounding", [(1e-3, 1e-13), (1e-4, 1e-12)])
def test_fluidity_root_zeroes_every_g_row(eps, rounding):
    # After elimination every g row of the local law is zero to rounding (relative to the row's
    # scale), whatever the velocity field: here a converged solution with v perturbed by 5 %.
    # 1e-4 is the eps of the paper's local-law runs; next to the kink the rounding of
    # mu = |grad v| / g (1e-16) is amplified by the source's sensitivity mu_s / eps.
    sc = scene(W=6.0, H=6.0, spacing=0.5, theta=28.0,
               effects={"rheology": "local", "local_eps": eps})
    sol, _ = solved(sc)
    X = sol.X.copy()
    gr = sol.grid
    a = X.getArray().reshape(gr.nz, gr.ncols, 2)
    v, g = fields_from_state(a[..., 0], a[..., 1])
    x, z = np.meshgrid(gr.x[:gr.ncols], gr.z)
    a[..., 0], a[..., 1] = state_from_fields(v * (1 + 0.05 * np.sin(1.7 * x + 0.4 * z)), g)
    problem = HeapFlowProblem(sc, gr)
    p, _ = problem.evaluate(X)
    before = problem.row_errors(p)[..., 1].max()
    problem.eliminate_fluidity(X)
    p, _ = problem.evaluate(X)
    after = problem.row_errors(p)[..., 1].max()
    assert before > 1e-3
    assert after < rounding
    v_after, _ = fields_from_state(*np.moveaxis(X.getArray().reshape(gr.nz, gr.ncols, 2), -1, 0))
    assert np.allclose(v_after, v * (1 + 0.05 * np.sin(1.7 * x + 0.4 * z)), rtol=1e-14, atol=0)


def test_fluidity_root_is_the_mu_of_I_law_where_the_layer_flows():
    # Far above the kink the root is g = gdot / mu(I), I = gdot / sqrt(P), up to eps^2 / q^2.
    m = Material()
    P = np.array([0.5, 2.0, 8.0])
    inertial = np.array([0.05, 0.3, 2.0])
    gdot = inertial * np.sqrt(P)
    g = fluidity.local_fluidity_root(gdot, P, m, eps=1e-6)
    mu = m.mu_s + m.dmu * inertial / (m.I_0 + inertial)
    assert np.max(np.abs(g * mu / gdot - 1)) < 1e-9


def test_eps_continuation_retries_gentler_ratios_then_stops_with_the_reason():
    # Every eps step below the first is made to fail (one Newton iteration allowed): the
    # continuation must try each ratio of LOCAL_EPS_RATIOS once from eps = 1e-2, then stop with
    # a reason and a failure message that say so (not loop, not report success).
    from ngfpetsc import config, solver
    from ngfpetsc.newton import newton
    from ngfpetsc.strategy import LOCAL_EPS_FIRST, LOCAL_EPS_RATIOS, Strategy
    tried = []

    def one_iteration_below_first_eps(problem, X, cfg, verbose, run):
        eps = problem.scene.effects.local_eps
        if eps < LOCAL_EPS_FIRST:
            tried.append(eps)
            run = replace(run, max_it=1)
        return newton(problem, X, cfg, verbose, run)

    sc = scene(W=6.0, H=8.0, spacing=0.5, theta=28.0,
               effects={"rheology": "local", "local_eps": 1e-4})
    strategy = Strategy(config.read(sc.solver), newton=one_iteration_below_first_eps)
    sol = solver.solve(sc, verbose=False, strategy=strategy)
    assert not sol.converged
    assert "local_eps continuation stopped at 0.01" in sol.reason
    assert np.allclose(np.array(tried) / LOCAL_EPS_FIRST, LOCAL_EPS_RATIOS)
    assert "gentlest ratio" in solver.failure_message(sol)


def test_eps_continuation_to_the_exact_law_terminates():
    # Target eps = 0 (the exact law): each step must lower eps or reach the target. Rounding
    # eps to 12 decimals once left it at 1e-12 for ever (after a failed step the ratio is 0.71,
    # and 1e-12 * 0.71 rounds back to 1e-12), and the Bagnold test hung. The first step below
    # the first eps is made to fail, every later phase to converge at once.
    from dataclasses import replace
    from ngfpetsc import config
    from ngfpetsc.solution import SolveLog
    from ngfpetsc.strategy import LOCAL_EPS_FIRST, Strategy
    sc = scene(W=2.0, H=4.0, spacing=0.5, theta=26.0, walls="frictionless",
               effects={"rheology": "local", "local_eps": LOCAL_EPS_FIRST})
    first, _ = solved(sc)
    seen = []

    def converged_at_once(problem, X, cfg, verbose, run):
        seen.append(problem.scene.effects.local_eps)
        assert len(seen) < 200, "the continuation does not end"
        return replace(first, scene=problem.scene, problem=problem, X=X, log=SolveLog(),
                       converged=len(seen) > 1)

    target = sc.replace(**{"effects.local_eps": 0.0})
    sol, records = Strategy(config.read(target.solver), newton=converged_at_once) \
        .continue_local_eps(target, first, False, n_stage=1)
    assert sol.converged and seen[-1] == 0.0
    assert seen[1] > seen[0] and np.all(np.diff(seen[1:]) < 0)   # the retry, then downwards
    assert len(records) == len(seen)


def _scaled(W, eps=None):
    """Q' and v'_max at 28 deg on a W x W channel with 16 x 16 cells (spacing W / 16)."""
    from ngfpetsc.output import collect
    effects = {"rheology": "local", "local_eps": eps} if eps is not None else {}
    sol, _ = solved(scene(W=W, H=W, spacing=W / 16, theta=28.0, effects=effects))
    s = collect(sol)["scalars"]
    return np.array([s["Q_prime"], s["v_max_prime"]])


def test_local_rheology_collapses_across_widths_but_ngf_does_not():
    # The local law has no length scale: with x, z ~ W, P ~ W, v ~ W^(3/2) and g ~ W^(1/2) the
    # equations map onto themselves, so on grids with the same cells per width Q' = Q* / W^(5/2)
    # and v'_max = v_max / W^(3/2) are equal at equal tan(theta) (the paper's exact collapse).
    # Only the wall regularisation breaks it: its slip velocity 100 eps^2 is absolute, not
    # ~ W^(3/2), so the mismatch must be O(eps^2): about 10x smaller per half decade of eps.
    gap = {}
    for eps in (10**-3.5, 1e-4):
        a, b = _scaled(4.0, eps), _scaled(8.0, eps)
        gap[eps] = np.abs(b / a - 1)
    print("local collapse mismatch (Q', v'_max):", gap)
    assert np.all(gap[1e-4] < 3e-5)
    ratio = gap[10**-3.5] / gap[1e-4]
    assert np.all((ratio > 5) & (ratio < 15)), ratio
    # the non-local law has the length A d: its Q' changes by tens of % between the widths
    a, b = _scaled(4.0), _scaled(8.0)
    assert abs(b[0] / a[0] - 1) > 0.1


def test_an_eps_step_starts_from_the_previous_solution_at_fixed_stress():
    # A static zone's stress hardly depends on eps, its creep g ~ eps^2 does. The start of an eps
    # step (HeapFlowProblem.continue_local_eps) rescales g at fixed mu and ell, so v scales
    # with g and mu = |grad v| / g keeps its value: the momentum rows of the static zone stay
    # nearly balanced. Keeping v instead (the start before) moves every static node's mu.
    sc = scene(W=6.0, H=14.0, spacing=0.5, theta=26.0,
               effects={"rheology": "local", "local_eps": 2e-3})
    sol, _ = solved(sc)
    half = HeapFlowProblem(sc.replace(**{"effects.local_eps": 1e-3}), sol.grid)
    p0 = half.patch(sol.X)
    static = (p0.mu < half.material.mu_s - 0.02).reshape(p0.ym, p0.xm)
    assert static.sum() > 20

    def v_row_errors(X):
        p, _ = half.evaluate(X)
        return half.row_errors(p)[..., 0][static]

    kept = sol.X.copy()
    half.eliminate_fluidity(kept)
    moved = sol.X.copy()
    half.continue_local_eps(moved, 2e-3)
    g_ratio = np.exp(moved.getArray()[1::2] - sol.X.getArray()[1::2])[static.ravel()]
    assert np.allclose(g_ratio, 0.25, rtol=0.15)        # creep ~ eps^2
    kept, moved = v_row_errors(kept), v_row_errors(moved)
    assert kept.max() > 0.1
    # what is left is the O(eps^2 / (mu - mu_s)^2) change of the ratio next to the yield surface
    assert moved.max() < 0.25 * kept.max() and np.median(moved) < 0.1 * np.median(kept)
