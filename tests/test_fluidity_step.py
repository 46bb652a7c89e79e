"""The Newton phases' step where ln g falls: linear in the physical fields (v, g)
(``grid.fluidity_falls_linearly``, ``-ngf_fluidity_step``; docs/numerics.md, "The e-fold
bound")."""
import numpy as np
import pytest

from ngfpetsc.grid import TAIL_FLUIDITY, fields_from_state, fluidity_falls_linearly


def _state(n=400, seed=3):
    rng = np.random.default_rng(seed)
    ell = rng.uniform(0.1, 3.0, n)
    lng = rng.uniform(-60.0, 1.0, n)        # the creeping tail and the flowing layer
    return ell, lng, rng.normal(size=n), rng.normal(scale=0.6, size=n)


def test_where_ln_g_falls_the_fields_move_linearly_and_elsewhere_the_stored_unknowns_do():
    ell, lng, d_ell, d_lng = _state()
    ell_new, lng_new = fluidity_falls_linearly(ell, lng, d_ell, d_lng)
    v, g = fields_from_state(ell, lng)
    v_new, g_new = fields_from_state(ell_new, lng_new)
    fall = (d_lng < 0) & (d_lng > -1)
    assert fall.any() and (~fall & (d_lng < 0)).any() and (d_lng > 0).any()
    # g + dg with dg = g d_lng; v + dv, dv = h d_ell + ell g h' d_lng (v = ell h(g))
    np.testing.assert_allclose(g_new[fall], g[fall] * (1 + d_lng[fall]), rtol=1e-12)
    gc = TAIL_FLUIDITY
    h = g * gc / (g + gc)
    dv = h * d_ell + ell * g * gc**2 / (g + gc) ** 2 * d_lng     # ell g dh/dg d ln g
    np.testing.assert_allclose(v_new[fall], (v + dv)[fall], rtol=1e-10, atol=1e-300)
    # rising ln g, and a fall the linear g would take through zero: the step in (ell, ln g)
    assert np.array_equal(ell_new[~fall], (ell + d_ell)[~fall])
    assert np.array_equal(lng_new[~fall], (lng + d_lng)[~fall])


@pytest.mark.parametrize("a", [1e-4, 1e-6])
def test_the_path_is_tangent_to_the_newton_step(a):
    """The merit search's Armijo test assumes the trial path leaves X along the Newton
    direction: (new - X) / a -> (d_ell, d_lng) as a -> 0, with an O(a) error."""
    ell, lng, d_ell, d_lng = _state()
    ell_new, lng_new = fluidity_falls_linearly(ell, lng, a * d_ell, a * d_lng)
    assert np.max(np.abs((lng_new - lng) / a - d_lng)) < 10 * a
    assert np.max(np.abs((ell_new - ell) / a - d_ell) / (np.abs(ell) + 1)) < 50 * a


def test_a_deep_narrow_channel_takes_fewer_newton_steps_to_the_same_solution():
    """W = 19, H = 140, 1 d (the robustness matrix's deep case): the second-order stage
    moves the tail's ln g by several e-folds, which the step in ln g closes at about one per
    Newton step (the matrix: 21 Newton steps in all before the linear step, 18 with it;
    runs/stress/results/matrix.md)."""
    from conftest import petsc_options
    from ngfpetsc.solver import solve
    from ngfpetsc.scene import load_scene
    from conftest import ROOT
    sc = load_scene(ROOT / "runs" / "paper" / "fig2_theta28.0.toml",
                    ["geometry.H=140", "geometry.spacing=1.0"])
    linear = solve(sc, verbose=False)
    with petsc_options({"ngf_fluidity_step": "log"}):
        log = solve(sc, verbose=False)
    assert linear.converged and log.converged
    assert linear.snes_its_total < log.snes_its_total
    assert abs(linear.flow_rate() / log.flow_rate() - 1) < 1e-8
