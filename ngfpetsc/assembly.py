"""Vectorised finite-volume assembly on one rank's ghosted DMDA patch.

A :class:`Patch` holds the state (v, g) on the ghosted local patch (its grid part, the same at
every evaluation, is a :class:`PatchGeometry`), flattened in DMDA order
(node n = lj * gnx + li, unknown 2 n + field). Physics terms (``momentum``, ``fluidity``,
``wall_friction``, ``mms``) add to

* ``R`` - residual rows (2 per node, integrated over the control volume),
* ``R_abs`` - the sum of |individual contributions| per row: the size against which the row is
  judged converged (``HeapFlowProblem.pointwise_error``),
* a :class:`JacobianCOO` - (row, col, value) triplets in local numbering,

using two building blocks: two-point face fluxes (:attr:`PatchGeometry.faces`) and nodal terms
on owned nodes with a gradient stencil (:attr:`Patch.gradient`). No Python loop runs over grid
points.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from petsc4py import PETSc

from .grid import G, V, Grid, fields_from_state, dv_dstate
from .rheology import pressure, pressure_gradient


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
class RatioTerms:
    """One component of the nodal stress ratio on owned nodes, two terms k per node::

        mu_c = sum_k w_k (m_k v[b_k] - v[a_k]) / gbar_k,    gbar_k = (g[c0_k] + g[c1_k]) / 2

    Each array is (2, n_owned); m is 1, or 0 for the floor's v(H) = 0."""

    a: np.ndarray
    b: np.ndarray
    w: np.ndarray
    m: np.ndarray
    c0: np.ndarray
    c1: np.ndarray

    def gbar(self, g: np.ndarray) -> np.ndarray:
        return 0.5 * (g[self.c0] + g[self.c1])

    def dv(self, v: np.ndarray) -> np.ndarray:
        return self.m * v[self.b] - v[self.a]

    def value(self, v: np.ndarray, g: np.ndarray) -> np.ndarray:
        return np.sum(self.w * (self.dv(v) / self.gbar(g)), axis=0)


@dataclass
class StressRatio:
    """mu = |(mu_x, mu_z)| on owned nodes from the face stresses of the momentum flux
    (:attr:`PatchGeometry.stress_ratio_stencil`), with mu_x at the wall nodes where the wall
    law fixes it (:attr:`Patch.stress_ratio`)."""

    mux: np.ndarray
    muz: np.ndarray
    x: RatioTerms
    z: RatioTerms
    wall: np.ndarray | None = None
    """Positions (in the owned nodes) of the wall nodes, or None without a wall ratio."""
    wall_stencil_weight: np.ndarray | None = None
    """At those positions: the weight 1 - s of the stencil's mu_x (s the wall law's)."""
    wall_dmux: tuple[np.ndarray, np.ndarray] | None = None
    """At those positions: d mu_x / d v and d mu_x / d g of the node itself beyond the
    stencil's weighted derivative (``wall_friction.WallRatio``)."""

    @cached_property
    def mu(self) -> np.ndarray:
        return np.hypot(self.mux, self.muz)


@dataclass
class WallHalfCell:
    """mu and g at the centroid x = dx/4 of each wall node's half cell (inward from the wall),
    where the half cell's relaxation and source are evaluated (:attr:`Patch.wall_half_cell`).

    x component: the mean of the wall node's mu_x (the wall law's where it fixes it) and the
    ratio of the half cell's inner x face, ``s (v_nb - v_0) / (dx gbar)`` (s = +1 on x = 0,
    -1 on x = W, the sign of mu_x there; nb the next node inward; ``mux_face`` holds
    ``(v_nb - v_0) / (dx gbar)``). z component: the wall node's mu_z plus
    ``(dx/4) d mu_z / dx``, with ``d mu_z / dx = s mu_x d ln g / dz`` at the wall: grad v is
    curl-free (d v_z / dx = d v_x / dz), dg/dx = 0 on the wall, and d mu_x / dz (0 where the
    wall slides with a constant mu_w) is left out, which keeps the row inside the star
    stencil. g: ``(3 g_0 +
    g_nb) / 4``. Arrays are per wall node (``PatchGeometry.wall_positions``)."""

    at: np.ndarray       # positions of the wall nodes in the owned nodes
    nb: np.ndarray       # local indices of their inward neighbours
    up: np.ndarray       # local indices of the z neighbours of ln g's difference (the node
    down: np.ndarray     # itself at the top and bottom rows, where dg/dz = 0 on the face)
    mux_face: np.ndarray
    gbar: np.ndarray
    dlng_dz: np.ndarray
    mux: np.ndarray
    muz: np.ndarray
    g: np.ndarray

    @cached_property
    def mu(self) -> np.ndarray:
        return np.hypot(self.mux, self.muz)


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
    """Collects Jacobian triplets (row, col, value) in local (ghosted) numbering.

    Terms add entries in the physical columns (d/dv, d/dg); :meth:`CSRPattern.values` applies
    the chain rule to the stored unknowns. Rows of ghost nodes are collected too and dropped
    there (so a term need not filter them).

    Without ``structure`` (a problem's first assembly) every list's rows, columns and values are
    kept, for :class:`CSRPattern` to find their structure. With the ``structure`` of an earlier
    assembly the values are summed into their CSR entries as they come (:attr:`physical`,
    ``np.add.at`` at the structure's positions) and only a fingerprint of each list's rows and
    columns is kept (:func:`fingerprint`): a refill holds one value per CSR entry instead of
    every triplet's value and the temporaries of summing them (about three values per entry:
    at W = 142, 0.125 d on two ranks that transient made the run's peak memory, 1643 MB per
    rank; 1457 MB now, with the multigrid's copy sharing the structure, docs/numerics.md). Row
    operations scale the sums so far. Collecting-then-adopting and refilling sum in the same
    order, so they give the same matrix to the last bit. :attr:`fits` says whether every list
    was the structure's. A term must not change an array after adding it (collecting keeps it).
    """

    def __init__(self, owned_node: np.ndarray, structure: "CSRPattern | None" = None):
        self.owned_node = owned_node
        self.structure = structure
        self.fingerprints = []
        self.row_ops = []      # collecting: (number of entries collected before, factor per row)
        self.count = 0         # entries collected
        self._matched = structure is not None
        if structure is None:
            self.rows, self.cols, self.vals = [], [], []
        else:
            self._start_sums()

    def _start_sums(self):
        self.physical = np.zeros(self.structure.nnz + 1)    # the last entry: ghost rows' sink

    def _accumulate(self, vals: np.ndarray) -> None:
        # in order, without an intp copy of the positions or a result per call (np.bincount)
        np.add.at(self.physical, self.structure.position[self.count:self.count + vals.size],
                  vals)
        self.count += vals.size

    def _scale_summed(self, factor: np.ndarray) -> None:
        self.physical[:-1] *= factor[self.structure.entry_row]

    def add(self, rows, cols, vals):
        rows, cols, vals = np.broadcast_arrays(rows, cols, vals)
        # local indices fit 32 bits; the triplets are the assembly's largest arrays
        rows = rows.ravel().astype(np.int32)
        cols = cols.ravel().astype(np.int32)
        k = len(self.fingerprints)
        if self.structure is None:
            self.count += rows.size
            self.fingerprints.append(fingerprint(rows, cols))
            self.rows.append(rows)
            self.cols.append(cols)
            self.vals.append(vals.ravel())
        elif self._matched:             # after a misfit the assembly is rebuilt: no more checks
            self.fingerprints.append(fingerprint(rows, cols))
            known = self.structure.fingerprints
            self._matched = k < len(known) and known[k] == self.fingerprints[k]
            if self._matched:
                self._accumulate(vals.ravel())

    @property
    def fits(self) -> bool:
        """Whether the lists collected so far are exactly those of ``structure`` (the
        fingerprints hold the sizes)."""
        return self._matched and len(self.fingerprints) == len(self.structure.fingerprints)

    def drop_rows(self, rows, drop=None):
        """Zero every entry collected so far in ``rows`` (where ``drop``, default all of them),
        for rows replaced by a constraint. The entries stay, as zeros, so that the triplets of
        every assembly are the same list (:class:`CSRPattern`)."""
        self.scale_rows(rows, 0.0 if drop is None else np.where(drop, 0.0, 1.0))

    def scale_rows(self, rows, factor):
        """Multiply every entry collected so far in ``rows`` by ``factor`` (same order)."""
        f = np.ones(2 * self.owned_node.size)
        f[rows] = factor
        if self.structure is None:
            self.row_ops.append((self.count, f))
        elif self._matched:
            self._scale_summed(f)

    def summed(self) -> np.ndarray:
        """The triplets summed into the structure's CSR entries, row operations applied
        (refill or adopted): a view of :attr:`physical`, which the caller may change."""
        if self.structure is None or not self._matched:
            raise ValueError("the triplets do not refill a structure (JacobianCOO.adopt)")
        if self.physical is None:
            raise ValueError("these triplets' values were taken already (CSRPattern.values)")
        return self.physical[:-1]

    def adopt(self, structure: "CSRPattern") -> None:
        """Turn the collected lists into a refill of ``structure``, which was built from them:
        the indices are dropped and the values summed into its entries, replaying the row
        operations where they were made."""
        if structure.fingerprints != self.fingerprints:
            raise ValueError("the structure was not built from these triplets")
        vals, ops = self.vals, self.row_ops
        self.rows = self.cols = self.vals = None
        self.row_ops = []
        self.structure, self._matched = structure, True
        self.count = 0
        self._start_sums()
        k = 0
        for v in vals:
            while k < len(ops) and ops[k][0] == self.count:
                self._scale_summed(ops[k][1])
                k += 1
            self._accumulate(v)
        for _, f in ops[k:]:
            self._scale_summed(f)


def fingerprint(rows: np.ndarray, cols: np.ndarray) -> tuple[int, int]:
    """(size, CRC-32 of the rows' and columns' bytes) of one list (contiguous int32 arrays):
    what a refilled assembly checks instead of keeping the indices. A term whose structure
    changed with the state would change it (a changed list of the same size has a 2^-32
    chance of the same CRC)."""
    return rows.size, zlib.crc32(cols, zlib.crc32(rows))


class CSRPattern:
    """The CSR structure of one list of triplets, kept to refill values.

    Every assembly on a given problem collects the same triplets in the same order (terms
    zero what they replace instead of removing it), so sorting them into CSR order, the
    costly part, is done once: later assemblies only sum the values into place (``JacobianCOO``:
    ``np.add.at`` at :attr:`position`, the CSR entry of each triplet). The structure also holds the
    (row, ln g column) entry next to every v column entry, where the chain rule of :meth:`values`
    puts its second part. It keeps the fingerprints of the lists it was built from
    (:func:`fingerprint`), not their indices.
    """

    REACH = 2
    """Stencil reach in nodes (the one-sided gradient's second neighbour): a row's columns
    lie in the (2 REACH + 1)^2 box of nodes around it, both fields."""

    def __init__(self, coo: JacobianCOO, geometry: "PatchGeometry"):
        assert (V, G) == (0, 1)             # the ln g column of a node is its v column + 1
        assert coo.structure is None, "a structure is built from a collecting JacobianCOO"
        self.fingerprints = list(coo.fingerprints)
        self.triplets = coo.count
        n_local = 2 * geometry.n_nodes
        owned = coo.owned_node
        # Each entry as (row, slot of its column in the row's stencil box): in a row, the
        # slots sort like the columns, and the distinct entries are the set slots of a
        # boolean table, found without sorting the triplets (np.unique of row * n + col took
        # 1.9 s of each new problem's first assembly on W = 142, H = 140, 0.25 d). Keys are
        # made list by list (no array of every triplet's key). A patch too narrow for the
        # box, or an entry outside it, takes the sort.
        R, gnx = self.REACH, geometry.gnx
        width = 2 * R + 1
        slots = 2 * width * width
        wide = np.int64 if n_local * slots >= 2**31 else np.int32
        i, j = geometry.i.astype(np.int32), geometry.j.astype(np.int32)

        def box_keys(rows, cols):
            """(keys of the owned rows' entries, which entries are owned), or None if an
            entry lies outside the box. A key's parity is its column's field (slots even)."""
            keep = owned[rows >> 1]
            rk, ck = rows[keep], cols[keep]
            di = i[ck >> 1] - i[rk >> 1]
            dj = j[ck >> 1] - j[rk >> 1]
            if di.size and (np.abs(di).max() > R or np.abs(dj).max() > R):
                return None
            return rk.astype(wide) * slots + (2 * ((dj + R) * width + di + R) + (ck & 1)), keep

        keyed = None
        if gnx > 2 * R:
            keyed = []
            for rows, cols in zip(coo.rows, coo.cols):
                k = box_keys(rows, cols)
                if k is None:
                    keyed = None
                    break
                keyed.append(k)
        boxed = keyed is not None
        if boxed:
            table = np.zeros((n_local, slots), dtype=bool)
            flat_table = table.reshape(-1)
            for key, _ in keyed:
                flat_table[key] = True
                flat_table[key[(key & 1) == V] + 1] = True     # the chain rule's ln g entries
            uniq = np.flatnonzero(flat_table).astype(wide)
            counts = table.sum(axis=1)
            first = np.concatenate([[0], np.cumsum(counts)[:-1]])
            # an entry's number: its row's first plus the set slots before it in the row
            # (int8, a quarter of an int32 table: a row has at most 2 (2 REACH + 1)^2 slots)
            assert slots <= np.iinfo(np.int8).max
            before = np.cumsum(table, axis=1, dtype=np.int8).reshape(-1)
            del table, flat_table

            def number(k):
                return (first[k // slots] + before[k] - 1).astype(np.int32)
        else:
            slots = n_local
            keyed = []
            for rows, cols in zip(coo.rows, coo.cols):
                keep = owned[rows >> 1]
                keyed.append((rows[keep].astype(np.int64) * slots + cols[keep], keep))
            uniq = np.unique(np.concatenate([np.concatenate([k, k[(k & 1) == V] + 1])
                                             for k, _ in keyed] or [np.zeros(0, np.int64)]))
            number = lambda k: np.searchsorted(uniq, k).astype(np.int32)   # noqa: E731
        self.nnz = uniq.size
        self.position = np.full(self.triplets, self.nnz, dtype=np.int32)  # ghost rows: a sink
        start = 0
        for key, keep in keyed:
            end = start + keep.size
            self.position[start:end][keep] = number(key)
            start = end
        del keyed
        row, slot = np.divmod(uniq, slots)
        self.indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(row, minlength=n_local))]).astype(PETSc.IntType)
        self.entry_row = row.astype(np.int32)
        if boxed:
            box, field = np.divmod(slot, 2)
            del slot
            box_j, box_i = np.divmod(box, width)
            del box
            cols_u = 2 * ((row >> 1) + box_i - R + (box_j - R) * gnx) + field
            del box_i, box_j
        else:
            cols_u, field = slot, slot & 1
        del row
        self.indices = cols_u.astype(PETSc.IntType)
        del cols_u
        self._v_entry = np.flatnonzero(field == V).astype(np.int32)
        del field
        self._lng_entry = number(uniq[self._v_entry] + 1)
        self._v_node = self.indices[self._v_entry] // 2

    def values(self, coo: JacobianCOO, ell: np.ndarray, g: np.ndarray) -> np.ndarray:
        """CSR values in the columns of the stored unknowns (ell, ln g) at every local node,
        from the triplets ``coo`` summed into this structure (``JacobianCOO.summed``; the
        sums are turned into the result in place, so a refill gives its values once). Terms
        give d/dv and d/dg; with v = ell h(g) and g = exp(ln g) (``grid.fields_from_state``)::

            dR/d ell = h(g) dR/dv,     dR/d ln g = ell g h'(g) dR/dv + g dR/dg

        so each v column entry also feeds the ln g column of the same node.
        """
        if coo.structure is not self:
            raise ValueError("the triplets do not refill this structure (JacobianCOO.adopt)")
        physical = coo.summed()
        coo.physical = None
        dv_dell, dv_du = dv_dstate(ell, g)
        column_factor = np.empty(2 * ell.size)
        column_factor[V::2], column_factor[G::2] = dv_dell, g
        through_v = physical[self._v_entry] * dv_du[self._v_node]
        physical *= column_factor[self.indices]
        physical[self._lng_entry] += through_v
        return physical


class PatchGeometry:
    """What the grid fixes on one rank's ghosted patch, whatever the state: node indices, owned
    nodes, faces, gradient stencils and pressures. Built once per problem (``HeapFlowProblem``)
    and shared by the :class:`Patch` of every evaluation."""

    def __init__(self, grid: Grid, phi: float, theta: float, face_stress_ratio: bool = True,
                 wall_ratio=None, half_cell_centroid: bool = False):
        """``face_stress_ratio``: mu at a node from the mean of its faces' stress ratios
        (:attr:`stress_ratio_stencil`, the default); else |grad v| / g with the nodal
        gradient (:attr:`gradient_stencil`, scene key ``solver.stress_ratio``).

        ``wall_ratio``: with the face form, what the side walls' law fixes of mu_x at their
        nodes (``wall_friction.WallRatio``, its ``at(v, g, dx)``), or None (the stencil's
        one-sided difference everywhere). ``half_cell_centroid``: with a wall ratio, each wall
        node's half cell evaluates the law at its centroid (:attr:`Patch.wall_half_cell`)."""
        da = grid.da
        self.face_stress_ratio = face_stress_ratio
        self.wall_ratio = wall_ratio if face_stress_ratio else None
        self.half_cell_centroid = half_cell_centroid and self.wall_ratio is not None
        (self.gxs, self.gys), (self.gnx, self.gny) = da.getGhostCorners()
        (self.xs, self.ys), (self.xm, self.ym) = da.getCorners()
        self.grid = grid
        self.phi, self.theta = phi, theta
        self.n_nodes = self.gny * self.gnx
        gi = self.gxs + np.arange(self.gnx)
        gj = self.gys + np.arange(self.gny)
        self.i = np.tile(gi, self.gny)           # global column index of each local node
        self.j = np.repeat(gj, self.gnx)         # global row (depth) index of each local node
        self.owned_node = ((self.i >= self.xs) & (self.i < self.xs + self.xm)
                           & (self.j >= self.ys) & (self.j < self.ys + self.ym))
        self.own = np.flatnonzero(self.owned_node)  # owned nodes, in DMDA order

    # --- geometry -------------------------------------------------------------------------
    @cached_property
    def P_node(self) -> np.ndarray:
        """Hydrostatic pressure P = phi cos(theta) z at every local node."""
        return pressure(self.phi, self.theta, self.grid.z[self.j])

    @cached_property
    def P_cell_mean_root(self) -> np.ndarray:
        """The pressure whose root is the control-volume mean of sqrt(P) at every local node:
        ``phi cos(theta) ((2/3) ((z + dz/2)^(3/2) - (z - dz/2)^(3/2)) / dz)^2``.

        Exact for the sqrt(P) of the non-local law's source S(mu, P). The nodal sqrt(P(z)) is
        3 / (2 sqrt 2) = 1.06 times the top cell's mean at every spacing, which adds
        0.0218 h^(3/2) to Q* of the W = 19, 28 deg scene (runs/accuracy/order_study.py).
        """
        gr = self.grid
        z = gr.z[self.j]
        top, bottom = np.maximum(z - 0.5 * gr.dz, 0.0) ** 1.5, (z + 0.5 * gr.dz) ** 1.5
        return pressure_gradient(self.phi, self.theta) * ((2.0 / 3.0) * (bottom - top) / gr.dz) ** 2

    @cached_property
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
        return 2.0 * (bottom - top) / (gr.dz * np.sqrt(pressure_gradient(self.phi, self.theta)))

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
        pc = pressure_gradient(self.phi, self.theta)
        ratio_x = np.full(ax.size, gr.dz / gr.dx)
        ratio_z = gr.cv_width(self.i[az]) / gr.dz
        P_x = pc * gr.z[self.j[ax]]
        P_z = pc * (self.j[az] + 1) * gr.dz        # face between rows j and j + 1
        return Faces(a=np.concatenate([ax, az]), b=np.concatenate([ax + 1, az + nx]),
                     ratio=np.concatenate([ratio_x, ratio_z]), P=np.concatenate([P_x, P_z]))

    @cached_property
    def gradient_stencil(self):
        """Neighbours and weights (nbx, wx, nbz, wz) of the second-order nodal grad v on owned
        nodes (:attr:`Patch.gradient`).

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
        return nbx, wx, nbz, wz

    @cached_property
    def wall_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions in the owned nodes of the side-wall nodes, the sign of mu_x there: +1 on
        the wall x = 0, where v grows into the channel, -1 on x = W)."""
        i = self.i[self.own]
        at = np.flatnonzero(self.grid.is_wall(i))
        return at, np.where(i[at] == 0, 1.0, -1.0)

    @cached_property
    def stress_ratio_stencil(self) -> tuple[RatioTerms, RatioTerms]:
        """The terms of the nodal stress ratio's x and z components (:class:`RatioTerms`,
        :attr:`Patch.stress_ratio`).

        Inside, the terms are the two faces' ratios ``(v_b - v_a) / (h gbar)``, gbar the face
        fluidity of the momentum flux: the ratio is the face stress over the face pressure, so
        in a layer of uniform tau / P every face has the same ratio and so has the node,
        whatever the profile of g. The nodal |grad v| / g_n instead weighs the two face
        fluidities against the node's: in the 1-D layer it gives
        ``tan(theta) (g_- + 2 g + g_+) / (4 g) = tan(theta) (1 + dz^2 g'' / (4 g))``, an error
        that the source's c(mu) ~ |mu - mu_s| amplifies where mu is near mu_s (docs/numerics.md).

        The top row extrapolates the ratios of the faces at dz and 2 dz to the node (1.5,
        -0.5); the bottom row interpolates the face above (at -dz/2) and the floor's half face
        (v(H) = 0, the node's g; its ratio belongs to +dz/4) to the node (1/3, 2/3, the half
        face's length dz/2 making the weight 4/(3 dz)). The wall columns keep the one-sided
        difference over the node's own g, ``(-3 v_0 + 4 v_1 - v_2) / (2 dx g_0)``: with the
        wall faces' fluidities the no-slip corner diverged; where the wall law fixes the wall's
        x stress (a sliding or frictionless wall) :attr:`Patch.stress_ratio` puts that value
        in its place. The symmetry line has mu_x = 0.
        With a uniform g every weight is that of :attr:`gradient_stencil`.
        """
        gr, own, nx = self.grid, self.own, self.gnx
        i, j = self.i[own], self.j[own]

        def terms(step, h):
            a, b = np.stack([own - step, own]), np.stack([own, own + step])
            return RatioTerms(a=a, b=b, w=np.full(a.shape, 0.5 / h), m=np.ones(a.shape),
                              c0=a.copy(), c1=b.copy())

        def put(t, where, a, b, w, c0, c1, m=(1.0, 1.0)):
            for name, rows in (("a", a), ("b", b), ("c0", c0), ("c1", c1)):
                getattr(t, name)[:, where] = np.stack(rows)[:, where]
            t.w[:, where] = np.array(w)[:, None]
            t.m[:, where] = np.array(m)[:, None]

        tx = terms(1, gr.dx)
        left, right, centre = i == 0, i == gr.nx, gr.is_centre(i)
        wall = (1.5 / gr.dx, -0.5 / gr.dx)
        put(tx, left, (own, own + 1), (own + 1, own + 2), wall, (own, own), (own, own))
        put(tx, right, (own - 1, own - 2), (own, own - 1), wall, (own, own), (own, own))
        put(tx, centre, (own, own), (own, own), (0.0, 0.0), (own, own), (own, own))
        tz = terms(nx, gr.dz)
        top, bottom = j == 0, j == gr.nz - 1
        put(tz, top, (own, own + nx), (own + nx, own + 2 * nx), (1.5 / gr.dz, -0.5 / gr.dz),
            (own, own + nx), (own + nx, own + 2 * nx))
        put(tz, bottom, (own - nx, own), (own, own), (1.0 / (3 * gr.dz), 4.0 / (3 * gr.dz)),
            (own - nx, own), (own, own), m=(1.0, 0.0))
        return tx, tz


class Patch:
    """State (v, g) of one rank's ghosted patch for one residual/Jacobian evaluation, with the
    residual rows it accumulates; the grid's part is :attr:`geometry` (its attributes are
    reachable on the patch itself: ``p.own``, ``p.faces``, ``p.P_node``, ...)."""

    def __init__(self, geometry: PatchGeometry, local_array: np.ndarray):
        self.geometry = geometry
        self.state = local_array                 # (ell, ln g) per local node, interleaved
        u = local_array.reshape(geometry.n_nodes, 2)
        self.ell = u[:, V]                       # the state holds ell = v / g and ln g
        self.v, self.g = fields_from_state(u[:, V], u[:, G])
        self.R = np.zeros(2 * geometry.n_nodes)
        self.R_abs = np.zeros(2 * geometry.n_nodes)
        self.lng_dot = None      # d(ln g)/dt at every local node, inside a TS step only
        self.shift = 0.0         # the TS's dU'/dU of that step

    def __getattr__(self, name):
        # only reached for names the patch does not hold: the geometry's
        if name == "geometry":
            raise AttributeError(name)
        return getattr(self.geometry, name)

    @cached_property
    def gradient(self) -> Gradient:
        """Second-order nodal grad v on owned nodes (``PatchGeometry.gradient_stencil``)."""
        nbx, wx, nbz, wz = self.geometry.gradient_stencil
        vx = np.sum(wx * self.v[nbx], axis=0)
        vz = np.sum(wz * self.v[nbz], axis=0)
        return Gradient(vx=vx, vz=vz, nbx=nbx, wx=wx, nbz=nbz, wz=wz)

    @cached_property
    def stress_ratio(self) -> StressRatio:
        """mu from the faces' stress ratios (``PatchGeometry.stress_ratio_stencil``)."""
        tx, tz = self.geometry.stress_ratio_stencil
        mux, muz = tx.value(self.v, self.g), tz.value(self.v, self.g)
        law = self.geometry.wall_ratio
        if law is None:
            return StressRatio(mux=mux, muz=muz, x=tx, z=tz)
        # At a wall node the x stress ratio is the wall traction over the pressure, which
        # the wall law fixes where the wall slides (mu_w) or has no friction (0): the
        # boundary condition itself, where the one-sided difference has an O(dx^2) error
        # that was the largest part of Q*'s grid error (docs/numerics.md).
        at, sign = self.geometry.wall_positions
        nodes = self.own[at]
        s, m, dm_dv, ds_dv, ds_dg = law.at(self.v[nodes], self.g[nodes], self.grid.dx)
        gap = sign * m - mux[at]
        mux[at] += s * gap
        return StressRatio(mux=mux, muz=muz, x=tx, z=tz, wall=at, wall_stencil_weight=1.0 - s,
                           wall_dmux=(s * sign * dm_dv + gap * ds_dv, gap * ds_dg))

    @cached_property
    def wall_half_cell(self) -> WallHalfCell | None:
        """mu and g at the centroid of each wall node's half cell (:class:`WallHalfCell`)
        with ``solver.wall_stress_ratio = "traction_centroid"`` (``PatchGeometry.
        half_cell_centroid``); else None. The half cell [0, dx/2] of a wall node then carries
        its relaxation and source at its centroid: at the node itself the midpoint rule of
        the half cell is first order, and the source's steep c(mu) near mu_s makes that error
        large in slow flows (docs/numerics.md, "The wall's half cell": measured, not the
        default)."""
        if not self.geometry.half_cell_centroid:
            return None
        sr, gr = self.stress_ratio, self.grid
        at, sign = self.geometry.wall_positions
        nodes = self.own[at]
        nb = nodes + np.where(sign > 0, 1, -1)
        j = self.j[nodes]
        top, bottom = j == 0, j == gr.nz - 1
        up = np.where(top, nodes, nodes - self.gnx)
        down = np.where(bottom, nodes, nodes + self.gnx)
        gbar = 0.5 * (self.g[nodes] + self.g[nb])
        mux_face = (self.v[nb] - self.v[nodes]) / (gr.dx * gbar)       # inward
        # central difference over 2 dz; in the top and bottom rows, where dg/dz = 0 on the
        # face dz/2 away, the quadratic through that condition gives the same 2 dz with the
        # node itself
        dlng = (np.log(self.g[down]) - np.log(self.g[up])) / (2.0 * gr.dz)
        mux0 = sr.mux[at]
        return WallHalfCell(at=at, nb=nb, up=up, down=down, mux_face=mux_face,
                            gbar=gbar, dlng_dz=dlng, mux=0.5 * (mux0 + sign * mux_face),
                            muz=sr.muz[at] + 0.25 * gr.dx * sign * mux0 * dlng,
                            g=0.5 * (self.g[nodes] + gbar))

    @cached_property
    def law_point(self) -> tuple[np.ndarray, np.ndarray]:
        """(mu, g) on owned nodes where each g row evaluates the law: the node's own, but at
        the wall nodes' half-cell centroids where :attr:`wall_half_cell` exists."""
        half = self.wall_half_cell
        if half is None:
            return self.mu, self.g[self.own]
        mu, g = self.mu.copy(), self.g[self.own].copy()
        mu[half.at], g[half.at] = half.mu, half.g
        return mu, g

    @cached_property
    def mu(self) -> np.ndarray:
        """Stress ratio mu on owned nodes: :attr:`stress_ratio` (the default) or
        |grad v| / g with the nodal gradient."""
        if self.geometry.face_stress_ratio:
            return self.stress_ratio.mu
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

    def new_jacobian(self, structure: CSRPattern | None = None) -> JacobianCOO:
        return JacobianCOO(self.owned_node, structure)


def pattern_matrix(pattern: CSRPattern, geometry: PatchGeometry) -> PETSc.Mat:
    """An AIJ matrix with exactly the nonzeros of ``pattern`` (the equations' entries, about
    10 a row) instead of the DMDA's 9-point box of both fields (18 a row), on the DMDA's
    layout and local-to-global map (so :func:`insert_jacobian` fills it like the box).

    For direct solves: a factorisation treats the box's explicit zeros as entries, and they
    only add fill; and for the Newton phases of every preset (docs/numerics.md, "Which
    matrix": the PTC phases of an iterative solve keep the box, whose zeros give the
    multigrid's ILU(0) and Galerkin products the fill the cold start needs)."""
    da = geometry.grid.da
    lgmap = da.getLGMap()
    rows = 2 * geometry.own[:, None] + np.arange(2)[None, :]
    rows = rows.ravel()                          # owned rows, in the DMDA's global order
    starts, ends = pattern.indptr[rows], pattern.indptr[rows + 1]
    counts = ends - starts
    take = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + \
        np.arange(int(counts.sum()))
    cols = lgmap.apply(pattern.indices[take].astype(PETSc.IntType))
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
    n = rows.size
    M = PETSc.Mat().createAIJ(size=((n, PETSc.DECIDE), (n, PETSc.DECIDE)), bsize=2,
                              comm=da.getComm())
    M.setPreallocationCSR((indptr, cols.astype(PETSc.IntType)))
    M.setLGMap(lgmap, lgmap)
    M.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
    return M


def insert_jacobian(J: PETSc.Mat, coo: JacobianCOO, p: Patch, pattern: CSRPattern) -> None:
    """Insert the collected triplets of patch ``p`` (duplicates summed, chain rule applied)
    into J and assemble it; ``pattern`` is their CSR structure (built from them, or one they
    refilled, ``JacobianCOO.fits``, ``JacobianCOO.adopt``)."""
    J.zeroEntries()
    J.setValuesLocalCSR(pattern.indptr, pattern.indices, pattern.values(coo, p.ell, p.g),
                        addv=PETSc.InsertMode.ADD_VALUES)
    J.assemble()
