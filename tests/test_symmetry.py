"""The half-width solve of a mirror-symmetric scene against the full-width solve.

With equal walls the full-width discrete solution is symmetric, and its half solves the
half-width problem (``grid.Grid``: the centre column's equations are half of the full ones, and
its central gradient vanishes). So the two solves must agree to the solver's tolerance
(pointwise relative residual 1e-9; with condition numbers of the Jacobian up to about 1e3 on
these small grids, 1e-7 relative in the fields is a safe bound), at every node and in Q*.
"""
import numpy as np
import pytest

from conftest import scene, solved
from ngfpetsc.grid import V, G
from ngfpetsc.output import collect


@pytest.mark.parametrize("walls", ["friction", "no_slip", "frictionless"])
def test_half_width_equals_full_width(walls):
    kw = dict(W=6.0, H=8.0, spacing=0.25, theta=26.0, walls=walls)
    half, uh = solved(scene(**kw))
    full, uf = solved(scene(**kw, geometry={"symmetry": "none"}))
    assert half.grid.mirror and not full.grid.mirror
    assert half.grid.dofs == 2 * 13 * 32 and full.grid.dofs == 2 * 25 * 32
    scale = uf[..., V].max()
    assert np.allclose(uh[..., V], uf[..., V], rtol=1e-7, atol=1e-9 * scale)
    assert np.allclose(np.log(uh[..., G]), np.log(uf[..., G]), rtol=0, atol=1e-7)
    qh, qf = collect(half)["scalars"], collect(full)["scalars"]
    for key in ("Q_star", "v_max"):
        assert abs(qh[key] - qf[key]) <= 1e-8 * abs(qf[key]), key


def test_odd_intervals_solve_the_full_width():
    # W / dx = 19: no node on the centre line, so the grid cannot be mirrored
    sol, _ = solved(scene(W=19.0, H=5.0, spacing=1.0))
    assert not sol.grid.mirror and sol.grid.ncols == 20


def test_grid_sizes_follow_the_dmda_under_da_refine():
    # -da_refine changes the DMDA in setFromOptions; the Grid must describe the DMDA it holds
    # (version one cached the requested sizes: 8 x 10 while the DMDA was 17 x 19)
    from petsc4py import PETSc
    from ngfpetsc.grid import create_grid
    opts = PETSc.Options()
    opts.setValue("da_refine", 1)
    try:
        grid = create_grid(8.0, 10.0, 1.0, 1.0)
    finally:
        opts.delValue("da_refine")
    cols, rows = grid.da.getSizes()[:2]
    assert (cols, rows) == (17, 19)
    assert grid.nx == 16 and grid.nz == rows
    assert grid.ncols == cols
    assert grid.dofs == grid.da.createGlobalVec().getSize()
