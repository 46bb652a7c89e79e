"""Vectorised finite-volume assembly on one rank's ghosted DMDA patch.

A :class:`Patch` holds the state (v, g) on the ghosted local patch, flattened in DMDA order
(node n = lj * gnx + li, unknown 2 n + field). Physics terms (``momentum``, ``fluidity``,
``wall_friction``, ``mms``) add to

* ``R`` - residual rows (2 per node, integrated over the control volume),
* ``R_abs`` - the sum of |individual contributions| per row: the size against which the row is
  judged converged (``HeapFlowProblem.pointwise_error``),
* a :class:`JacobianCOO` - (row, col, value) triplets in local numbering,

using two building blocks: two-point face fluxes (:meth:`Patch.faces`) and nodal terms on owned
nodes with a gradient stencil (:meth:`Patch.gradient`). No Python loop runs over grid points.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from petsc4py import PETSc

from .grid import G, V, Grid, fields_from_state, dv_dstate


@dataclass
class Faces:
    """Faces between node a and node b (flat local node indices), with geometry.

    ``ratio`` = face length / node distance; ``P`` = pressure on the face.
    """

    a: np.ndarray
    b: np.ndarray
    ratio: np.ndarray
    P: np.ndarray


@dataclass
class Gradient:
    """Nodal gradient of v on owned nodes: ``vx = sum_k wx[k] v[nbx[k]]`` (same for z)."""

    vx: np.ndarray
    vz: np.ndarray
    nbx: np.ndarray  # (3, n_owned) neighbour node indices
    wx: np.ndarray   # (3, n_owned) weights
    nbz: np.ndarray
    wz: np.ndarray

    @cached_property
    def s(self) -> np.ndarray:
        """|grad v| (the equivalent shear rate gdot)."""
        return np.hypot(self.vx, self.vz)


class JacobianCOO:
    """Collects Jacobian triplets in local (ghosted) numbering; keeps rows of owned nodes."""

    def __init__(self, owned_node: np.ndarray):
        self._owned = owned_node
        self.rows, self.cols, self.vals = [], [], []

    def add(self, rows, cols, vals):
        rows, cols, vals = np.broadcast_arrays(rows, cols, vals)
        keep = self._owned[rows.ravel() // 2]
        # local indices fit 32 bits; the triplets are the assembly's largest arrays
        self.rows.append(rows.ravel()[keep].astype(np.int32))
        self.cols.append(cols.ravel()[keep].astype(np.int32))
        self.vals.append(vals.ravel()[keep])

    def drop_rows(self, rows, drop=None):
        """Zero every entry collected so far in ``rows`` (where ``drop``, default all of them),
        for rows replaced by a constraint. The entries stay, as zeros, so that the triplets of
        every assembly are the same list (:class:`CSRPattern`)."""
        keep = np.ones(2 * self._owned.size)
        keep[rows] = 0.0 if drop is None else np.where(drop, 0.0, 1.0)
        for k in range(len(self.rows)):
            self.vals[k] = self.vals[k] * keep[self.rows[k]]

    def scale_rows(self, rows, factor, n_rows: int):
        """Multiply every entry collected so far in ``rows`` by ``factor`` (same order)."""
        f = np.ones(n_rows)
        f[rows] = factor
        for k, r in enumerate(self.rows):
            self.vals[k] = self.vals[k] * f[r]

    def chain_state(self, ell: np.ndarray, g: np.ndarray):
        """Terms give d/dv and d/dg; the unknowns are ell = v / g and ln g (chain rule).

        With v = ell h(g) and g = exp(ln g) (``grid.fields_from_state``)::

            dR/d ell = h(g) dR/dv,     dR/d ln g = ell g h'(g) dR/dv + g dR/dg

        so each v column also feeds the ln g column of the same node.
        """
        extra_r, extra_c, extra_v = [], [], []
        dv_dell, dv_du = dv_dstate(ell, g)
        for k, cols in enumerate(self.cols):
            node = cols // 2
            is_v = (cols % 2) == V
            vals = self.vals[k]
            extra_r.append(self.rows[k][is_v])
            extra_c.append(cols[is_v] + 1)
            extra_v.append(vals[is_v] * dv_du[node[is_v]])
            self.vals[k] = vals * np.where(is_v, dv_dell[node], g[node])
        self.rows += extra_r
        self.cols += extra_c
        self.vals += extra_v

    def triplets(self):
        if not self.rows:
            empty = np.zeros(0, dtype=np.int32)
            return empty, empty, np.zeros(0)
        return tuple(np.concatenate(a) for a in (self.rows, self.cols, self.vals))


class CSRPattern:
    """The CSR structure of one list of (row, col) triplets, kept to refill values.

    Every assembly on a given problem collects the same triplets in the same order (terms
    zero what they replace instead of removing it), so sorting them into CSR order, the
    costly part, is done once: later assemblies only sum the values into place
    (``np.bincount``) instead of building and sorting a scipy matrix each time.
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, n_local: int):
        key = rows.astype(np.int64) * n_local + cols
        uniq, position = np.unique(key, return_inverse=True)
        self.position = position.astype(np.int32)
        del key, position
        self.rows, self.cols, self.nnz = rows, cols, uniq.size
        counts = np.bincount(uniq // n_local, minlength=n_local)
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        self.indices = (uniq % n_local).astype(PETSc.IntType)

    def matches(self, rows: np.ndarray, cols: np.ndarray) -> bool:
        return rows.size == self.rows.size and np.array_equal(rows, self.rows) \
            and np.array_equal(cols, self.cols)

    def values(self, vals: np.ndarray) -> np.ndarray:
        """CSR values: the triplets' values summed into their positions."""
        return np.bincount(self.position, vals, minlength=self.nnz)


class Patch:
    """State and geometry of one rank's ghosted patch for one residual/Jacobian evaluation."""

    def __init__(self, grid: Grid, local_array: np.ndarray, phi: float, theta: float):
        da = grid.da
        (self.gxs, self.gys), (self.gnx, self.gny) = da.getGhostCorners()
        (self.xs, self.ys), (self.xm, self.ym) = da.getCorners()
        self.grid = grid
        self.phi, self.theta = phi, theta
        u = local_array.reshape(self.gny * self.gnx, 2)
        self.ell = u[:, V]                       # the state holds ell = v / g and ln g
        self.v, self.g = fields_from_state(u[:, V], u[:, G])
        self.n_nodes = self.gny * self.gnx
        gi = self.gxs + np.arange(self.gnx)
        gj = self.gys + np.arange(self.gny)
        self.i = np.tile(gi, self.gny)           # global column index of each local node
        self.j = np.repeat(gj, self.gnx)         # global row (depth) index of each local node
        self.owned_node = ((self.i >= self.xs) & (self.i < self.xs + self.xm)
                           & (self.j >= self.ys) & (self.j < self.ys + self.ym))
        self.own = np.flatnonzero(self.owned_node)  # owned nodes, in DMDA order
        self.R = np.zeros(2 * self.n_nodes)
        self.R_abs = np.zeros(2 * self.n_nodes)
        self.lng_dot = None      # d(ln g)/dt at every local node, inside a TS step only
        self.shift = 0.0         # the TS's dU'/dU of that step

    # --- geometry -------------------------------------------------------------------------
    @property
    def P_node(self) -> np.ndarray:
        """Hydrostatic pressure P = phi cos(theta) z at every local node."""
        return self.phi * np.cos(self.theta) * self.grid.z[self.j]

    @property
    def inv_sqrt_P_cv(self) -> np.ndarray:
        """Control-volume average of P^(-1/2) at every local node (the cell [z - dz/2, z + dz/2]).

        ``(2 / (dz sqrt(phi cos theta))) (sqrt(z + dz/2) - sqrt(z - dz/2))``: exact for the
        singular weight of the dynamic form's b mu g^2 / sqrt(P). The midpoint value
        1 / sqrt(P(z)) would integrate z^(-1/2) over the top cell with a relative error of
        1 - 1/sqrt(2) at every spacing, an O(dz^(1/2)) error in g at the free surface.
        """
        gr = self.grid
        z = gr.z[self.j]
        top, bottom = np.sqrt(np.maximum(z - 0.5 * gr.dz, 0.0)), np.sqrt(z + 0.5 * gr.dz)
        return 2.0 * (bottom - top) / (gr.dz * np.sqrt(self.phi * np.cos(self.theta)))

    def area(self, nodes) -> np.ndarray:
        """Control-volume area of the given nodes."""
        return self.grid.cv_width(self.i[nodes]) * self.grid.dz

    @cached_property
    def faces(self) -> Faces:
        """Every interior face whose two nodes are both on this patch (x faces, then z faces)."""
        gr, nx = self.grid, self.gnx
        n = np.arange(self.n_nodes)
        ax = n[(n % nx) < nx - 1]
        az = n[n < self.n_nodes - nx]
        pc = self.phi * np.cos(self.theta)
        ratio_x = np.full(ax.size, gr.dz / gr.dx)
        ratio_z = gr.cv_width(self.i[az]) / gr.dz
        P_x = pc * gr.z[self.j[ax]]
        P_z = pc * (self.j[az] + 1) * gr.dz        # face between rows j and j + 1
        return Faces(a=np.concatenate([ax, az]), b=np.concatenate([ax + 1, az + nx]),
                     ratio=np.concatenate([ratio_x, ratio_z]), P=np.concatenate([P_x, P_z]))

    @cached_property
    def gradient(self) -> Gradient:
        """Second-order nodal grad v on owned nodes.

        Central differences inside (v_x = 0 on the symmetry line of a mirrored grid); one-sided
        3-point differences on the walls (x) and in the top row (z, nodes at dz/2, 3dz/2,
        5dz/2); in the bottom row the floor value v(H) = 0 at distance dz/2 closes the 3-point
        formula (weights -1/3, -1, 4/3 over dz).
        """
        gr, own = self.grid, self.own
        i, j = self.i[own], self.j[own]
        dx, dz = gr.dx, gr.dz
        one = np.ones(own.size)
        # x direction: offsets (in nodes) and weights
        ox = np.stack([-one, 0 * one, one])
        wx = np.stack([-one, 0 * one, one]) / (2 * dx)
        left, right = i == 0, i == gr.nx
        ox[:, left] = np.array([[0.0], [1.0], [2.0]])
        wx[:, left] = np.array([[-3.0], [4.0], [-1.0]]) / (2 * dx)
        ox[:, right] = np.array([[0.0], [-1.0], [-2.0]])
        wx[:, right] = np.array([[3.0], [-4.0], [1.0]]) / (2 * dx)
        centre = gr.is_centre(i)           # symmetry line: v_x = 0 (v_{i+1} = v_{i-1})
        ox[:, centre] = 0.0
        wx[:, centre] = 0.0
        oz = np.stack([-one, 0 * one, one])
        wz = np.stack([-one, 0 * one, one]) / (2 * dz)
        top, bottom = j == 0, j == gr.nz - 1
        oz[:, top] = np.array([[0.0], [1.0], [2.0]])
        wz[:, top] = np.array([[-3.0], [4.0], [-1.0]]) / (2 * dz)
        oz[:, bottom] = np.array([[-1.0], [0.0], [0.0]])
        wz[:, bottom] = np.array([[-1.0 / 3.0], [-1.0], [0.0]]) / dz
        nbx = own[None, :] + ox.astype(int)
        nbz = own[None, :] + oz.astype(int) * self.gnx
        vx = np.sum(wx * self.v[nbx], axis=0)
        vz = np.sum(wz * self.v[nbz], axis=0)
        return Gradient(vx=vx, vz=vz, nbx=nbx, wx=wx, nbz=nbz, wz=wz)

    @cached_property
    def mu(self) -> np.ndarray:
        """Stress ratio mu = |grad v| / g on owned nodes."""
        return self.gradient.s / self.g[self.own]

    # --- accumulation helpers --------------------------------------------------------------
    def add_flux(self, field: int, faces: Faces, D: np.ndarray):
        """Face quantity D leaves node a and enters node b: R_a += D, R_b -= D."""
        n2 = 2 * self.n_nodes
        ra, rb = 2 * faces.a + field, 2 * faces.b + field
        self.R += np.bincount(ra, D, n2) - np.bincount(rb, D, n2)
        aD = np.abs(D)
        self.R_abs += np.bincount(ra, aD, n2) + np.bincount(rb, aD, n2)

    def add_nodal(self, field: int, nodes: np.ndarray, value: np.ndarray, size=None):
        """R[node] += value; ``size`` (default |value|) is what the row's scale grows by:
        pass the sum of |parts| when ``value`` combines parts that cancel."""
        rows = 2 * nodes + field          # nodes are distinct within one call
        self.R[rows] += value
        self.R_abs[rows] += np.abs(value) if size is None else size

    def owned_rows(self, arr: np.ndarray) -> np.ndarray:
        """Owned part of a per-row array, shaped (ym, xm, 2) like the global vector."""
        return arr.reshape(self.n_nodes, 2)[self.own].reshape(self.ym, self.xm, 2)

    def new_jacobian(self) -> JacobianCOO:
        return JacobianCOO(self.owned_node)


def insert_jacobian(J: PETSc.Mat, coo: JacobianCOO, n_local: int,
                    pattern: CSRPattern | None = None) -> CSRPattern:
    """Insert the collected triplets (duplicates summed) into J and assemble it.

    ``pattern``: the :class:`CSRPattern` of an earlier assembly, reused when the triplets are
    the same list. Returns the pattern used."""
    rows, cols, vals = coo.triplets()
    if pattern is None or not pattern.matches(rows, cols):
        pattern = CSRPattern(rows, cols, n_local)
    J.zeroEntries()
    J.setValuesLocalCSR(pattern.indptr, pattern.indices, pattern.values(vals),
                        addv=PETSc.InsertMode.ADD_VALUES)
    J.assemble()
    return pattern
