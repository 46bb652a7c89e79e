"""Friction walls: the discrete complementarity holds at every wall node.

With the converged residual R (VI convention) the wall traction is tau_w = mu_w P - R_v / dz,
so the conditions read: v_wall >= 0, R_v >= 0 (tau_w <= mu_w P), v_wall R_v = 0. SNESVI (RSLS)
puts sticking nodes exactly on the bound, and the solve stops when every row satisfies
|R_i| <= rtol * (sum of |terms| of row i), rtol = 1e-9 (VI rows at the bound: only R_i < 0
counts), which is the tolerance asserted here.
"""
import numpy as np

from conftest import scene, solved
from ngfpetsc.grid import V

RTOL = 1e-9


def test_complementarity_at_every_wall_node_with_stick_and_slip():
    sc = scene(W=6.0, H=8.0, spacing=0.25, theta=28.0)
    sol, u = solved(sc)
    p, _ = sol.problem.evaluate(sol.X)
    R, S = p.owned_rows(p.R)[..., V], p.owned_rows(p.R_abs)[..., V]
    for i in (0, sol.grid.nx):       # both walls (a mirrored grid solves only the left one)
        if i >= sol.grid.ncols:
            continue
        v, r, s = u[:, i, V], R[:, i], S[:, i]
        assert np.all(v >= 0.0)
        stick = v == 0.0
        assert np.all(r >= -RTOL * s)                       # traction <= mu_w P everywhere
        assert np.all(np.abs(r[~stick]) <= RTOL * s[~stick])   # slipping: traction = mu_w P
        assert np.all(np.abs(v * r) <= RTOL * s * v.max())   # v (mu_w P - tau_w) ~ 0
        # the paper's situation: the upper wall slips, the deep wall sticks
        assert stick.sum() > 0 and (~stick).sum() > 0
        z = sol.grid.z
        assert z[~stick].max() < z[stick].min()


def test_walls_are_symmetric_and_slow_the_flow():
    # the full width, so that the symmetry is the solution's, not the mirrored grid's
    sc = scene(W=6.0, H=8.0, spacing=0.25, theta=26.0, geometry={"symmetry": "none"})
    _, u = solved(sc)
    v = u[..., V]
    assert np.allclose(v, v[:, ::-1], rtol=1e-8, atol=1e-12 * v.max())
    assert np.all(v[0, 0] < v[0, v.shape[1] // 2])
    _, u0 = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=26.0, walls="frictionless"))
    _, u1 = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=26.0, walls="no_slip"))
    q0, q, q1 = (w[..., V].mean() for w in (u0, u, u1))
    # Walls only take momentum out: both wall laws flow less than frictionless walls. (No-slip
    # is not bounded by friction: its wall traction is the material's own mu P, up to mu_2 P,
    # and the high shear at the wall feeds fluidity into the bulk.)
    assert q0 > q > 0 and q0 > q1 > 0
    assert np.all(u1[:, [0, -1], V] == 0.0)


def test_vi_and_semismooth_complementarity_agree():
    # Two independent treatments of the same complementarity: SNESVI (reduced-space active set)
    # and min(c v, R) rows under plain Newton. Both stop at pointwise residual 1e-9, so their
    # solutions agree to that order.
    sc = scene(W=6.0, H=8.0, spacing=0.25, theta=28.0)
    _, a = solved(sc)
    _, b = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0,
                        solver={"complementarity": "semismooth"}))
    va, vb = a[..., V], b[..., V]
    assert np.allclose(va, vb, rtol=1e-7, atol=1e-9 * va.max())
    assert np.array_equal(va[:, 0] == 0, vb[:, 0] == 0)      # the same stick set


def test_near_onset_converges_inside_the_physical_bounds():
    # W = 10, theta = 22.0 deg: a thin, slow layer close to the onset of flow (tan(theta) is
    # only 6 % above mu_s), the slowest case for Newton.
    sc = scene(W=10.0, H=20.0, spacing=1.0, theta=22.0)
    sol, u = solved(sc)
    assert sol.pointwise_error < 1e-9
    assert sol.problem.physical(sol.problem.patch(sol.X))
    assert u[..., V].min() >= 0 and u[..., V].max() < 0.2


def test_pseudo_transient_and_newton_reach_the_same_solution():
    # The two globalisations change only the path (PTC modifies the Jacobian, not the
    # residual), so both stop at the same discrete solution, to the solver tolerance.
    a = solved(scene(W=6.0, H=8.0, spacing=0.5, theta=26.0, solver={"globalization": "newton"}))[1]
    sol, b = solved(scene(W=6.0, H=8.0, spacing=0.5, theta=26.0, solver={"globalization": "ptc"}))
    assert [p["phase"] for p in sol.phases] == ["ptc"] * len(sol.phases)
    assert np.allclose(a[..., V], b[..., V], rtol=1e-7, atol=1e-9 * a[..., V].max())


def test_the_fluidity_pseudo_time_term_shifts_only_the_g_rows():
    # SER(rows="fluidity"): J + V / dtau with V = |diag J| on the g rows and 0 on the v rows.
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.pseudo_transient import SER, shifted_jacobian
    sol, _ = solved(scene(W=6.0, H=8.0, spacing=0.5, theta=26.0))
    problem = HeapFlowProblem(sol.scene, sol.grid)
    plain = sol.grid.da.createMatrix()
    problem.jacobian(None, sol.X, plain, plain)
    d0 = plain.getDiagonal().getArray().reshape(-1, 2).copy()
    for rows, expect_v in (("all", d0[:, 0] + np.abs(d0[:, 0]) / 4.0), ("fluidity", d0[:, 0])):
        J = sol.grid.da.createMatrix()
        shifted_jacobian(problem.jacobian, SER(dtau=4.0, rows=rows))(None, sol.X, J, J)
        d = J.getDiagonal().getArray().reshape(-1, 2)
        assert np.allclose(d[:, 0], expect_v, rtol=1e-14, atol=0)
        assert np.allclose(d[:, 1], d0[:, 1] + np.abs(d0[:, 1]) / 4.0, rtol=1e-14, atol=0)


def test_theta_continuation_reaches_the_target_angle():
    from ngfpetsc.grid import create_grid
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc import config
    from ngfpetsc.output import gather_state
    from ngfpetsc.solution import Solution
    from ngfpetsc.strategy import Strategy
    sc = scene(W=6.0, H=8.0, spacing=0.5, theta=24.0)
    g = sc.geometry
    grid = create_grid(g.W, g.H, g.dx, g.dz)
    failed = Solution(scene=sc, grid=grid, X=None, problem=None, converged=False, reason="test")
    sol = Strategy(config.read(sc.solver)).continue_theta(sc, HeapFlowProblem(sc, grid), False,
                                                         first=failed)
    steps = sol.continuation
    assert steps[0]["theta_deg"] == 28.0 and steps[-1]["theta_deg"] == 24.0 and sol.converged
    direct = solved(sc, )[1]
    assert np.allclose(gather_state(grid, sol.X)[..., V], direct[..., V], rtol=1e-7,
                       atol=1e-9 * direct[..., V].max())


def test_deep_narrow_layer_keeps_its_creeping_tail():
    # W = 19 at 28 deg flows in the top ~25 d; below, the creeping tail decays exponentially
    # (v ~ exp(-z / lambda)) down to the floor: at H = 140 it spans 40 decades. The floor acts
    # on the tail like sinh((H - z) / lambda), a relative change of order exp(-2 (H - z) /
    # lambda) < 1e-20 for z <= 100 d and H >= 140 d, so the H = 140 and H = 300 solutions must
    # agree there to the solver's precision: rows converge to 1e-9 relative each, and the tail
    # is built from about 100 rows, so 1e-7 relative at every node (not flushed to zero).
    a, ua = solved(scene(W=19.0, H=140.0, spacing=1.0, theta=28.0))
    b, ub = solved(scene(W=19.0, H=300.0, spacing=1.0, theta=28.0))
    for sol in (a, b):
        assert sol.pointwise_error < 1e-9 and sol.problem.physical(sol.problem.patch(sol.X))
    va, vb = ua[:100, :, V], ub[:100, :, V]
    centre = ua[:, 9, V]
    assert centre.min() > 0 and np.log10(centre[0] / centre[-1]) > 30
    assert np.array_equal(va == 0, vb == 0)                  # the same stuck wall nodes
    flowing = vb > 0
    assert np.all(np.abs(va - vb)[flowing] <= 1e-7 * vb[flowing])


def test_an_option_that_drops_the_wall_bound_is_refused(small_scene, tmp_path):
    """Issue: -snes_type newtonls under SNESVI walls dropped v >= 0 and reported converged
    (min v_wall = -0.0037, Q* 0.1 % high, exit 0). Now a one-line error naming the option."""
    from conftest import run_cli
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "solver.complementarity=vi", "-snes_type", "newtonls"])
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "-snes_type newtonls: solver.complementarity = 'vi' needs" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "fields.h5").exists()


def test_semismooth_walls_never_report_a_negative_wall_velocity():
    """After an inexact (Krylov) solve the semismooth rows leave v_wall = -1e-177 on sticking
    nodes; the result puts them on the bound and re-checks the residual."""
    sc = scene(W=6.0, H=8.0, spacing=0.25, theta=28.0,
               solver={"preset": "mg", "options": {"pc_gmg_direct_points": 0,
                                                    "pc_gmg_coarse_points": 40}})
    sol, u = solved(sc)
    assert not sol.problem.uses_vi and sol.ksp_its > sol.snes_its
    assert np.all(u[:, 0, V] >= 0.0) and np.any(u[:, 0, V] == 0.0)


def _interpolated_stage_runs(fail: set):
    """The runs of a solve whose interpolated stage's first run of each kind in ``fail``
    (phase, SNESVI?, PTC rows) is made to fail (one iteration allowed); (solution, keys)."""
    from dataclasses import replace
    from ngfpetsc import config, solver
    from ngfpetsc.newton import newton
    from ngfpetsc.strategy import Strategy
    runs = []

    def failing(problem, X, cfg, verbose, run):
        key = (run.phase, problem.uses_vi, run.ptc_rows)
        if run.interpolated:
            runs.append(key)
            if key in fail and runs.count(key) == 1:
                run = replace(run, max_it=1)
        return newton(problem, X, cfg, verbose, run)

    sc = scene(W=6.0, H=8.0, spacing=0.25, solver={"continuation": "none"})
    # the nodal route, whose interpolated stage runs the whole chain of
    # Strategy._interpolated_start (the direct second-order attempt runs its Newton phase only)
    cfg = replace(config.read(sc.solver), second_order_start="nodal")
    sol = solver.solve(sc, verbose=False, strategy=Strategy(cfg, newton=failing))
    plain, _ = solved(sc)
    assert sol.converged
    assert abs(sol.flow_rate() / plain.flow_rate() - 1.0) < 1e-7   # the same discrete solution
    return runs


def test_an_interpolated_stage_relaxes_the_fluidity_after_newton():
    # The finest stage's semismooth Newton phase fails: PTC with the pseudo-time term on the
    # fluidity rows comes next, from the same start, and nothing else once it converged.
    runs = _interpolated_stage_runs({("newton", False, "all")})
    first = runs.index(("newton", False, "all"))
    assert runs[first + 1] == ("ptc", False, "fluidity")
    assert all(not vi for _, vi, _ in runs) and ("ptc", False, "all") not in runs


def test_an_interpolated_stage_tries_snesvi_before_pseudo_transient_on_every_row():
    # Newton and the fluidity PTC both fail: the SNESVI fallback comes next, and no PTC on
    # every row once it converged (the order of Strategy._interpolated_start).
    runs = _interpolated_stage_runs({("newton", False, "all"), ("ptc", False, "fluidity")})
    first = runs.index(("ptc", False, "fluidity"))
    assert runs[first + 1] == ("newton", True, "all")          # SNESVI right after
    assert ("ptc", False, "all") not in runs[first:]


RATE = {"wall_law": "rate_dependent", "mu_w1": 0.5, "v_w0": 0.3}


def test_a_rate_dependent_law_with_equal_coefficients_is_the_constant_law():
    """mu_w1 = mu_w0: mu_w(v) = mu_w0 at every v, so the solution is the constant law's (the
    same discrete equations; to the solve's tolerance, 1e-10 of max v)."""
    _, a = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0))
    _, b = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0,
                        effects={"wall_law": "rate_dependent", "mu_w1": 0.32, "v_w0": 0.3}))
    va, vb = a[..., V], b[..., V]
    assert np.allclose(va, vb, rtol=0, atol=1e-10 * va.max())


def test_a_rate_dependent_law_keeps_the_complementarity_exact():
    """mu_w(v) = mu_w0 + (mu_w1 - mu_w0) v / (v + v0), mu_w0 = 0.32 < mu_w1 = 0.5: sticking
    nodes hold with a traction below mu_w0 P, slipping ones carry exactly mu_w(v) P (their rows
    vanish), to the solve's tolerance; the flow lies between the constant laws at mu_w0 and
    mu_w1 (mu_w0 <= mu_w(v) <= mu_w1), and the stick set includes the constant law's."""
    from ngfpetsc.wall_friction import law_of
    sc = scene(W=6.0, H=8.0, spacing=0.25, theta=28.0, effects=RATE)
    sol, u = solved(sc)
    p, _ = sol.problem.evaluate(sol.X)
    R, S = p.owned_rows(p.R)[..., V], p.owned_rows(p.R_abs)[..., V]
    v, r, s = u[:, 0, V], R[:, 0], S[:, 0]
    stick = v == 0.0
    assert np.all(v >= 0.0) and stick.sum() > 0 and (~stick).sum() > 0
    assert np.all(r >= -RTOL * s)
    assert np.all(np.abs(r[~stick]) <= RTOL * s[~stick])
    assert np.all(np.abs(v * r) <= RTOL * s * v.max())
    mu, _ = law_of(sc.effects).coefficient(v[~stick])
    assert np.all((mu > 0.32) & (mu < 0.5))                 # the slipping nodes are on the curve
    q = u[..., V].mean()
    _, lo = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0, mu_w=0.5))
    _, hi = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0, mu_w=0.32))
    assert lo[..., V].mean() < q < hi[..., V].mean()
    assert np.all(stick[hi[:, 0, V] == 0.0])


def test_the_rate_dependent_law_is_checked_like_every_scene_key():
    import pytest

    from ngfpetsc.scene import SceneError
    for effects, key in (({"wall_law": "rate_dependent", "v_w0": 0.3}, "effects.mu_w1"),
                         ({"wall_law": "rate_dependent", "mu_w1": 0.5}, "effects.v_w0"),
                         ({"mu_w1": 0.5}, "effects.mu_w1"),
                         ({"wall_law": "rate_dependent", "mu_w1": 0.5, "v_w0": -1.0},
                          "effects.v_w0"),
                         ({"wall_law": "sticky"}, "effects.wall_law")):
        with pytest.raises(SceneError, match=key.replace(".", r"\.")):
            scene(effects=effects)
    with pytest.raises(SceneError, match=r"effects\.wall_law"):
        scene(walls="no_slip", effects=RATE)


def test_the_stress_ratio_at_a_sliding_wall_is_its_friction_coefficient():
    """The face form's mu_x at a wall node is the wall traction over the pressure where the
    law fixes it (wall_friction.WallRatio): mu_w where the wall slides by more than
    SLIDE_BLEND cells' worth of its shear, the one-sided difference where it sticks."""
    from ngfpetsc.wall_friction import SLIDE_BLEND
    sc = scene(W=6.0, H=8.0, spacing=0.25, theta=28.0)
    sol, u = solved(sc)
    p, _ = sol.problem.evaluate(sol.X)
    sr = p.stress_ratio
    gr = sol.grid
    mux = sr.mux.reshape(gr.nz, gr.ncols)[:, 0]
    stencil = sr.x.value(p.v, p.g).reshape(gr.nz, gr.ncols)[:, 0]
    v, g = (a.reshape(gr.nz, gr.ncols)[:, 0] for a in (p.v[p.own], p.g[p.own]))
    slides = v > SLIDE_BLEND * sc.effects.mu_w * g * gr.dx
    stick = v == 0.0
    assert slides.sum() > 3 and stick.sum() > 3
    np.testing.assert_allclose(mux[slides], sc.effects.mu_w, rtol=1e-14)
    assert np.array_equal(mux[stick], stencil[stick])
    one_sided = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0,
                             solver={"wall_stress_ratio": "one_sided"}))[0]
    q = one_sided.problem.evaluate(one_sided.X)[0]
    assert np.array_equal(q.stress_ratio.mux, q.stress_ratio.x.value(q.v, q.g))
    # ... which at this grid differs from mu_w where the wall slides (the O(dx^2) error)
    wall_q = q.stress_ratio.mux.reshape(gr.nz, gr.ncols)[:, 0]
    assert np.abs(wall_q[slides] - sc.effects.mu_w).max() > 1e-3


def test_the_wall_ratio_blend_is_smooth_through_the_bound():
    """s = 3 q^2 - 2 q^3 of q = v / (SLIDE_BLEND mu_w g dx) (mu_w the larger of a
    rate-dependent law's two coefficients): 0 at and below v = 0, 1 from
    q = 1 on, its derivatives those of central differences everywhere (C1 at both ends)."""
    from ngfpetsc.wall_friction import SLIDE_BLEND, FrictionLaw, WallRatio
    law = WallRatio(FrictionLaw(0.32, 0.5, 0.3))
    g, dx = np.full(9, 0.02), 0.25
    scale = SLIDE_BLEND * 0.5 * g * dx          # a rate-dependent law's larger coefficient
    v = scale * np.array([-0.5, 0.0, 0.1, 0.5, 0.9, 0.999, 1.0, 1.5, 3.0])
    s, m, dm_dv, ds_dv, ds_dg = law.at(v, g, dx)
    assert s[0] == s[1] == 0.0 and np.all(s[6:] == 1.0) and np.all(np.diff(s) >= 0)
    h = 1e-7 * scale
    fd_v = (law.at(v + h, g, dx)[0] - law.at(v - h, g, dx)[0]) / (2 * h)
    fd_g = (law.at(v, g + 1e-7 * g, dx)[0] - law.at(v, g - 1e-7 * g, dx)[0]) / (2e-7 * g)
    hm = 1e-4 * scale      # m is smooth in v > 0 (its own scale v0 = 0.3): a larger step
    fd_m = (law.at(v + hm, g, dx)[1] - law.at(v - hm, g, dx)[1]) / (2 * hm)
    skip = v >= 0.0     # central differences straddle v = 0 only at the bound itself
    np.testing.assert_allclose(ds_dv[skip], fd_v[skip], atol=1e-6 / scale[0])
    np.testing.assert_allclose(ds_dg, fd_g, atol=1e-6 / g[0])
    np.testing.assert_allclose(dm_dv[v > 0], fd_m[v > 0], rtol=1e-6)
    frictionless = WallRatio(None).at(v, g, dx)
    assert np.all(frictionless[0] == 1.0) and np.all(frictionless[1] == 0.0)


def test_which_walls_fix_their_stress_ratio():
    """wall_friction.wall_ratio: friction walls with mu_w below mu_2 (their law), frictionless
    walls and mu_w = 0 (mu_x = 0), none for no-slip walls, the smoothed law and mu_w >= mu_2;
    a rate-dependent law from mu_w0 = 0 blends on its larger value (finite everywhere)."""
    from ngfpetsc.wall_friction import wall_ratio
    mu_2 = scene().material.mu_2
    assert wall_ratio(scene().effects, 0.0, mu_2).law.mu_w == 0.32
    assert wall_ratio(scene().effects, 1e-8, mu_2) is None
    assert wall_ratio(scene(mu_w=1.0).effects, 0.0, mu_2) is None
    assert wall_ratio(scene(walls="no_slip").effects, 0.0, mu_2) is None
    assert wall_ratio(scene(walls="frictionless").effects, 0.0, mu_2).law is None
    assert wall_ratio(scene(mu_w=0.0).effects, 0.0, mu_2).law is None
    rate = scene(mu_w=0.0, effects={"wall_law": "rate_dependent", "mu_w1": 0.4, "v_w0": 0.3})
    law = wall_ratio(rate.effects, 0.0, mu_2)
    out = law.at(np.array([0.0, 1e-4, 1.0]), np.full(3, 1e-2), 0.25)
    assert all(np.all(np.isfinite(a)) for a in out) and out[0][-1] == 1.0
