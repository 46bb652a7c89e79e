"""The assembled Jacobian against central finite differences of the residual, term by term.

Each configuration switches on a different set of terms (see ngfpetsc.problem); the state is a
converged solution smoothly perturbed, so every term is evaluated away from its solution and
inside the physical domain. Central differences with step h have error O(h^2) + O(eps R / h),
R the size of the row's terms. On wall rows R is far above the row's Jacobian scale (cancelling
face fluxes), so the roundoff part dominates at small steps: frictionless walls, row 16 of the
first case, 1.1e-7 / 1.2e-6 / 6.7e-6 of the row scale at h = 1e-5 / 1e-6 / 1e-7 relative. With
h = 1e-5 both parts stay near 1e-7, so 1e-6 leaves a margin yet catches any missing or wrong
entry (those are O(1) of the row).
"""
import numpy as np
import pytest

from conftest import scene, solved
from ngfpetsc.grid import fields_from_state, state_from_fields
from ngfpetsc.mms import Manufactured
from ngfpetsc.problem import HeapFlowProblem

CASES = {
    "friction, non-local": dict(walls="friction"),
    "frictionless, non-local": dict(walls="frictionless"),
    "no-slip, non-local": dict(walls="no_slip"),
    "frictionless, local (A = 0)": dict(walls="frictionless", effects={"rheology": "local"},
                                        theta=25.0),
    "friction, local (smoothed wall law)": dict(walls="friction", theta=28.0,
                                                effects={"rheology": "local", "local_eps": 1e-2}),
    "anisotropic cells dx = 4 dz": dict(walls="friction", spacing=[1.0, 0.25], W=6.0),
    # the slip velocities at the wall are O(0.1-1) here: v_w0 = 0.3 puts them on the curve
    "friction, rate-dependent wall law": dict(walls="friction", effects={
        "wall_law": "rate_dependent", "mu_w1": 0.5, "v_w0": 0.3}),
    # both walls (the other cases solve the mirrored half width): the wall x = W, where mu_x < 0
    "friction, full width": dict(walls="friction", geometry={"symmetry": "none"}),
    "friction, full width, wall half cells at their centroids": dict(
        walls="friction", geometry={"symmetry": "none"},
        solver={"wall_stress_ratio": "traction_centroid"}),
    # the wall half cells evaluated at their centroids (solver.wall_stress_ratio), every wall
    # row then through the inner face's ratio and the wall column's d ln g / dz
    "friction, wall half cells at their centroids": dict(walls="friction", solver={
        "wall_stress_ratio": "traction_centroid"}),
    "friction, local, rate-dependent wall law": dict(walls="friction", theta=28.0, effects={
        "rheology": "local", "local_eps": 1e-2, "wall_law": "rate_dependent", "mu_w1": 0.5,
        "v_w0": 0.3}),
}


def perturbed(sol, amp=0.02):
    X = sol.X.copy()
    gr = sol.grid
    x, z = np.meshgrid(gr.x[:gr.ncols], gr.z)
    a = X.getArray().reshape(gr.nz, gr.ncols, 2)
    v, g = fields_from_state(a[..., 0], a[..., 1])
    v = v * (1 + amp * np.sin(1.3 * x + 0.7 * z))
    g = g * np.exp(amp * np.cos(0.9 * x - 1.1 * z))
    a[..., 0], a[..., 1] = state_from_fields(v, g)
    return X


def dense_jacobians(problem, X, rel=1e-5):
    J = problem.grid.da.createMatrix()
    problem.jacobian(None, X, J, J)
    Jd = J.convert("dense").getDenseArray().copy()
    x0 = X.getArray().copy()
    F0, F1 = X.duplicate(), X.duplicate()
    Jfd = np.zeros_like(Jd)
    typical = np.where(np.arange(x0.size) % 2 == 0, np.abs(x0[0::2]).max(), np.abs(x0[1::2]).max())
    for k in range(x0.size):
        h = rel * max(abs(x0[k]), 1e-3 * typical[k])
        X.getArray()[:] = x0
        X.getArray()[k] += h
        problem.residual(None, X, F1)
        X.getArray()[:] = x0
        X.getArray()[k] -= h
        problem.residual(None, X, F0)
        Jfd[:, k] = (F1.getArray() - F0.getArray()) / (2 * h)
    X.getArray()[:] = x0
    return Jd, Jfd


def check(problem, X):
    assert problem.physical(problem.patch(X))
    Jd, Jfd = dense_jacobians(problem, X)
    assert np.all(np.isfinite(Jfd))
    row_scale = np.abs(Jfd).max(axis=1, keepdims=True)
    err = np.abs(Jd - Jfd) / row_scale
    gr = problem.grid
    wall = np.zeros((gr.nz, gr.ncols, 2), dtype=bool)
    wall[:, [0, -1], :] = True
    wall = wall.ravel()
    assert err[wall].max() < 1e-6, f"wall rows: {err[wall].max():.2e}"
    assert err.max() < 1e-6, (f"max {err.max():.2e} at row "
                              f"{np.unravel_index(err.argmax(), err.shape)}")


@pytest.mark.parametrize("name", CASES)
def test_jacobian_matches_finite_differences(name):
    kw = dict(W=3.0, H=3.0, spacing=[0.5, 0.375], theta=30.0)
    kw.update(CASES[name])
    sc = scene(**kw)
    sol, _ = solved(sc)
    check(HeapFlowProblem(sc, sol.grid), perturbed(sol))


def test_jacobian_with_manufactured_sources():
    sc = scene(W=2.0, H=2.0, spacing=0.4)
    mf = Manufactured(W=2.0, H=2.0, theta=sc.theta, m=sc.material, mu_w=sc.effects.mu_w)
    sol, _ = solved(sc, mms=mf)
    check(HeapFlowProblem(sc, sol.grid, mms=mf), perturbed(sol))


def test_residual_reuse_follows_the_state():
    """``evaluate`` hands back the previous patch only for the same state: a vector changed in
    place (as SNES and the line search do) is evaluated afresh, and a Jacobian evaluation at
    the same state leaves the residual unchanged."""
    sc = scene(W=3.0, H=3.0, spacing=0.5)
    sol, _ = solved(sc)
    pb = HeapFlowProblem(sc, sol.grid)
    X = perturbed(sol)
    p1, _ = pb.evaluate(X)
    R1 = p1.R.copy()
    assert pb.evaluate(X)[0] is p1
    X.getArray()[7] *= 1.01
    p2, _ = pb.evaluate(X)
    assert p2 is not p1 and not np.array_equal(p2.R, R1)
    fresh, _ = HeapFlowProblem(sc, sol.grid).evaluate(X)
    assert np.array_equal(p2.R, fresh.R)
    J = sol.grid.da.createMatrix()
    pb.jacobian(None, X, J, J)
    assert np.array_equal(pb.evaluate(X)[0].R, fresh.R)


def test_the_step_study_solves_the_row_scaled_newton_system():
    # runs/bench/refine_start.py once solved the unscaled Jacobian, whose fluidity rows span
    # 1e-23 to 1e3: SuperLU lost the tail rows to round-off and the "step" changed ln g by
    # 1e10 there. Its step must satisfy the row-scaled system D J s = D F to round-off.
    from petsc4py import PETSc
    from conftest import load_script
    from ngfpetsc.guess import initial_guess
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import scene_grid, start_scene
    study = load_script("runs/bench/refine_start.py")
    sc = start_scene(load_scene(study.SCENE, ["geometry.spacing=1", "geometry.W=20"]))
    g = sc.geometry
    problem = HeapFlowProblem(sc, scene_grid(sc, g.H, g.dx, g.dz, PETSc.COMM_WORLD))
    r = study.step_study(problem, initial_guess(problem))
    assert r["scaled_relative_residual"] < 1e-10


def test_jacobian_of_a_face_fluidity_given_to_the_shear_flux():
    """``momentum.shear_flux(face_fluidity=...)`` (how a study gives the flux another face
    fluidity, through ``HeapFlowProblem(replace_terms=...)``): its Jacobian from the returned
    combination, here gbar = (g_a + 2 g_b) / 3, checked like every term's."""
    from functools import partial
    from ngfpetsc import momentum

    def lopsided(p, f):
        return (p.g[f.a] + 2.0 * p.g[f.b]) / 3.0, ((f.a, 1.0 / 3.0), (f.b, 2.0 / 3.0))

    sc = scene(W=3.0, H=3.0, spacing=[0.5, 0.375], theta=30.0, walls="friction")
    sol, _ = solved(sc)
    flux = partial(momentum.shear_flux, face_fluidity=lopsided)
    problem = HeapFlowProblem(sc, sol.grid, replace_terms={"shear_flux": flux})
    assert flux in problem.terms
    check(problem, perturbed(sol))
