"""Side-wall laws for the velocity at x = 0 and x = W.

* ``friction``: Coulomb friction with constant mu_w, an exact complementarity solved by SNESVI.
  With the wall traction tau_w on the grains (opposing the motion)::

      v_wall >= 0,     mu_w P - tau_w >= 0,     v_wall (mu_w P - tau_w) = 0

  The wall row is the half-cell balance plus the full sliding traction, ``R_v += mu_w P dz``.
  In the VI convention (bound v >= 0, residual = gradient of dissipation) a slipping node has
  R_v = 0 and a sticking node (v = 0) R_v >= 0, and then tau_w = mu_w P - R_v / dz <= mu_w P.
* ``frictionless``: tau_w = 0 (nothing to add: the half cell has no flux through the wall).
* ``no_slip``: v_wall = 0, imposed by replacing the wall rows with ``scale * v``.
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from .assembly import Patch, JacobianCOO
from .grid import V


def wall_nodes(p: Patch) -> np.ndarray:
    """Owned nodes on either side wall."""
    i = p.i[p.own]
    return p.own[(i == 0) | (i == p.grid.nx)]


def coulomb_traction(p: Patch, mu_w: float, coo: JacobianCOO | None = None):
    """Sliding traction ``mu_w P dz`` on each wall node (constant: no Jacobian entry)."""
    nodes = wall_nodes(p)
    p.add_nodal(V, nodes, mu_w * p.P_node[nodes] * p.grid.dz)


def no_slip(p: Patch, coo: JacobianCOO | None = None):
    """Replace the wall velocity rows by ``(P dz/dx) v = 0`` (scaled like their neighbours)."""
    nodes = wall_nodes(p)
    rows = 2 * nodes + V
    scale = np.maximum(p.P_node[nodes], p.phi * np.cos(p.theta) * p.grid.dz) * p.grid.dz / p.grid.dx
    p.R[rows] = scale * p.v[nodes]
    p.R_abs[rows] = np.abs(p.R[rows])
    if coo is not None:
        coo.drop_rows(rows)
        coo.add(rows, rows, scale)


def semismooth_complementarity(p: Patch, coo: JacobianCOO | None = None):
    """Write the friction complementarity into the wall rows: ``min(c v, R) = 0``.

    Replaces each wall v row R (the full half-cell balance with the sliding traction) by
    ``min(c v, R)`` with the constant scale c = P dz / dx (units of R per unit v). Its zeros are
    exactly v >= 0, R >= 0, v R = 0; Newton uses the generalised derivative of min (the row of
    the smaller argument). The system keeps its size and structure (plain ``newtonls``).
    """
    nodes = wall_nodes(p)
    rows = 2 * nodes + V
    c = np.maximum(p.P_node[nodes], p.phi * np.cos(p.theta) * p.grid.dz) * p.grid.dz / p.grid.dx
    cv = c * p.v[nodes]
    stick = cv < p.R[rows]
    p.R[rows] = np.where(stick, cv, p.R[rows])
    if coo is not None:
        coo.drop_rows(rows[stick])
        coo.add(rows[stick], rows[stick], c[stick])


def lower_bounds(da: PETSc.DMDA) -> tuple[PETSc.Vec, PETSc.Vec]:
    """SNESVI bounds: v >= 0 on wall nodes, everything else free (exact +-PETSc.INFINITY)."""
    lo = da.createGlobalVec()
    hi = da.createGlobalVec()
    lo.set(PETSc.NINFINITY)
    hi.set(PETSc.INFINITY)
    (xs, ys), (xm, ym) = da.getCorners()
    a = lo.getArray().reshape(ym, xm, 2)
    mx = da.getSizes()[0]
    i = xs + np.arange(xm)
    a[:, (i == 0) | (i == mx - 1), V] = 0.0
    return lo, hi
