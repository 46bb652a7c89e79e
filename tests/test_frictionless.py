"""Frictionless walls: the analytic limits of SPEC.md section 3."""
import math

import numpy as np
import pytest

from conftest import observed_orders, scene, solved
from reference import bagnold_velocity, column_bvp, nonlocal_column
from ngfpetsc.column import NoFlowError
from ngfpetsc.solver import solve


def column_errors(theta, levels, reference, **kw):
    H = 10.0
    errors = []
    for n in levels:
        h = H / n
        sol, u = solved(scene(W=4 * h, H=H, spacing=h, theta=theta, walls="frictionless", **kw))
        assert np.ptp(u[..., 0], axis=1).max() <= 1e-12 * u[..., 0].max()   # x-invariant
        v_ref, g_ref = reference(sol.grid.z, H, math.radians(theta), sol.scene.material)
        ev = np.abs(u[:, 2, 0] - v_ref).max() / v_ref.max()
        eg = np.abs(u[:, 2, 1] - g_ref).max() / g_ref.max() if g_ref is not None else 0.0
        errors.append([ev, eg])
    return np.array(errors)


def test_local_rheology_matches_bagnold_at_order_three_halves():
    # v = c (H^1.5 - z^1.5): v'' ~ z^-1/2 is singular at the free surface, so the second-order
    # scheme's midpoint/trapezoid sums converge there at order 3/2 (sum_j h^3 (j h)^-3/2).
    e = column_errors(26.0, (10, 20, 40, 80, 160),
                      lambda z, H, th, m: (bagnold_velocity(z, H, th, m), None),
                      effects={"rheology": "local", "local_eps": 0.0})   # exact law
    orders = observed_orders(e[:, 0])
    print("Bagnold errors:", e[:, 0], "orders:", orders)
    assert np.all(np.abs(orders - 1.5) < 0.1), orders
    assert e[-1, 0] < 1e-3


def falls_like(e, levels, p):
    """Each error at most the coarsest one scaled by (h / h_0)^p (5 % slack)."""
    h = levels[0] / np.asarray(levels, dtype=float)
    return np.all(e <= 1.05 * e[0] * h**p)


def test_nonlocal_column_matches_independent_1d_solution():
    # Smooth except for the sqrt(z) source g_loc ~ sqrt(P): v converges at order 2, g with an
    # error a h^(3/2) + b h^2 (the sqrt near z = 0; in this x-invariant column the face stress
    # ratio gives mu = tan(theta) exactly, so the g equation is linear and its h^2 part small):
    # successive orders between 1.5 and 1.9 (1.50, 1.71 on 40-80-160), so the error is asked to
    # fall at least like h^(3/2) from the coarsest level.
    levels = (10, 20, 40, 80, 160)
    e = column_errors(24.0, levels, nonlocal_column)
    ov, og = observed_orders(e[:, 0]), observed_orders(e[:, 1])
    print("A = 0.48 column errors:", e.tolist(), "orders v:", ov, "g:", og)
    assert np.all(ov > 1.85), ov
    assert falls_like(e[:, 1], levels, 1.5), og
    assert e[-1, 0] < 1e-4 and e[-1, 1] < 1e-4


def dynamic_column_reference(z, H, theta, m):
    v, g, _ = column_bvp(H, theta, m, "dynamic")
    return v(z), g(z)


def test_dynamic_form_column_matches_collocation_at_order_two():
    # The steady state of the dynamic form on the x-invariant column against scipy's
    # solve_bvp (tests/reference.py). Its sink b mu g^2 / sqrt(P) is singular at the free
    # surface; with the singular weight averaged exactly over each control volume the scheme
    # keeps order 2 in v, and g converges with an h^(3/2) part from the weight's z^(-1/2)
    # against the nodal g^2 (successive orders 1.59 to 1.65 from 10 to 160 cells, the error
    # 1.2e-4 at 160; with the nodal |grad v| / g for mu the h^2 part was larger and hid it,
    # orders 1.82 to 1.97, 1.9e-4). With the midpoint value 1 / sqrt(P) the error in g stalled
    # at 6 to 11 % in the top cell and v at 0.4 % (orders 0.2).
    levels = (10, 20, 40, 80, 160)
    e = column_errors(24.0, levels, dynamic_column_reference, effects={"form": "dynamic"})
    ov, og = observed_orders(e[:, 0]), observed_orders(e[:, 1])
    print("dynamic column errors:", e.tolist(), "orders v:", ov, "g:", og)
    assert np.all(ov > 1.85), ov
    assert falls_like(e[:, 1], levels, 1.5), og
    assert e[-1, 0] < 1e-4 and e[-1, 1] < 2e-4


def test_steady_and_dynamic_forms_differ_by_the_collocation_offset():
    # Where both forms have an exact 1-D answer (frictionless walls) the difference of their
    # flow rates is the model's, not the discretisation's: ngfpetsc's offset Q_dyn / Q_st - 1
    # on 0.125 d equals the collocation offset to within the grid error of each Q* (about
    # 1e-4 relative at 0.125 d, order 2 above).
    H, theta = 10.0, 24.0
    m = None
    Q = {}
    for form in ("steady", "dynamic"):
        sol, u = solved(scene(W=0.5, H=H, spacing=0.125, theta=theta, walls="frictionless",
                              effects={"form": form}))
        m = sol.scene.material
        Q[form] = u[:, 2, 0].sum() * 0.125
    exact = {f: column_bvp(H, math.radians(theta), m, f)[2] for f in Q}
    offset, offset_exact = Q["dynamic"] / Q["steady"] - 1, exact["dynamic"] / exact["steady"] - 1
    print("Q* offset dynamic vs steady:", offset, "collocation:", offset_exact)
    assert offset_exact < -0.005                    # the forms do differ (-0.9 % here)
    assert abs(offset - offset_exact) < 3e-4


@pytest.mark.parametrize("walls", ["frictionless", "friction"])
def test_below_yield_there_is_no_flow(walls):
    sc = scene(W=4.0, H=5.0, spacing=0.5, theta=math.degrees(math.atan(0.37)), walls=walls)
    sol = solve(sc, verbose=False)
    assert sol.static and sol.converged
    # the static summary has the flowing one's keys (issue 26: it had its own key set, which
    # lacked lambda_points and lambda_local_spread), with nothing flowing and no tail fitted
    from ngfpetsc.output import collect
    static = collect(sol)["scalars"]
    flowing = collect(solve(sc.replace(**{"control.theta_deg": 28.0}), verbose=False))["scalars"]
    assert static.keys() == flowing.keys()
    assert static["Q_star"] == static["v_max"] == 0.0
    assert static["lambda"] is None and static["lambda_points"] is None


def test_flow_vanishes_continuously_at_onset():
    # Just above tan(theta) = mu_s the layer flows, slower the closer to mu_s.
    Q = []
    for dt in (0.04, 0.02, 0.01):
        theta = math.degrees(math.atan(0.3819 + dt))
        sol, u = solved(scene(W=2.0, H=10.0, spacing=0.5, theta=theta, walls="frictionless"))
        Q.append(u[..., 0].mean())
    assert Q[0] > Q[1] > Q[2] > 0


def test_steeper_than_mu_2_has_no_steady_state():
    with pytest.raises(NoFlowError, match="mu_2"):
        solve(scene(W=4.0, H=5.0, spacing=0.5, theta=33.0), verbose=False)


def test_local_rheology_with_static_zones_converges_as_eps_squared():
    # Friction walls, A = 0: the deep layer and the stuck wall region are static (g = 0 in
    # the exact law). The regularised law (fluidity.local_fluidity) and the smoothed wall law
    # (wall_friction.regularised_coulomb, viscous below the slip velocity 100 eps^2) change the
    # solution by O(eps^2), so successive differences of Q* between eps = 1e-3, 10^-3.5, 1e-4
    # must shrink by the ratio (e1^2 - e2^2) / (e2^2 - e3^2) = 10 (30 % allowed: higher-order
    # terms).
    eps = [1e-3, 10**-3.5, 1e-4]
    Q, sols = [], []
    for e in eps:
        sol, u = solved(scene(W=19.0, H=20.0, spacing=1.0, theta=28.0,
                              effects={"rheology": "local", "local_eps": e}))
        Q.append(sol.flow_rate())
        sols.append((sol, u))
    d1, d2 = abs(Q[0] - Q[1]), abs(Q[1] - Q[2])
    expected = (eps[0]**2 - eps[1]**2) / (eps[1]**2 - eps[2]**2)
    assert abs(d1 / d2 / expected - 1) < 0.3
    assert d2 / Q[2] < 1e-3
    # no creep mechanism in the local law: next to the (stuck) wall, where mu < mu_s, the
    # local velocity falls off far faster with depth than the non-local creeping tail
    # (measured at 1 d: 10^-6.8 against 10^-3.6 of the surface value in the last row)
    _, u_nl = solved(scene(W=19.0, H=20.0, spacing=1.0, theta=28.0))
    u_loc = sols[-1][1]
    assert u_loc[-1, 1, 0] < 1e-2 * u_nl[-1, 1, 0]
    assert u_loc[0, 1, 0] > 0.5 * u_nl[0, 1, 0]        # while the surfaces flow alike



@pytest.mark.parametrize("source_sqrt_P", ["cell_mean", "node"])
def test_the_source_integrates_sqrt_P_exactly_over_each_control_volume(source_sqrt_P):
    # A state of uniform stress ratio (v = a (H - z), g constant: every nodal gradient is exact)
    # makes S(mu, P) = S(mu, 1) sqrt(P). The g row's source must then be S(mu, 1) times the
    # exact integral of sqrt(P) over the node's control volume: the cell mean does it to
    # round-off, the nodal value is 3 / (2 sqrt 2) = 1.061 times too large in the top cell
    # (the h^(3/2) term of Q*, docs/numerics.md).
    from ngfpetsc import fluidity, rheology
    from ngfpetsc.grid import state_from_fields
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.solver import scene_grid
    sc = scene(W=2.0, H=4.0, spacing=0.5, walls="frictionless",
               solver={"source_sqrt_P": source_sqrt_P})
    grid = scene_grid(sc, 4.0, 0.5, 0.5)
    pb = HeapFlowProblem(sc, grid)
    m, dz = sc.material, 0.5
    X = grid.da.createGlobalVec()
    (xs, ys), (xm, ym) = grid.da.getCorners()
    z = grid.z[ys:ys + ym, None] + np.zeros((1, xm))
    g = np.full_like(z, 0.1)
    a = X.getArray().reshape(ym, xm, 2)
    a[..., 0], a[..., 1] = state_from_fields(0.05 * (4.0 - z), g)      # mu = 0.05 / 0.1
    p = pb.patch(X)
    fluidity.local_relaxation(p, m, cell_mean=source_sqrt_P == "cell_mean")
    own = p.own
    mu = p.mu
    assert np.allclose(mu, 0.5, rtol=1e-12)
    area = p.area(own)
    source = area * rheology.relaxation_rate(mu, m) * 0.1 - p.R[2 * own + 1]
    zc = grid.z[p.j[own]]
    mean_root = (2 / 3) * ((zc + dz / 2) ** 1.5 - (zc - dz / 2) ** 1.5) / dz
    exact = area * rheology.local_source(mu, 1.0, m) * math.sqrt(m.phi * math.cos(sc.theta)) \
        * mean_root
    ratio = source / exact
    top = zc == grid.z[0]
    if source_sqrt_P == "cell_mean":
        assert np.allclose(ratio, 1.0, rtol=1e-12, atol=0)
    else:
        assert np.allclose(ratio[top], 3 / (2 * math.sqrt(2)), rtol=1e-12)
        assert np.all(np.abs(ratio[~top] - 1) < 0.01)


@pytest.mark.parametrize("stress_ratio", ["face", "node"])
def test_the_stress_ratio_is_exact_in_the_uniform_layer(stress_ratio):
    # In the x-invariant column tau / P = tan(theta) at every depth, and the discrete momentum
    # balance makes every face's stress ratio (v_b - v_a) / (h gbar) exactly tan(theta). The
    # face form (the default) averages those, so mu = tan(theta) to round-off at every node,
    # whatever g does; the nodal |grad v| / g_n of the earlier versions is off by
    # dz^2 g'' / (4 g) (0.7 % where g decays over 3 d at 0.5 d), which the source amplifies
    # near mu_s: the 0.9 % v_max deficit of the wide channel (docs/numerics.md).
    sc = scene(W=2.0, H=10.0, spacing=0.5, theta=24.0, walls="frictionless",
               solver={"stress_ratio": stress_ratio})
    sol, _ = solved(sc)
    mu = sol.problem.patch(sol.X).mu
    err = np.abs(mu / math.tan(sc.theta) - 1.0).max()
    if stress_ratio == "face":
        assert err < 1e-10, err
    else:
        assert err > 1e-3, err
