"""pyamg as a PETSc preconditioner (``-pc_type python -pc_python_type ngfpetsc.amg.PyAMGPC``).

Used on the fluidity block of the field split, a screened-Poisson operator (non-local diffusion
A^2 lap plus the relaxation rate c(mu) on the diagonal, with the ln g unknown and the pole-free
row weights as diagonal scalings on either side). One application = one multigrid cycle.

Options (under the PC's prefix, e.g. ``-fieldsplit_g_``):

* ``-pc_pyamg_method <sa|rs>``: smoothed aggregation (default) or classical Ruge-Stuben;
* ``-pc_pyamg_cycle <V|W|F>``: cycle type (default V);
* ``-pc_pyamg_strength <0.0>``: symmetric strength threshold (SA) / theta (RS, default 0.25);
* ``-pc_pyamg_max_coarse <500>``: size of the coarsest grid (solved directly).

In parallel each rank runs pyamg on its diagonal block: block Jacobi with pyamg inside.

Example
-------
>>> import numpy as np, scipy.sparse as sp
>>> A = sp.diags([-1, 2.5, -1], [-1, 0, 1], shape=(50, 50), format="csr")
>>> ml = build_hierarchy(A, method="sa", strength=0.0, max_coarse=10)
>>> x = ml.aspreconditioner(cycle="V") @ np.ones(50)
>>> bool(np.linalg.norm(A @ x - 1) < 1.0)
True
"""
from __future__ import annotations

import scipy.sparse as sp


def build_hierarchy(A: sp.csr_matrix, method: str = "sa", strength: float = 0.0,
                    max_coarse: int = 500):
    """A pyamg multilevel solver for A (treated as nonsymmetric: the block is not symmetric)."""
    import pyamg
    if method == "rs":
        return pyamg.ruge_stuben_solver(A, strength=("classical", {"theta": strength or 0.25}),
                                        max_coarse=max_coarse)
    if method != "sa":
        raise ValueError(f"-pc_pyamg_method: unknown method {method!r} (sa or rs)")
    return pyamg.smoothed_aggregation_solver(
        A, symmetry="nonsymmetric", strength=("symmetric", {"theta": strength}),
        max_coarse=max_coarse)


class PyAMGPC:
    """petsc4py Python-PC context running one pyamg cycle per application."""

    def setFromOptions(self, pc):
        from petsc4py import PETSc
        opts = PETSc.Options(pc.getOptionsPrefix())
        self.method = opts.getString("pc_pyamg_method", "sa")
        self.cycle = opts.getString("pc_pyamg_cycle", "V")
        self.strength = opts.getReal("pc_pyamg_strength", 0.0)
        self.max_coarse = opts.getInt("pc_pyamg_max_coarse", 500)

    def setUp(self, pc):
        if not hasattr(self, "method"):
            self.setFromOptions(pc)
        _, P = pc.getOperators()
        local = P.getDiagonalBlock() if P.getComm().getSize() > 1 else P
        ai, aj, av = local.getValuesCSR()
        n = local.getLocalSize()[0]
        A = sp.csr_matrix((av, aj, ai), shape=(n, n))
        self.ml = build_hierarchy(A, self.method, self.strength, self.max_coarse)
        self.M = self.ml.aspreconditioner(cycle=self.cycle)

    def apply(self, pc, x, y):
        y.getArray()[:] = self.M @ x.getArray(readonly=True)

    def view(self, pc, viewer):
        viewer.printfASCII(f"  pyamg {self.method} ({self.cycle}-cycle), "
                           f"{len(self.ml.levels)} levels\n")
