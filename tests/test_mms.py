"""Manufactured solutions: every term active (shear flux, floor, gravity, Coulomb wall traction,
non-local diffusion, local relaxation with mu spanning (0, 0.55) across mu_s).

Design order: 2 (second-order finite volumes: two-point fluxes, midpoint rule, second-order
one-sided gradients on boundary rows). The manufactured fields are smooth, so the max-norm error
must fall by 4 per halving asymptotically; we assert the last observed order within 2 +- 0.2
and every order above 1.7 (the first level, 8 x 8 cells, is pre-asymptotic: measured 1.85).
"""
import numpy as np
import pytest

from conftest import observed_orders, scene, solved
from ngfpetsc.mms import Manufactured


@pytest.mark.parametrize("walls, form", [("friction", "steady"), ("frictionless", "steady"),
                                         ("friction", "dynamic")])
def test_manufactured_solution_converges_at_second_order(walls, form):
    """``form = "dynamic"``: the steady equations of the dynamic form (what its time
    integration converges to; the 6-9 % lower Q* of docs/validation.md is the difference
    between the two forms' steady equations) solved by Newton on a manufactured solution with
    friction walls (the wall slipping, every term active, mu across mu_s so the signed rate
    k(mu) changes sign): independent of the time integration, the same order as the steady
    form. (The frictionless column's exact offset is checked in runs/validation/forms.py.)"""
    errors = []
    for n in (8, 16, 32, 64):
        sc = scene(W=2.0, H=2.0, spacing=2.0 / n, walls=walls, effects={"form": form})
        mf = Manufactured(W=2.0, H=2.0, theta=sc.theta, m=sc.material, mu_w=sc.effects.mu_w,
                          form=form)
        sol, u = solved(sc, mms=mf)
        x, z = np.meshgrid(sol.grid.x, sol.grid.z)
        v, g = mf.exact(x, z)
        errors.append([np.abs(u[..., 0] - v).max() / np.abs(v).max(),
                       np.abs(u[..., 1] - g).max() / np.abs(g).max()])
    orders = observed_orders(errors)
    print(f"MMS errors (v, g), {walls}, {form}:", errors, "orders:", orders.tolist())
    assert np.all(orders > 1.7), orders
    assert np.all(np.abs(orders[-1] - 2.0) < 0.2), orders
