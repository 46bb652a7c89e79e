"""Measured quantities as linear functionals of the nodal velocity, with their state derivative.

Every observable of ``ngfpetsc.fit_data`` is a fixed linear combination of the nodal
velocities, the same discrete definitions as ``ngfpetsc.quantities``:

* ``Q_star = (1/W) sum_ij w_i dz v_ij`` (trapezoid weights w_i in x, midpoint in z);
* ``v_surf(x0)``: the surface row ``1.5 v_0j - 0.5 v_1j`` interpolated linearly in x;
* ``v_wall(z0)``: the column at x = 1 d (``quantities.interp_x``) interpolated linearly in z
  between the node rows z_j = (j + 1/2) dz, from the surface value above the first row and to
  v = 0 at the floor below the last.

so ``pred = M v`` with a sparse matrix M over the full-width nodes. On a mirrored grid (half
width solved) a node column right of the centre is its mirror image on the left, and M is
folded onto the stored columns. The derivative with respect to the stored unknowns (ell, ln g)
follows from v = ell h(g) (``grid.dv_dstate``). Evaluation is distributed: each rank applies
the columns of M of its own nodes and the sums are reduced.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc

from . import parallel
from .fit_data import Observation
from .grid import G, V, Grid, dv_dstate, fields_from_state


def _x_weights(x: np.ndarray, x0: float) -> list[tuple[int, float]]:
    """Columns and weights of linear interpolation to x0 (``quantities.interp_x``)."""
    i = int(np.clip(np.searchsorted(x, x0) - 1, 0, x.size - 2))
    t = (x0 - x[i]) / (x[i + 1] - x[i])
    return [(i, 1.0 - t), (i + 1, t)]


def _z_weights(z: np.ndarray, H: float, z0: float) -> list[tuple[int, float]]:
    """Rows and weights of v(z0): linear between node rows, from the surface extrapolation
    ``1.5 v_0 - 0.5 v_1`` at z = 0 above the first row, to 0 at the floor below the last."""
    if z0 <= z[0]:
        t = z0 / z[0]                       # between the surface (z = 0) and row 0
        return [(0, (1 - t) * 1.5 + t), (1, -(1 - t) * 0.5)]
    if z0 >= z[-1]:
        t = (z0 - z[-1]) / (H - z[-1])      # between the last row and v = 0 at the floor
        return [(z.size - 1, 1.0 - t)]
    j = int(np.searchsorted(z, z0) - 1)
    t = (z0 - z[j]) / (z[j + 1] - z[j])
    return [(j, 1.0 - t), (j + 1, t)]


def full_width_matrix(grid: Grid, observations: list[Observation]) -> sp.csr_matrix:
    """M with pred = M v_full, v_full the (nz, nx + 1) nodal velocities raveled by rows."""
    x, z, nx1 = grid.x, grid.z, grid.nx + 1
    rows, cols, vals = [], [], []
    for k, o in enumerate(observations):
        if o.kind == "Q_star":
            wx = np.full(nx1, grid.dx)
            wx[[0, -1]] *= 0.5
            w = np.outer(np.full(grid.nz, grid.dz), wx) / grid.W
            rows.append(np.full(w.size, k))
            cols.append(np.arange(w.size))
            vals.append(w.ravel())
            continue
        if o.kind == "v_surf":
            pairs = [(j, i, cz * cx) for i, cx in _x_weights(x, o.position)
                     for j, cz in ((0, 1.5), (1, -0.5))]
        else:   # v_wall: the column at x = 1 d
            pairs = [(j, i, cz * cx) for i, cx in _x_weights(x, 1.0)
                     for j, cz in _z_weights(z, grid.H, o.position)]
        rows.append(np.full(len(pairs), k))
        cols.append(np.array([j * nx1 + i for j, i, _ in pairs]))
        vals.append(np.array([w for _, _, w in pairs]))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(len(observations), grid.nz * nx1))


def stored_matrix(grid: Grid, M: sp.csr_matrix) -> sp.csr_matrix:
    """M folded onto the stored node columns (the mirror images onto the left half)."""
    nx1, nc = grid.nx + 1, grid.ncols
    i = np.arange(nx1)
    stored = np.minimum(i, grid.nx - i) if grid.mirror else i
    j = np.arange(grid.nz)
    target = (j[:, None] * nc + stored[None, :]).ravel()
    fold = sp.csr_matrix((np.ones(target.size), (np.arange(target.size), target)),
                         shape=(grid.nz * nx1, grid.nz * nc))
    return (M @ fold).tocsr()


class Observables:
    """The observations at one angle as functionals of a state on ``grid`` (collective)."""

    def __init__(self, grid: Grid, observations: list[Observation]):
        self.grid, self.observations = grid, observations
        M = stored_matrix(grid, full_width_matrix(grid, observations))
        (xs, ys), (xm, ym) = grid.da.getCorners()
        owned = ((np.arange(ys, ys + ym)[:, None] * grid.ncols)
                 + np.arange(xs, xs + xm)[None, :]).ravel()   # natural index, DMDA order
        self.M_owned = M[:, owned].tocsr()      # columns of this rank's nodes, in X's order
        self.comm = grid.da.getComm().tompi4py()

    def _fields(self, X: PETSc.Vec):
        u = X.getArray(readonly=True).reshape(-1, 2)
        return u[:, V], u[:, G]

    def predict(self, X: PETSc.Vec) -> np.ndarray:
        """The model's value of every observation (every rank)."""
        ell, lng = self._fields(X)
        v, _ = fields_from_state(ell, lng)
        return parallel.total(self.comm, self.M_owned @ v)

    def directional(self, X: PETSc.Vec, dX: PETSc.Vec) -> np.ndarray:
        """d pred / dX applied to the state direction dX (every rank)."""
        ell, lng = self._fields(X)
        a, b = dv_dstate(ell, np.exp(lng))
        d = dX.getArray(readonly=True).reshape(-1, 2)
        return parallel.total(self.comm, self.M_owned @ (a * d[:, V] + b * d[:, G]))

    def state_gradient(self, X: PETSc.Vec, weights: np.ndarray) -> PETSc.Vec:
        """The vector sum_k weights_k d pred_k / dX (a global Vec on X's layout)."""
        ell, lng = self._fields(X)
        a, b = dv_dstate(ell, np.exp(lng))
        c = self.M_owned.T @ np.asarray(weights, dtype=float)
        out = X.duplicate()
        arr = out.getArray().reshape(-1, 2)
        arr[:, V], arr[:, G] = c * a, c * b
        return out

